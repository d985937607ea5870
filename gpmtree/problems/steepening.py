"""Nonlinear steepening of a sound wave (Maron & Howes 2003 sec. 4.1, fig. 4).

A right-moving isentropic simple wave, v = A c_0 sin(k x) with the matching density and
pressure (Riemann invariant J- uniform), steepens; the method-of-characteristics solution
(gpmtree.analysis.simplewave) is exact until the shock forms at
t_s = 2 / ((gamma + 1) k A c_0).  For the paper's A = 5 %, gamma = 5/3, c_0 = 1, L = 1 this is
t_s = 2.387, not the 1.74 the paper quotes (no reading of its set-up gives 1.74; see the
closing note).  Errors: L1 and L_inf of v_x in units of A c_0 against the characteristic
solution, and the rms scatter across the redundant directions.
"""

from __future__ import annotations

import numpy as np

from gpmtree.analysis.simplewave import shock_time, simple_wave
from gpmtree.problems.base import (Reducer, Setup, State, box_of, default_positions, lattice_count,
                                   redundant_scatter)
from gpmtree.scene import Key, Scene

DESCRIPTION = "nonlinear sound wave steepening against the method of characteristics"

PARAMS = {
    "amplitude": Key(float, 0.05, "velocity amplitude A in units of c_0 (paper: 5 %)", lo=0.0, lo_open=True),
    "cs": Key(float, 1.0, "unperturbed sound speed c_0", lo=0.0, lo_open=True),
    "rho0": Key(float, 1.0, "unperturbed density", lo=0.0, lo_open=True),
    "bins": Key(int, 0, "x bins for the redundant-direction scatter (0: one per lattice column)", lo=0),
    "smooth": Key(float, 0.0, "initial smoothing fraction f_sm; 0 for none", lo=0.0, hi=1.0),
}


def _args(scene: Scene):
    q = scene["problem"]
    _, box = box_of(scene)
    return q["amplitude"], scene["physics"]["gamma"], q["rho0"], q["cs"], float(box[0])


count = lattice_count


def initial_conditions(scene: Scene, start: int = 0, stop: int | None = None) -> Setup:
    pos, vol = default_positions(scene, start, stop)
    ref = reference(scene, pos, 0.0)
    vel = np.zeros_like(pos, order="F")
    vel[0] = ref["vx"]
    return Setup(pos, vol, ref["rho"], vel, ref["u"])


def reference(scene: Scene, x: np.ndarray, t: float) -> dict[str, np.ndarray]:
    a, g, rho0, c0, length = _args(scene)
    origin, _ = box_of(scene)
    sol = simple_wave(np.asarray(x[0]) - origin[0], t, a, g, rho0=rho0, c0=c0, length=length)
    return {"vx": sol["v"], "rho": sol["rho"], "p": sol["p"], "u": sol["u"]}


def shock(scene: Scene) -> float:
    a, g, _, c0, length = _args(scene)
    return shock_time(a, g, c0=c0, length=length)


def errors(scene: Scene, state: State, t: float, red: Reducer | None = None) -> dict[str, float]:
    red = red or Reducer()
    a, _, _, c0, length = _args(scene)
    out: dict[str, float] = {"shock_time": shock(scene)}
    if t >= out["shock_time"]:
        return out
    ref = reference(scene, state.pos, t)
    dv = (state.vel[0] - ref["vx"]) / (a * c0)
    origin, _ = box_of(scene)
    nbins = scene["problem"]["bins"] or int(scene["particles"]["n"][0])
    out.update({"v_L1": red.mean(np.abs(dv)), "v_Linf": red.amax(np.abs(dv)),
                "rho_L1": red.mean(np.abs(state.rho - ref["rho"])),
                "scatter_redundant": redundant_scatter(state.pos[0], state.vel[0], nbins, origin[0], length, red)
                / (a * c0)})
    return out


def plot(scene: Scene, records: list[State], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a, _, _, c0, length = _args(scene)
    origin, _ = box_of(scene)
    ts = shock(scene)
    shown = [r for r in records if 0.0 < r.t < ts] or records[-1:]
    fig, ax = plt.subplots(figsize=(7, 4))
    xs = np.linspace(origin[0], origin[0] + length, 800)
    for i, r in enumerate(shown):
        o = np.argsort(r.pos[0])
        ax.plot(r.pos[0][o], r.vel[0][o] / c0, "s", ms=2.5, mfc="none", color=f"C{i}", label=f"GPM t = {r.t:.3g}")
        if r.t < ts:
            ref = reference(scene, xs[None, :], r.t)
            ax.plot(xs, ref["vx"] / c0, "-", color=f"C{i}", lw=1.0, label=f"characteristics t = {r.t:.3g}")
    ax.set_xlabel("x")
    ax.set_ylabel("v_x / c_0")
    ax.set_title(f"{scene['meta']['reference']}: shock at t_s = {ts:.4g}", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
