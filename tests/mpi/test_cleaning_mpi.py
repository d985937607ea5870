"""Poisson divergence cleaning in a run (issue 12): the 3-D Orszag-Tang scene reduced to
24 x 24 x 4 particles (box 1 x 1 x 1/6, h = 0.1) to t = 0.02, with and without cleaning, and
with cleaning under `mpirun -n 2`.  With ``cleaning.ngroup = 1`` every target walks the tree
alone and the replicated sources are sorted by ID, so two ranks give the bits of one (the rest
of the code already does); with the default groups the walk's accepted nodes depend on the
grouping (as gravity's), which moves the result within the opening error.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from conftest import final_fields, launch_scene

pytestmark = [pytest.mark.mpi, pytest.mark.skipif(shutil.which("mpirun") is None, reason="mpirun not found")]

SCENE = "mhd/orszag_tang_3d.toml"
BASE = ["particles.n=[24,24,4]", "domain.box=[1.0,1.0,0.16666666666666666]", "smoothing.h=0.1",
        "time.t_end=0.02", "output.times=[]", "output.plots=false"]
CLEAN = ["physics.cleaning=poisson", "cleaning.ngroup=1"]
DISCRETE = CLEAN + ["cleaning.discrete_iterations=20"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = {}
    for name, extra, np_ in (("none", [], None), ("clean", CLEAN, None), ("clean2", CLEAN, 2),
                             ("discrete", DISCRETE, None), ("discrete2", DISCRETE, 2)):
        d = tmp_path_factory.mktemp(name)
        out[name] = (launch_scene(SCENE, BASE + extra, np_, d), d)
    return out


def test_cleaning_lowers_the_divergence_and_keeps_the_energy(runs):
    (m0, _), (m1, _) = runs["none"], runs["clean"]
    d0, d1 = m0["monitors"]["final"]["divb_mean"], m1["monitors"]["final"]["divb_mean"]
    print(f"divb_mean without {d0:.3e}, with {d1:.3e} ({d0 / d1:.1f}x); cleanings "
          f"{m1['monitors']['final']['cleanings']}, share {m1['wall_breakdown_s']['cleaning'] / m1['wall_time_s']:.2f}")
    # measured at t = 0.05: 5.1e-3 without, 5.4e-4 with (9.4x); at t = 0.02 see the print
    assert d1 < d0 / 3.0, (d0, d1)
    assert m1["monitors"]["final"]["cleanings"] >= 1
    # total energy (the cleaning's removed magnetic energy booked as its own term) to the
    # integrator's error, as without cleaning (measured 1.3e-6 and 2.7e-6 at t = 0.05)
    assert abs(m1["conservation"]["energy_rel"]) < 1e-4
    assert abs(m1["conservation"]["momentum_x_rel"]) < 1e-12   # the projection adds no momentum:
    # b changes, not v (the Lorentz force of the next evaluation conserves it pair by pair)
    # and the flow is the same flow: kinetic and magnetic energies within 1 % of the run without
    e0, e1 = m0["errors"], m1["errors"]
    assert abs(e1["kinetic_over_initial"] / e0["kinetic_over_initial"] - 1) < 1e-2
    assert abs(e1["magnetic_over_initial"] / e0["magnetic_over_initial"] - 1) < 1e-2


@pytest.mark.parametrize("case", ["clean", "discrete"])
def test_two_ranks_give_the_bits_of_one(runs, case):
    """The discrete projection too: its halo exchanges, per-row pair sums in the lists' global
    order and reproducible global dot products make it rank-count independent."""
    (m1, d1), (m2, d2) = runs[case], runs[case + "2"]
    assert m2["ranks"] == 2 and m1["steps"] == m2["steps"]
    name = "snap_001.hdf5"
    names = ("pos", "vel", "bfield", "rho", "u")
    a, b = final_fields(d1, name, names), final_fields(d2, name, names)
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    assert m1["monitors"]["final"] == m2["monitors"]["final"]


def test_discrete_projection_runs_and_books_its_energy(runs):
    """cleaning.discrete_iterations: after the tree projection, the field projected onto the
    conservative form's discretely divergence-free fields (20 conjugate-residual iterations).
    At t = 0.02 the divergence is the smooth start's and the two cleanings end alike (measured
    4.4e-4 and 4.6e-4): the gain comes after the shocks (tests/regression/test_cleaning_runs.py)."""
    (m1, _), (m3, _) = runs["clean"], runs["discrete"]
    f = m3["monitors"]["final"]
    print(f"divb_mean tree {m1['monitors']['final']['divb_mean']:.3e}, tree + discrete {f['divb_mean']:.3e}; "
          f"iterations {f['cleaning_iterations']}, largest final residual {f['cleaning_residual']:.2e}")
    assert f["cleaning_iterations"] == 20 * f["cleanings"] and 0.0 < f["cleaning_residual"] < 1.0
    assert f["divb_mean"] < 2.0 * m1["monitors"]["final"]["divb_mean"]
    assert abs(m3["conservation"]["energy_rel"]) < 1e-4     # the removed energy is booked
    assert abs(m3["conservation"]["momentum_x_rel"]) < 1e-12
