"""Poisson divergence cleaning (issue 12; gpmtree/cleaning.py, gpmtree/physics/cleaning.py,
fortran/ewald.f90): the periodic Green's function against its defining properties and a
direct Ewald sum, the tree's accuracy with signed charges against direct summation as a
function of theta, and the projection of a field with injected divergence.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gpmtree import cleaning as C
from gpmtree import gravity as G
from gpmtree import tree as T

RUNS = Path(__file__).resolve().parents[2] / "runs"
CUBE = np.array([1.0, 1.0, 1.0])
SLAB = np.array([1.0, 1.0, 1.0 / 12.0])    # a slab as the 3-D Orszag-Tang scene's (1/24: 4x the mesh)
BRICK = np.array([1.0, 0.8, 0.3])


def _f(a):
    return np.asfortranarray(a, dtype=np.float64)


# --------------------------------------------------------------------------- Green's function


@pytest.mark.parametrize("box", [CUBE, BRICK, SLAB])
def test_ewald_green_does_not_depend_on_the_splitting(box, rng):
    r = _f((rng.random((3, 40)) - 0.5) * box[:, None])
    ref = C.ewald_green(r, box)
    par = C.ewald_parameters(box)
    for a in (0.6 * par.a, 1.7 * par.a):   # a different split, truncations widened to match
        wide = C.EwaldParameters(a, par.nr * 3 + 2, par.nk * 3 + 2)
        phi, g = C.ewald_green(r, box, par=wide)
        # the default truncation aims at ~1e-12 of the terms; 1e-9 leaves room for the sums
        assert np.max(np.abs(phi - ref[0])) < 1e-9 * np.max(np.abs(ref[0]))
        assert np.max(np.abs(g - ref[1])) < 1e-9 * np.max(np.abs(ref[1]))


def test_ewald_green_is_periodic_and_solves_poisson(rng):
    box = BRICK
    r = _f((0.2 + 0.6 * rng.random((3, 20))) * box[:, None])   # >= 0.2 L_d from every lattice point
    phi, g = C.ewald_green(r, box)
    for d in range(3):
        s = r.copy(order="F")
        s[d] += box[d]
        p2, g2 = C.ewald_green(s, box)
        assert np.max(np.abs(p2 - phi)) < 1e-10 and np.max(np.abs(g2 - g)) < 1e-9
    # lap G_p = 4 pi / V away from the lattice (the neutralising background), by the centred
    # difference of the analytic gradient (step 1e-4: truncation ~1e-8 of the second derivative)
    dx = 1e-4
    lap = np.zeros(r.shape[1])
    for d in range(3):
        sp, sm = r.copy(order="F"), r.copy(order="F")
        sp[d] += dx
        sm[d] -= dx
        lap += (C.ewald_green(sp, box)[1][d] - C.ewald_green(sm, box)[1][d]) / (2 * dx)
    assert np.max(np.abs(lap - 4 * math.pi / np.prod(box))) < 1e-4 * 4 * math.pi / np.prod(box)
    # and the gradient is that of the potential (centred difference again)
    sp, sm = r.copy(order="F"), r.copy(order="F")
    sp[0] += dx
    sm[0] -= dx
    fd = (C.ewald_green(sp, box)[0] - C.ewald_green(sm, box)[0]) / (2 * dx)
    assert np.max(np.abs(fd - g[0])) < 1e-6 * np.max(np.abs(g[0]))


def test_ewald_green_at_the_origin_is_the_madelung_constant():
    # G_p(r) - 1/r -> -2.837297479 / L for the simple cubic lattice with tin-foil boundaries
    # (e.g. Hernquist, Bouchet & Suto 1991; Nijboer & de Wette 1957)
    phi, _ = C.ewald_green(_f([[0.0], [0.0], [0.0]]), 2.0 * CUBE, nsub=0)
    assert abs(phi[0] * 2.0 + 2.837297479) < 1e-8


def test_image_subtraction_adds_back_to_the_full_green_function(rng):
    box = SLAB
    r = _f((rng.random((3, 30)) * 2 - 1) * box[:, None])
    full, gfull = C.ewald_green(r, box)
    k, gk = C.ewald_green(r, box, nsub=1)
    sh = C.image_shifts(box)
    s = r[:, None, :] + sh[:, :, None]
    d = np.sqrt(np.sum(s * s, axis=0))
    near = np.sum(1.0 / d, axis=0)
    gnear = -np.sum(s / d**3, axis=1)
    assert np.max(np.abs(k + near - full)) < 1e-9 * np.max(np.abs(full))
    assert np.max(np.abs(gk + gnear - gfull)) < 1e-9 * np.max(np.abs(gfull))


# --------------------------------------------------------------------------- grad Phi


def test_open_grad_phi_is_gravity_with_G_one_over_four_pi(rng):
    """grad Phi of Phi = sum q g / 4 pi is gravity's acceleration of weights q with G = 1/4pi
    (a = -grad Phi_grav, Phi_grav = -G sum w g): the sign convention the projection relies on."""
    n = 400
    x = _f(rng.random((3, n)))
    q = rng.standard_normal(n)
    eps = np.full(n, 0.02)
    tgt = _f(rng.random((3, 50)))
    g = C.grad_phi(x, q, eps, tgt, np.full(50, 0.02), theta=0.0)
    acc, _ = G.direct(x, q, eps, G=1.0 / (4 * math.pi), targets=tgt, eps_targets=0.02)
    assert np.max(np.abs(g - acc)) < 1e-12 * np.max(np.abs(acc))
    # and Phi's gradient points away from a positive charge: grad (1/(4 pi r)) = -r_hat/(4 pi r^2)
    one = C.grad_phi(_f([[0.5], [0.5], [0.5]]), np.array([1.0]), np.array([1e-6]), _f([[0.7], [0.5], [0.5]]),
                     np.array([1e-6]), theta=0.0)
    assert abs(one[0, 0] + 1.0 / (4 * math.pi * 0.04)) < 1e-12 and abs(one[1, 0]) < 1e-15


@pytest.mark.parametrize(("box", "meshes"), [(CUBE, (4, 8)), (SLAB, (4,))])
def test_periodic_grad_phi_against_a_direct_ewald_sum(box, meshes, rng):
    n, nt = 300, 60
    src = _f(rng.random((3, n)) * box[:, None])
    q = rng.standard_normal(n)
    q -= q.mean()
    tgt = _f(rng.random((3, nt)) * box[:, None])
    ref = C.grad_phi_direct_ewald(src, q, box, tgt)
    err = {}
    caches = {m: C.PeriodicGreen() for m in meshes}   # the mesh tabulated once per size
    for mesh in meshes:
        g = C.grad_phi(src, q, np.full(n, 1e-7), tgt, np.full(nt, 1e-7), box=box, origin=np.zeros(3),
                       theta=0.0, mesh=mesh, cache=caches[mesh])
        e = np.linalg.norm(g - ref, axis=0) / np.linalg.norm(ref, axis=0)
        err[mesh] = (np.median(e), np.percentile(e, 99))
    # measured with 200 targets (cube; slab 1/24): mesh 4 median 5.0e-4; 7.1e-4, p99 2.6e-3;
    # 4.3e-3; mesh 8 median 1.0e-4; 1.6e-4: the far mesh's cloud-in-cell error, falling as the
    # spacing squared (mesh 8 of a slab costs minutes to tabulate: not in CI)
    assert err[4][1] < 1e-2, err
    if 8 in err:
        assert err[8][0] < err[4][0] / 2.5, err
    mesh = max(meshes)
    # an origin elsewhere and positions given outside the box (periodic images) change nothing
    # beyond round-off and the mesh's offset (the charges sit elsewhere on the mesh)
    g1 = C.grad_phi(src, q, np.full(n, 1e-7), tgt, np.full(nt, 1e-7), box=box, origin=np.zeros(3),
                    theta=0.0, mesh=mesh, cache=caches[mesh])
    g2 = C.grad_phi(_f(src + box[:, None]), q, np.full(n, 1e-7), _f(tgt - 2 * box[:, None]), np.full(nt, 1e-7),
                    box=box, origin=-0.25 * box, theta=0.0, mesh=mesh, cache=caches[mesh])
    e = np.linalg.norm(g2 - g1, axis=0) / np.linalg.norm(ref, axis=0)
    assert np.median(e) < 2 * err[mesh][0], (np.median(e), err)


def _smooth_charges(x, vol, rng, noise):
    k = 2 * math.pi
    d = np.cos(k * x[0]) * np.cos(k * x[1]) * np.cos(k * x[2]) + noise * rng.standard_normal(x.shape[1])
    q = d * vol
    return q - q.mean()


@pytest.mark.parametrize(("periodic", "theta", "bounds"), [(False, 0.5, (2e-3, 1.5e-2)), (True, 0.3, (1e-3, 1e-2))])
def test_multipole_accuracy_with_signed_charges(periodic, theta, bounds, rng):
    """Relative error of grad Phi against the same method at theta = 0 (the direct sum of the
    27 images plus the same mesh: the opening error alone), median and 99th percentile, on
    12^3 pseudo-random particles (h = 3 spacings, softening support h) with the charges of a
    smooth divergence plus 30 % noise (the fitted div b of a run is both)."""
    n1 = 12
    n = n1**3
    g = (np.stack(np.meshgrid(*[np.arange(n1)] * 3, indexing="ij")).reshape(3, -1) + 0.5) / n1
    x = _f(np.mod(g + 0.25 / n1 * (rng.random((3, n)) - 0.5) * 2, 1.0))
    h = 3.0 / n1
    eps = np.full(n, h / G.SPLINE_H_PER_EPS)
    q = _smooth_charges(x, np.full(n, 1.0 / n), rng, 0.3)
    kw = dict(box=CUBE, origin=np.zeros(3), cache=C.PeriodicGreen()) if periodic else {}
    ref = C.grad_phi(x, q, eps, x, eps, theta=0.0, **kw)
    if not periodic:   # theta = 0 is the direct sum
        acc, _ = G.direct(x, q, eps, G=1.0 / (4 * math.pi))
        assert np.max(np.abs(ref - acc)) < 1e-10 * np.max(np.abs(acc))
    out = {}
    for th in (0.3, 0.5, 0.7):
        e = np.linalg.norm(C.grad_phi(x, q, eps, x, eps, theta=th, **kw) - ref, axis=0) / \
            np.linalg.norm(ref, axis=0)
        out[th] = (float(np.median(e)), float(np.percentile(e, 99)))
    print("grad Phi relative error (median, p99) by theta:", out)
    # measured at 12^3 (open; periodic): theta 0.3: 1.4e-4 / 9.5e-4; 2.5e-4 / 1.4e-3, 0.5:
    # 6.0e-4 / 4.7e-3; 4.9e-3 / 3.7e-2, 0.7: 7.1e-4 / 2.9e-2; 2.0e-2 / 9.8e-2 (16^3: theta 0.5
    # 7.7e-4 / 5.8e-3; 9.8e-3 / 7.6e-2).  The periodic walk's 27 N sources put
    # image nodes of size ~L/2 in every list, whose truncated expansions of signed charges
    # err more: there theta 0.3 has the open walk's theta 0.5 accuracy.  Bounds ~2.5x the
    # measured figures, and the error must grow with theta
    assert out[theta][0] < bounds[0] and out[theta][1] < bounds[1], out
    assert out[0.3][0] < out[0.5][0] < out[0.7][0], out


# --------------------------------------------------------------------------- scene keys

OT3 = RUNS / "mhd" / "orszag_tang_3d.toml"


@pytest.mark.parametrize(("scene", "items", "msg"), [
    (OT3, ("cleaning.theta=0.3",), r"cleaning\.theta has no effect with physics\.cleaning"),
    (OT3, ("physics.cleaning=poisson", "physics.mhd=false"), r"needs physics\.mhd = true"),
    (RUNS / "mhd" / "orszag_tang_2d.toml", ("physics.cleaning=poisson",), r"needs domain\.dim = 3"),
    (OT3, ("physics.cleaning=poisson", "domain.periodic=[true,true,false]"), "mixed"),
    (OT3, ("physics.cleaning=poisson", "cleaning.passes=0"), r"cleaning\.passes"),
    (OT3, ("physics.cleaning=projection",), r"physics\.cleaning"),
    (OT3, ("physics.cleaning=poisson", "cleaning.discrete_iterations=10", "scheme.form=gradient"),
     r"cleaning\.discrete_iterations = 10 needs scheme\.form = 'conservative'"),
    (OT3, ("physics.cleaning=poisson", "cleaning.discrete_iterations=10", "scheme.balance=true"),
     r"without scheme\.balance"),
    (OT3, ("physics.cleaning=poisson", "cleaning.discrete_tol=1e-4"), r"cleaning\.discrete_tol = 0\.0001 has no effect"),
    (OT3, ("physics.cleaning=poisson", "cleaning.discrete_iterations=-1"), r"cleaning\.discrete_iterations"),
])
def test_bad_cleaning_input(scene, items, msg):
    from gpmtree.problems import problem_schema
    from gpmtree.scene import SceneError, load_scene

    with pytest.raises(SceneError, match=msg):
        load_scene(scene, items, problem_schema=problem_schema)


def test_bad_cleaning_input_on_the_command_line(tmp_path):
    """One line naming the key, exit status 2, nothing written."""
    import subprocess
    import sys

    from conftest import CLI_ENV

    out = tmp_path / "o"
    r = subprocess.run([sys.executable, "-m", "gpmtree", "run", str(RUNS / "mhd" / "orszag_tang_2d.toml"),
                        "--out", str(out), "--set", "physics.cleaning=poisson"], capture_output=True, text=True,
                       env=CLI_ENV, cwd=tmp_path)
    assert r.returncode == 2 and "physics.cleaning" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not out.exists()
