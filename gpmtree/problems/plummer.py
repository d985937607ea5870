"""Plummer sphere of gas in hydrostatic equilibrium, for the accuracy of the self-gravity
(issue "Gravity and collapse": gravity accuracy against direct summation).

Density rho = 3 M / (4 pi a^3) (1 + r^2/a^2)^(-5/2), potential Phi = -G M / sqrt(r^2 + a^2):
the n = 5 polytrope, P / rho = -Phi / 6, so with gamma = 5/3 the equilibrium has
e = P / ((gamma - 1) rho) = -Phi / 4 (the gas is at rest).  Equal-mass particles sampled from
the mass profile M(<r) = M r^3 / (r^2 + a^2)^(3/2), truncated at ``problem.rmax`` (the mass
outside is dropped, so the particles' total is ``problem.mass`` times the fraction inside);
three uniform numbers per particle from the blocks of gpmtree.ics (the same set for any rank
count).  Volumes m / rho(r) (GPM needs no particle-density-to-mass tie; sec. 5).

Errors at every output: the run's gravitational accelerations (the store's ``gacc``) against
direct summation over all particles with the same softening (gpmtree.gravity.direct),
per particle |a - a_direct| / |a_direct|: ``force_err_median``, ``force_err_p99``,
``force_err_max``; and ``potential_energy_rel``, the relative error of 1/2 sum m Phi.
"""

from __future__ import annotations

import numpy as np

from gpmtree import gravity as grav
from gpmtree.ics import uniform_block_draws
from gpmtree.problems.base import Reducer, Setup, State
from gpmtree.scene import Key, Scene

DESCRIPTION = "gas Plummer sphere in equilibrium: tree forces against direct summation"

PARAMS = {
    "n": Key(int, 10000, "number of particles", lo=2),
    "a": Key(float, 1.0, "Plummer scale radius a", lo=0.0, lo_open=True),
    "mass": Key(float, 1.0, "mass M of the untruncated sphere", lo=0.0, lo_open=True),
    "rmax": Key(float, 10.0, "truncation radius (particles inside only)", lo=0.0, lo_open=True),
    "seed": Key(int, 7, "random seed of the sampling", lo=0),
}


def count(scene: Scene) -> int:
    return int(scene["problem"]["n"])


def _check(scene: Scene) -> None:
    from gpmtree.scene import SceneError

    if int(scene["domain"]["dim"]) != 3 or scene["physics"]["gravity"] != "self":
        raise SceneError(f"{scene.path}: problem 'plummer' needs domain.dim = 3 and physics.gravity = 'self'")


def profile(scene: Scene, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rho, Phi) of the untruncated sphere at radii r."""
    q = scene["problem"]
    a, M, G = float(q["a"]), float(q["mass"]), float(scene["gravity"]["G"])
    rho = 3.0 * M / (4.0 * np.pi * a**3) * (1.0 + (r / a) ** 2) ** -2.5
    return rho, -G * M / np.sqrt(r * r + a * a)


def initial_conditions(scene: Scene, start: int = 0, stop: int | None = None) -> Setup:
    _check(scene)
    q = scene["problem"]
    n = count(scene)
    stop = n if stop is None else stop
    a, M, rmax = float(q["a"]), float(q["mass"]), float(q["rmax"])
    fmax = rmax**3 / (rmax * rmax + a * a) ** 1.5        # mass fraction inside rmax
    u = uniform_block_draws(3, int(q["seed"]), start, stop)
    x = np.clip(u[0], 1e-12, 1.0) * fmax
    r = a / np.sqrt(x ** (-2.0 / 3.0) - 1.0)
    cth = 2.0 * u[1] - 1.0
    sth = np.sqrt(1.0 - cth * cth)
    ph = 2.0 * np.pi * u[2]
    pos = np.asfortranarray(r * np.vstack([sth * np.cos(ph), sth * np.sin(ph), cth]))
    rho, phi = profile(scene, r)
    m = M * fmax / n
    return Setup(pos, m / rho, rho, np.zeros_like(pos), -phi / 4.0)


def reference(scene: Scene, x: np.ndarray, t: float) -> dict:
    r = np.sqrt(np.sum(x * x, axis=0))
    rho, phi = profile(scene, r)
    return {"rho": rho, "pot": phi}


def _gather(red: Reducer, a: np.ndarray) -> np.ndarray:
    a = np.atleast_2d(a)
    return a if red.comm is None or red.comm.size == 1 else red.comm.allgatherv(a)


def _local_first(red: Reducer, a: np.ndarray) -> np.ndarray:
    """All ranks' columns of a (k, n_local), this rank's first, the others in rank order."""
    if red.comm is None or red.comm.size == 1:
        return a
    every = red.comm.allgatherv(a)
    off = np.concatenate([[0], np.cumsum(red.comm.allgather_counts(a.shape[1]))])
    r = red.comm.rank
    return np.hstack([every[:, off[r]:off[r + 1]], every[:, :off[r]], every[:, off[r + 1]:]])


def direct_reference(scene: Scene, state: State, red: Reducer) -> tuple[np.ndarray, np.ndarray]:
    """Direct-sum (acc (3, n_local), pot (n_local,)) of this rank's particles from all (self
    excluded), with the run's softening."""
    g = scene["gravity"]
    eps_loc = (state.h / grav.SPLINE_H_PER_EPS if g["softening"] == "h"
               else np.full(state.h.size, float(g["eps"])))
    allp = _local_first(red, np.vstack([state.pos, state.mass[None, :], eps_loc[None, :]]))
    return grav.direct(np.asfortranarray(allp[:3]), np.ascontiguousarray(allp[3]),
                       np.ascontiguousarray(allp[4]), G=float(g["G"]), nquery=state.h.size)


def errors(scene: Scene, state: State, t: float, red: Reducer) -> dict:
    if "gacc" not in state.extra:
        return {}
    acc, pot = direct_reference(scene, state, red)
    err = np.linalg.norm(state.extra["gacc"] - acc, axis=0) / np.linalg.norm(acc, axis=0)
    e = _gather(red, err[None, :])[0]
    w = red.sum(np.array([0.5 * np.dot(state.mass, state.extra["pot"]), 0.5 * np.dot(state.mass, pot)]))
    return {"force_err_median": float(np.median(e)), "force_err_p99": float(np.percentile(e, 99)),
            "force_err_max": float(np.max(e)), "potential_energy_rel": float(w[0] / w[1] - 1.0)}


def plot(scene: Scene, records: list[State], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = records[0]
    red = Reducer()
    acc, _ = direct_reference(scene, s, red)
    err = np.linalg.norm(s.extra["gacc"] - acc, axis=0) / np.linalg.norm(acc, axis=0)
    r = np.sqrt(np.sum(s.pos**2, axis=0))
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    ax[0].loglog(r, err, ".", ms=1.5)
    ax[0].set(xlabel="r", ylabel="|a_tree - a_direct| / |a_direct|", title="relative force error")
    es = np.sort(err)
    ax[1].semilogx(es, np.linspace(0, 1, es.size), "-")
    ax[1].set(xlabel="relative force error", ylabel="fraction of particles",
              title=f"theta = {scene['gravity']['theta']}, {scene['gravity']['criterion']}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
