"""Evrard (1988) collapse: a cold self-gravitating gas sphere (issue "Gravity and collapse").

rho = M / (2 pi R^2 r) for r < R (M = R = G = 1 by default), at rest, e = 0.05 G M / R,
gamma = 5/3.  It falls in, bounces at t ~ 1 and leaves a core in virial equilibrium by t ~ 3
(times in units of sqrt(R^3 / (G M))).  Particles: the scene's lattice inside the sphere,
stretched radially as r = R (s/R)^(3/2) (gpmtree.problems.collapse.stretched_sphere), so that the
number density follows rho ~ 1/r and the masses m = rho V are equal to within the lattice's
jitter.  At t = 0 the potential energy of the exact profile is W = -(2/3) G M^2 / R and the
thermal energy 0.05 M, so E = -0.6167 G M^2 / R.

Errors at every output (sums over all ranks): ``kinetic``, ``thermal``, ``potential``
(1/2 sum m Phi, softened, from the store's ``pot``) and ``total``, and ``total_vs_t0_exact``,
the total's difference from the exact E(0) relative to |E(0)| (which includes the sampling and
softening error of W at t = 0; the run's own conservation figure is metrics.json's
``conservation.energy_rel``).

Against the 1-D reference (gpmtree/analysis/data/evrard_reference.npz, written by
benchmarks/evrard_reference.py with the independent spherical Lagrangian solver
gpmtree.analysis.evrard_1d on 4000 equal-mass shells, unsoftened gravity; it stands in for the
published 1-D PPM curves of Steinmetz & Mueller 1993, which are not available as data):
``kinetic_ref``, ``thermal_ref``, ``potential_ref`` the reference energies at t (4-point
interpolation in time, scaled to the scene's G, M, R: energies by G M^2 / R, times by
sqrt(R^3 / (G M))), ``kinetic_vs_ref``, ``thermal_vs_ref``, ``potential_vs_ref`` the signed
differences (particles - reference) / |E(0)|, and ``energy_vs_ref_max`` the largest of their
magnitudes.  These keys are present only where the reference applies: the scene's u0 and gamma
equal the reference's (0.05, 5/3) and t <= 3 sqrt(R^3 / (G M)).
"""

from __future__ import annotations

import numpy as np

from gpmtree.analysis import evrard_1d
from gpmtree.parallel.reduce import exact_sums
from gpmtree.problems.base import Reducer, Setup, State
from gpmtree.problems.collapse import stretched_sphere
from gpmtree.scene import Key, Scene

DESCRIPTION = "Evrard collapse of a cold gas sphere, rho ~ 1/r, self-gravity: energies against time"

PARAMS = {
    "mass": Key(float, 1.0, "gas mass M", lo=0.0, lo_open=True),
    "radius": Key(float, 1.0, "radius R", lo=0.0, lo_open=True),
    "u0": Key(float, 0.05, "initial specific internal energy in units of G M / R", lo=0.0, lo_open=True),
}


def _check(scene: Scene) -> None:
    from gpmtree.scene import SceneError

    if int(scene["domain"]["dim"]) != 3 or scene["physics"]["gravity"] != "self":
        raise SceneError(f"{scene.path}: problem 'evrard' needs domain.dim = 3 and physics.gravity = 'self'")


