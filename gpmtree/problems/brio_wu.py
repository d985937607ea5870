"""Brio-Wu MHD shock tube (Brio & Wu 1988; gamma = 2) against the stored reference solution.

The tube runs along x with the interface at x = 0 (a periodic tube [-1, 1) like the Sod scenes,
whose mirrored interface at x = +-1 stays out of |x| < 0.5 until t = 0.1 at least: the fastest
wave moves at 3.75 in xi = x/t), redundant directions y (and z).  States in Gaussian units
(gpmtree.analysis.mhd_riemann): (rho, P, b_y) = (1, 1, sqrt(4 pi)) left, (0.125, 0.1,
-sqrt(4 pi)) right, b_x = 0.75 sqrt(4 pi), at rest.  GPM particles are a uniform lattice with
masses rho V; the initial discontinuities (b_y included) are smoothed by problem.smooth (the
first-order GPM average, sec. 5).  The reference is the project's converged 1-D HLLD/MUSCL
grid solution (benchmarks/make_brio_wu_reference.py), self-similar in x/t.

Errors at t > 0 in |x| < problem.measure: the mean per-particle L1 errors of rho, P, v_x, v_y
and b_y (reproducible sums), the relative errors of the four plateaus and the positions of
the compound shock, contact and slow shock against the reference (compare_brio_wu; these sum
per rank first, so they may differ in the last bits between rank counts: diagnostics only).
"""

from __future__ import annotations

import numpy as np

from gpmtree.analysis import mhd_riemann as mr
from gpmtree.parallel.reduce import exact_sums
from gpmtree.problems.base import Reducer, Setup, State, box_of, default_positions, lattice_count
from gpmtree.scene import Key, Scene

DESCRIPTION = "Brio-Wu MHD shock tube (gamma = 2) against the reference solution"

PARAMS = {
    "measure": Key(float, 0.5, "errors are measured in |x| < measure", lo=0.0, lo_open=True),
    "smooth": Key(float, 1.0, "initial smoothing fraction f_sm (sec. 5)", lo=0.0, hi=1.0),
}

count = lattice_count
FIELDS = ("rho", "P", "vx", "vy", "by")


def _check(scene: Scene) -> None:
    from gpmtree.scene import SceneError

    origin, box = box_of(scene)
    w = scene["problem"]["measure"]
    if not scene["physics"]["mhd"]:
        raise SceneError(f"{scene.path}: problem 'brio_wu' needs physics.mhd = true")
    if abs(scene["physics"]["gamma"] - mr.BRIO_WU_GAMMA) > 0.0:
        raise SceneError(f"{scene.path}: physics.gamma = {scene['physics']['gamma']} but Brio-Wu's reference "
                         f"has gamma = 2")
    if int(scene["domain"]["dim"]) < 2:
        raise SceneError(f"{scene.path}: problem 'brio_wu' needs domain.dim >= 2 (b_y)")
    if not (origin[0] < -w and origin[0] + box[0] > w):
        raise SceneError(f"{scene.path}: the tube [{origin[0]}, {origin[0] + box[0]}) must contain the measured "
                         f"region |x| < problem.measure = {w} (domain.origin, domain.box)")


def initial_conditions(scene: Scene, start: int = 0, stop: int | None = None) -> Setup:
    _check(scene)
    pos, vol = default_positions(scene, start, stop)
    d = pos.shape[0]
    s = mr.brio_wu_initial(pos[0], x0=0.0)
    return Setup(pos, vol, s["rho"], np.asfortranarray(s["vel"][:d]), s["u"],
                 fields={"b": np.asfortranarray(s["b"][:d])})


def reference(scene: Scene, x: np.ndarray, t: float) -> dict[str, np.ndarray]:
    return mr.brio_wu(np.asarray(x)[0], t, x0=0.0)


def _fields(state: State) -> dict[str, np.ndarray]:
    b = state.extra["b"]
    return {"rho": state.rho, "P": state.pres, "vx": state.vel[0], "vy": state.vel[1], "by": b[1]}


def errors(scene: Scene, state: State, t: float, red: Reducer | None = None) -> dict:
    if not t > 0.0:
        return {}
    red = red or Reducer()
    m = np.abs(state.pos[0]) < scene["problem"]["measure"]
    x = state.pos[0, m]
    ref = reference(scene, state.pos[:, m], t)
    f = {k: v[m] for k, v in _fields(state).items()}
    sums = exact_sums(red.comm, [np.abs(f[k] - ref[k]) for k in FIELDS] + [np.ones(x.size)])
    cnt = max(float(sums[-1]), 1.0)
    out: dict = {f"{k}_L1": float(s / cnt) for k, s in zip(FIELDS, sums)}
    out["measured_particles"] = int(sums[-1])
    spacing = float(box_of(scene)[1][0]) / int(scene["particles"]["n"][0])
    c = mr.compare_brio_wu(x, t, f, bin_width=2.0 * spacing, x0=0.0, red=red)
    out["plateau_rel_max"] = float(max(abs(v) for vals in c["plateau_rel"].values() for v in vals))
    out.update({f"dx_{k}": v for k, v in c["jump_dx"].items()})
    return out


def plot(scene: Scene, records: list[State], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    final = records[-1]
    if not final.t > 0.0:
        return
    w = scene["problem"]["measure"]
    xs = np.linspace(-w, w, 1000)
    ref = mr.brio_wu(xs, final.t, x0=0.0)
    f = _fields(final)
    fig, axes = plt.subplots(3, 2, figsize=(9, 8), sharex=True)
    shown = np.abs(final.pos[0]) <= w
    labels = {"rho": "density", "P": "pressure", "vx": "v_x", "vy": "v_y", "by": "b_y (Gaussian)"}
    for ax, k in zip(axes.flat, FIELDS):
        ax.plot(final.pos[0][shown], f[k][shown], ".", ms=1.5, color="C0", alpha=0.5,
                label=scene["scheme"]["name"].upper())
        ax.plot(xs, ref[k], "k-", lw=1.0, label="reference")
        ax.set_ylabel(labels[k])
    axes.flat[-1].axis("off")
    axes[0, 0].legend(fontsize=8)
    e = errors(scene, final, final.t)
    fig.suptitle(f"Brio-Wu, {final.pos.shape[0]}-D, {final.pos.shape[1]} particles, t = {final.t:.3g}: "
                 f"L1(rho) = {e['rho_L1']:.3e}, L1(b_y) = {e['by_L1']:.3e}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
