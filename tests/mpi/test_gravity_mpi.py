"""Self-gravity across ranks (gpmtree/physics/gravity.py, replicated sources): the forces of
`mpirun -n 2` against one rank on the Plummer scene (1000 particles, written at t = 0).

theta = 0 is the direct sum on both: equal to round-off (bound 1e-10, the issue's; measured
5e-15).  At theta = 0.5 the two walks group different targets, so they accept different nodes:
they may differ by the opening criterion's error, no more (the 99th percentile of the
difference within 1.5x the one-rank 99th-percentile error against direct summation; measured
on 2000 particles: difference 9.1e-4, error 1.4e-3), and the two-rank forces are as accurate
as the one-rank ones against the direct sum (99th percentile within 1.5x).
"""

from __future__ import annotations

import shutil

import h5py
import numpy as np
import pytest
from conftest import launch_scene

pytestmark = [pytest.mark.mpi, pytest.mark.skipif(shutil.which("mpirun") is None, reason="mpirun not found")]

SCENE = "gravity/plummer_forces.toml"


def _forces(out) -> tuple[np.ndarray, np.ndarray]:
    """Acceleration (N, 3) and potential (N,) of snapshot 0 (one file or per-rank files), by ID."""
    ids, acc, pot = [], [], []
    for f in sorted(out.glob("snap_000*.hdf5")):
        with h5py.File(f) as h:
            if "PartType0" not in h:
                continue
            ids.append(h["PartType0/ParticleIDs"][:])
            acc.append(h["PartType0/Acceleration"][:])
            pot.append(h["PartType0/Potential"][:])
    o = np.argsort(np.concatenate(ids))
    return np.concatenate(acc)[o], np.concatenate(pot)[o]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = {}
    for theta in (0.0, 0.5):
        for np_ in (None, 2):
            d = tmp_path_factory.mktemp(f"plummer_{theta}_{np_}")
            m = launch_scene(SCENE, ["problem.n=1000", f"gravity.theta={theta}", "output.plots=false"], np_, d)
            out[theta, np_] = (m, *_forces(d))
    return out


def test_two_ranks_equal_one_at_theta_zero(runs):
    (m1, a1, p1), (m2, a2, p2) = runs[0.0, None], runs[0.0, 2]
    assert m2["ranks"] == 2 and a1.shape == (1000, 3)
    rel = np.linalg.norm(a2 - a1, axis=1) / np.linalg.norm(a1, axis=1)
    assert rel.max() <= 1e-10
    assert np.max(np.abs(p2 - p1) / np.abs(p1)) <= 1e-10
    # and both are the direct sum
    assert m1["errors_at_outputs"][0]["force_err_max"] <= 1e-10
    assert m2["errors_at_outputs"][0]["force_err_max"] <= 1e-10
    # the potential energy term (1/2 sum m Phi) is the same total
    e1 = m1["conserved_totals"]["initial"]["potential"]
    e2 = m2["conserved_totals"]["initial"]["potential"]
    assert e1 < 0.0 and abs(e2 - e1) <= 1e-12 * abs(e1)


def test_two_ranks_within_the_opening_error(runs):
    (m1, a1, _), (m2, a2, _) = runs[0.5, None], runs[0.5, 2]
    err1 = m1["errors_at_outputs"][0]
    err2 = m2["errors_at_outputs"][0]
    assert 1e-5 < err1["force_err_p99"] < 1e-2          # a real tree error, not the direct sum
    rel = np.linalg.norm(a2 - a1, axis=1) / np.linalg.norm(a1, axis=1)
    assert np.percentile(rel, 99) <= 1.5 * err1["force_err_p99"]
    assert err2["force_err_p99"] <= 1.5 * err1["force_err_p99"]


def _snapshot(out, number: int) -> dict[str, np.ndarray]:
    """Every dataset of /PartType0 of snapshot ``number`` (one file or per-rank files), by ID."""
    cols: dict[str, list] = {}
    for f in sorted(out.glob(f"snap_{number:03d}*.hdf5")):
        with h5py.File(f) as h:
            if "PartType0" not in h:
                continue
            for k, v in h["PartType0"].items():
                cols.setdefault(k, []).append(v[:])
    o = np.argsort(np.concatenate(cols["ParticleIDs"]))
    return {k: np.concatenate(v)[o] for k, v in cols.items()}