def _points(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    return stretched_sphere(scene, np.zeros(3), float(scene["problem"]["radius"]), 1.5)


def count(scene: Scene) -> int:
    _check(scene)
    return int(_points(scene)[1].size)


def density(scene: Scene, r: np.ndarray) -> np.ndarray:
    q = scene["problem"]
    M, R = float(q["mass"]), float(q["radius"])
    return M / (2.0 * np.pi * R * R * np.maximum(r, 1e-300))


def initial_conditions(scene: Scene, start: int = 0, stop: int | None = None) -> Setup:
    _check(scene)
    q = scene["problem"]
    allpos, allvol = _points(scene)
    # the sampled mass sum rho V is rescaled to M exactly (the cells cut at R and the jitter
    # make it differ by ~1e-3)
    M, R, G = float(q["mass"]), float(q["radius"]), float(scene["gravity"]["G"])
    scale = M / float(np.sum(density(scene, np.sqrt(np.sum(allpos * allpos, axis=0))) * allvol))
    stop = allpos.shape[1] if stop is None else stop
    pos, vol = np.asfortranarray(allpos[:, start:stop]), allvol[start:stop]
    rho = scale * density(scene, np.sqrt(np.sum(pos * pos, axis=0)))
    u = np.full(rho.size, float(q["u0"]) * G * M / R)
    return Setup(pos, vol, rho, np.zeros_like(pos), u)


def reference(scene: Scene, x: np.ndarray, t: float) -> dict:
    return {"rho": density(scene, np.sqrt(np.sum(x * x, axis=0)))} if t == 0.0 else {}


def exact_initial_energy(scene: Scene) -> float:
    q = scene["problem"]
    M, R, G = float(q["mass"]), float(q["radius"]), float(scene["gravity"]["G"])
    return -2.0 / 3.0 * G * M * M / R + float(q["u0"]) * G * M * M / R


def _units(scene: Scene) -> tuple[float, float]:
    """The time and energy units sqrt(R^3 / (G M)) and G M^2 / R of the scene."""
    q = scene["problem"]
    M, R, G = float(q["mass"]), float(q["radius"]), float(scene["gravity"]["G"])
    return float(np.sqrt(R**3 / (G * M))), G * M * M / R


def reference_applies(scene: Scene, t: float) -> bool:
    """Whether the stored 1-D reference describes this scene at time t (same u0 and gamma,
    t within the stored range)."""
    ref = evrard_1d.load_reference()
    tu, _ = _units(scene)
    same = (abs(float(scene["problem"]["u0"]) - float(ref["u0"])) <= 1e-12 * float(ref["u0"])
            and abs(float(scene["physics"]["gamma"]) - float(ref["gamma"])) <= 1e-12 * float(ref["gamma"]))
    return same and 0.0 <= t / tu <= float(ref["t"][-1]) * (1.0 + 1e-12)


def reference_energies(scene: Scene, t: float) -> dict[str, float]:
    """K, U, W of the 1-D reference at time t in the scene's units (see reference_applies)."""
    ref = evrard_1d.load_reference()
    tu, eu = _units(scene)
    x = min(t / tu, float(ref["t"][-1]))
    return {k: eu * evrard_1d.interpolate(ref["t"], ref[k], x) for k in ("kinetic", "thermal", "potential")}


def errors(scene: Scene, state: State, t: float, red: Reducer) -> dict:
    m = state.mass
    kin, th, pot = exact_sums(red.comm, [0.5 * m * np.sum(state.vel**2, axis=0), m * state.u,
                                         0.5 * m * state.extra["pot"]])
    e0 = exact_initial_energy(scene)
    tot = kin + th + pot
    out = {"kinetic": float(kin), "thermal": float(th), "potential": float(pot), "total": float(tot),
           "total_vs_t0_exact": float((tot - e0) / abs(e0))}
    if reference_applies(scene, t):
        for k, ref in reference_energies(scene, t).items():
            out[f"{k}_ref"] = ref
            out[f"{k}_vs_ref"] = (out[k] - ref) / abs(e0)
        out["energy_vs_ref_max"] = max(abs(out[f"{k}_vs_ref"]) for k in ("kinetic", "thermal", "potential"))
    return out


def plot(scene: Scene, records: list[State], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    red = Reducer()
    t = [r.t for r in records]
    e = [errors(scene, r, r.t, red) for r in records]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    colours = {"kinetic": "C0", "thermal": "C1", "potential": "C2", "total": "C3"}
    for k in ("kinetic", "thermal", "potential", "total"):
        ax[0].plot(t, [x[k] for x in e], "o", ms=3.5, color=colours[k], label=f"{k} (particles)")
    ref = evrard_1d.load_reference()
    tu, eu = _units(scene)
    if reference_applies(scene, 0.0):
        tr = tu * ref["t"]
        for k in ("kinetic", "thermal", "potential", "total"):
            ax[0].plot(tr, eu * ref[k], "-", lw=1.2, color=colours[k])
        ax[0].plot([], [], "k-", lw=1.2, label=f"1-D reference ({int(ref['shells'])} shells)")
    ax[0].set(xlabel="t", ylabel="energy (G M^2 / R)", title="Evrard collapse")
    ax[0].legend(fontsize=7)
    last = records[-1]
    r = np.sqrt(np.sum(last.pos**2, axis=0))
    ax[1].loglog(r, last.rho, ".", ms=1.5, label=f"t = {last.t:.3g}")
    r0 = np.sqrt(np.sum(records[0].pos**2, axis=0))
    ax[1].loglog(r0, records[0].rho, ".", ms=1.5, color="0.6", label=f"t = {records[0].t:.3g}")
    q = scene["problem"]
    R, M = float(q["radius"]), float(q["mass"])
    near = np.flatnonzero(np.abs(ref["profile_t"] * tu - last.t) <= 1e-6 * max(tu, last.t))
    if reference_applies(scene, last.t) and near.size:
        j = int(near[0])
        ax[1].loglog(R * ref["profile_r"][j], M / R**3 * ref["profile_rho"][j], "k-", lw=1.0,
                     label=f"1-D reference, t = {last.t:.3g}")
    ax[1].set(xlabel="r", ylabel="density", title="radial profile")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
