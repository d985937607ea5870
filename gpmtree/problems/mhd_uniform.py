"""A uniform magnetic field in a uniform fluid at rest (Maron & Howes 2003 sec. 2.1): the
stability test where SPMHD fails.

Density rho0, sound speed c_s and plasma beta = 8 pi P / b^2 (``problem.beta``) fix the field
|b0| = sqrt(8 pi P / beta), along ``problem.direction`` (degrees from x, in the x-y plane).  The
exact solution is the initial state forever.  On disordered particles a scheme whose uniform
stress exerts a force (SPMHD without a correction: the tensile instability at beta < 1; GPM's
conservative form) moves the particles and the field; errors: the rms and maximum of
|b - b0|/|b0|, the rms speed in units of c_s and the kinetic energy over the thermal energy.
"""

from __future__ import annotations

import numpy as np

from gpmtree.problems.base import Reducer, Setup, State, default_positions, lattice_count
from gpmtree.scene import Key, Scene

DESCRIPTION = "uniform field in a uniform fluid at rest: stays at rest unless the scheme is unstable"

PARAMS = {
    "beta": Key(float, 1.0, "plasma beta 8 pi P / b0^2", lo=0.0, lo_open=True),
    "cs": Key(float, 1.0, "adiabatic sound speed c_s", lo=0.0, lo_open=True),
    "rho0": Key(float, 1.0, "density", lo=0.0, lo_open=True),
    "direction": Key(float, 30.0, "field direction in the x-y plane, degrees from x"),
}

count = lattice_count


def _state(scene: Scene) -> tuple[float, float, np.ndarray]:
    q = scene["problem"]
    g = scene["physics"]["gamma"]
    p0 = q["rho0"] * q["cs"] ** 2 / g
    bmag = np.sqrt(8.0 * np.pi * p0 / q["beta"])
    th = np.radians(q["direction"])
    d = int(scene["domain"]["dim"])
    b0 = (bmag * np.array([np.cos(th), np.sin(th), 0.0]))[:d]
    return q["rho0"], p0, b0


def initial_conditions(scene: Scene, start: int = 0, stop: int | None = None) -> Setup:
    from gpmtree.scene import SceneError

    if not scene["physics"]["mhd"]:
        raise SceneError(f"{scene.path}: problem 'mhd_uniform' needs physics.mhd = true")
    pos, vol = default_positions(scene, start, stop)
    rho0, p0, b0 = _state(scene)
    n = pos.shape[1]
    g = scene["physics"]["gamma"]
    return Setup(pos, vol, np.full(n, rho0), np.zeros_like(pos, order="F"), np.full(n, p0 / ((g - 1.0) * rho0)),
                 fields={"b": np.asfortranarray(np.tile(b0[:, None], (1, n)))})


def reference(scene: Scene, x: np.ndarray, t: float) -> dict[str, np.ndarray]:
    rho0, p0, b0 = _state(scene)
    n = x.shape[1]
    return {"rho": np.full(n, rho0), "P": np.full(n, p0), "b": np.tile(b0[:, None], (1, n))}


def errors(scene: Scene, state: State, t: float, red: Reducer | None = None) -> dict[str, float]:
    red = red or Reducer()
    rho0, p0, b0 = _state(scene)
    cs = scene["problem"]["cs"]
    g = scene["physics"]["gamma"]
    b = state.extra["b"]
    db = np.sqrt(np.sum((b - b0[:, None]) ** 2, axis=0)) / np.linalg.norm(b0)
    v2 = np.sum(state.vel**2, axis=0)
    ekin = red.mean(0.5 * state.mass * v2)
    eth = red.mean(state.mass * p0 / ((g - 1.0) * rho0))
    return {"db_rms": float(np.sqrt(red.mean(db**2))), "db_max": red.amax(db),
            "v_rms": float(np.sqrt(red.mean(v2))) / cs, "ekin_over_eth": ekin / eth}


def plot(scene: Scene, records: list[State], path) -> None:
    """|b - b0|/b0 and E_kin/E_th against time, and the final particles."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ts = [r.t for r in records]
    es = [errors(scene, r, r.t) for r in records]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.8))
    a1.semilogy(ts, [max(e["db_rms"], 1e-17) for e in es], "o-", label="|b - b0|/b0 rms")
    a1.semilogy(ts, [max(e["ekin_over_eth"], 1e-34) for e in es], "s-", label="E_kin / E_th")
    a1.set_xlabel("t")
    a1.legend(fontsize=8)
    q = scene["problem"]
    a1.set_title(f"{scene['scheme']['name']} {scene['scheme']['form']}, beta = {q['beta']:g}", fontsize=9)
    f = records[-1]
    a2.plot(f.pos[0], f.pos[1], ".", ms=2)
    a2.set_aspect("equal")
    a2.set_title(f"particles at t = {f.t:.3g}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
