"""Orszag-Tang vortex (Orszag & Tang 1979 in the compressible form of Ryu, Jones & Frank 1995
and the Athena suite; gpmtree.analysis.orszag_tang), 2-D or a thin 3-D slab, Gaussian units.

No exact solution exists; the exact anchors are the t = 0 energies, the conservation of the
total energy in the periodic box and the rotation-by-pi symmetry about the box centre that ideal
MHD keeps for all t.  Errors: the kinetic, magnetic and thermal energies (and their ratios to
the initial ones), the total's change, and the symmetry error of the binned density map (0 for
a symmetric state; the noise of the particles and of the fits shows in it).  The plot is the
density map (compare the published maps at t = 0.5, e.g. Stone et al. 2008 fig. 22, Price 2012
fig. 18) and the energy history.
"""

from __future__ import annotations

import numpy as np

from gpmtree.analysis import orszag_tang as ot
from gpmtree.parallel.reduce import exact_sums
from gpmtree.problems.base import Reducer, Setup, State, box_of, default_positions, lattice_count
from gpmtree.scene import Key, Scene

DESCRIPTION = "Orszag-Tang vortex: energies, conservation and the symmetry of the density map"

PARAMS = {
    "bins": Key(int, 32, "bins per axis of the density map for the symmetry error", lo=2),
}

count = lattice_count


def _check(scene: Scene) -> float:
    from gpmtree.scene import SceneError

    _, box = box_of(scene)
    if not scene["physics"]["mhd"]:
        raise SceneError(f"{scene.path}: problem 'orszag_tang' needs physics.mhd = true")
    if int(scene["domain"]["dim"]) < 2 or box[0] != box[1]:
        raise SceneError(f"{scene.path}: problem 'orszag_tang' needs a square x-y box (domain.box)")
    if abs(scene["physics"]["gamma"] - ot.GAMMA) > 0.0:
        raise SceneError(f"{scene.path}: physics.gamma = {scene['physics']['gamma']}; Orszag-Tang has 5/3")
    return float(box[0])


def initial_conditions(scene: Scene, start: int = 0, stop: int | None = None) -> Setup:
    side = _check(scene)
    pos, vol = default_positions(scene, start, stop)
    origin, _ = box_of(scene)
    s = ot.initial_state(pos - origin[:, None], side)
    d = pos.shape[0]
    return Setup(pos, vol, s["rho"], np.asfortranarray(s["vel"]), s["u"],
                 fields={"b": np.asfortranarray(s["b"][:d])})


def reference(scene: Scene, x: np.ndarray, t: float) -> dict[str, np.ndarray]:
    """The initial state (the exact answer at t = 0 only)."""
    origin, box = box_of(scene)
    return ot.initial_state(np.asarray(x) - origin[:, None], float(box[0]))


def _measure(scene: Scene) -> float:
    return float(np.prod(box_of(scene)[1]))


def errors(scene: Scene, state: State, t: float, red: Reducer | None = None) -> dict[str, float]:
    red = red or Reducer()
    b = state.extra["b"]
    vol = state.mass / state.rho
    s = exact_sums(red.comm, [0.5 * state.mass * np.sum(state.vel**2, axis=0),
                              vol * np.sum(b * b, axis=0) / (8.0 * np.pi), state.mass * state.u])
    e0 = ot.initial_energies(_measure(scene))
    out = {"kinetic": float(s[0]), "magnetic": float(s[1]), "thermal": float(s[2])}
    out["total_rel"] = (sum(out.values()) - e0["total"]) / e0["total"]
    for k in ("kinetic", "magnetic", "thermal"):
        out[f"{k}_over_initial"] = out[k] / e0[k]
    origin, box = box_of(scene)
    out["density_symmetry"] = ot.symmetry_error(state.pos - origin[:, None], state.rho, float(box[0]),
                                                int(scene["problem"]["bins"]), reduce=red.sum)
    return out


def plot(scene: Scene, records: list[State], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = records[-1]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4.4))
    sc = a1.scatter(f.pos[0], f.pos[1], c=f.rho, s=2, cmap="viridis", linewidths=0)
    fig.colorbar(sc, ax=a1, label="density")
    a1.set_aspect("equal")
    a1.set_title(f"Orszag-Tang, {scene['scheme']['name']} {scene['scheme']['form']}, t = {f.t:.3g}", fontsize=9)
    ts = [r.t for r in records]
    es = [errors(scene, r, r.t) for r in records]
    for k in ("kinetic", "magnetic", "thermal"):
        a2.plot(ts, [e[k] for e in es], "o-", label=k)
    a2.plot(ts, [e["kinetic"] + e["magnetic"] + e["thermal"] for e in es], "k--", label="total")
    a2.set_xlabel("t")
    a2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