def test_external_gravity_two_ranks_bit_identical(tmp_path):
    # the collapse scene, reduced (900 particles, adaptive h, 15 fixed steps of the uniform
    # start's infall): external gravity is per particle and its step limit a minimum, so the
    # ranks give the same bits, as the hydrodynamics does (tests/mpi/test_mpirun.py)
    ov = ["particles.n=[12,12,12]", "time.dt_fixed=2e-3", "time.t_end=0.03", "output.times=[]",
          "output.plots=false", "scheme.order=1"]
    m1 = launch_scene("gravity/collapse_isothermal.toml", ov, None, tmp_path / "one")
    m2 = launch_scene("gravity/collapse_isothermal.toml", ov, 2, tmp_path / "two")
    assert m2["ranks"] == 2 and min(m2["local_particles_per_rank"]) > 0
    a, b = _snapshot(tmp_path / "one", 1), _snapshot(tmp_path / "two", 1)
    assert set(a) == set(b) and {"Acceleration", "Potential"} <= set(a)
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    assert m2["conservation"] == m1["conservation"]
    assert m2["errors"] == m1["errors"]


def test_combined_walk_two_ranks_bit_identical_to_the_separate_search(tmp_path):
    # sec. 3.4's one walk across ranks: each rank's lists from its gravity walk over the
    # replicated sources, mapped to its store (own particles and the halo's ghosts by ID); the
    # Evrard collapse reduced (527 particles, 30 fixed steps): the same bits as the separate
    # search on 2 ranks
    ov = ["particles.n=[10,10,10]", "time.dt_fixed=5e-3", "time.t_end=0.15", "output.times=[]",
          "output.plots=false"]
    m1 = launch_scene("gravity/evrard.toml", ov, 2, tmp_path / "separate")
    m2 = launch_scene("gravity/evrard.toml", [*ov, "gravity.walk=combined"], 2, tmp_path / "combined")
    assert m2["ranks"] == 2 and min(m2["local_particles_per_rank"]) > 0
    a, b = _snapshot(tmp_path / "separate", 1), _snapshot(tmp_path / "combined", 1)
    assert set(a) == set(b) and {"Acceleration", "Potential"} <= set(a)
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    assert m2["conservation"] == m1["conservation"] and m2["errors"] == m1["errors"]


def test_polytrope_two_ranks_agree_with_one_at_theta_zero(tmp_path):
    # the polytrope scene reduced (12^3 lattice inside the sphere, 10 fixed steps of the
    # relaxation, merging on): self-gravity as the direct sum on both; after 10 steps of the
    # whole scheme the two runs agree to round-off (bound 1e-10 relative, as the forces at t = 0;
    # measured 3.8e-16)
    ov = ["particles.n=[12,12,12]", "gravity.theta=0.0", "gravity.eps=0.14", "time.dt_fixed=5e-3",
          "time.t_end=0.05", "output.times=[]", "output.plots=false"]
    m1 = launch_scene("gravity/polytrope.toml", ov, None, tmp_path / "one")
    m2 = launch_scene("gravity/polytrope.toml", ov, 2, tmp_path / "two")
    assert m2["ranks"] == 2 and min(m2["local_particles_per_rank"]) > 0
    assert m1["steps"] == m2["steps"] >= 10
    a, b = _snapshot(tmp_path / "one", 1), _snapshot(tmp_path / "two", 1)
    assert np.array_equal(a["ParticleIDs"], b["ParticleIDs"])
    for k in ("Coordinates", "Velocities", "Density", "InternalEnergy", "Acceleration", "Potential"):
        x, y = a[k], b[k]
        scale = np.max(np.abs(x))
        assert np.max(np.abs(x - y)) <= 1e-10 * scale, (k, float(np.max(np.abs(x - y)) / scale))
    for k, v in m1["errors"].items():
        assert abs(m2["errors"][k] - v) <= 1e-10 * max(1.0, abs(v)), k
