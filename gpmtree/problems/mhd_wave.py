"""Linear MHD waves at any angle (Maron & Howes 2003 sec. 4.2, figs. 7-9, appendix C).

One right-going slow, Alfven or fast eigenmode (``problem.mode``) along x in a periodic box,
the background field b0 in the x-y plane at ``problem.angle`` degrees from k (x), the fluid at
rest with density rho0 and c_s, v_A as given (Gaussian units, |b0| = v_A sqrt(4 pi rho0)).
Particles sit on the scene's arrangement with equal volumes; density, velocity and field are the
eigenmode of gpmtree.analysis.mhd_waves (the Alfven relation with the square on the cosine
that appendix C lost), the pressure on the isentrope.  Errors at every output t > 0: the phase
speed measured from the particles' projected velocity against theory (``u_rel``), the
eigenvector ratios of every field (``ratio_err_max``; 5 % is the issue's target) and the
amplitude change (``amplitude_rel``: the artificial viscosity's damping).  Zero-speed modes (the
Alfven and slow waves at 90 degrees) report u/u_f instead of u_rel's relative error.
"""

from __future__ import annotations

import numpy as np

from gpmtree.analysis import mhd_waves as mw
from gpmtree.parallel.reduce import exact_sums
from gpmtree.problems.base import Reducer, Setup, State, box_of, default_positions, lattice_count
from gpmtree.scene import Key, Scene

DESCRIPTION = "linear slow / Alfven / fast MHD wave at any angle against the eigenmode"

PARAMS = {
    "mode": Key(str, "fast", "the eigenmode", choices=("slow", "alfven", "fast")),
    "angle": Key(float, 45.0, "angle between k (x) and the background field, degrees", lo=0.0, hi=90.0),
    "amplitude": Key(float, 1.0e-3, "|dv| of the wave in units of c_s (paper: 0.1 %)", lo=0.0, lo_open=True),
    "cs": Key(float, 1.0, "adiabatic sound speed c_s", lo=0.0, lo_open=True),
    "va": Key(float, 2.0, "Alfven speed v_A = |b0|/sqrt(4 pi rho0)", lo=0.0, lo_open=True),
    "rho0": Key(float, 1.0, "background density", lo=0.0, lo_open=True),
    "waves": Key(int, 1, "number of wavelengths along x", lo=1),
}

count = lattice_count


def _check(scene: Scene) -> None:
    from gpmtree.scene import SceneError

    if not scene["physics"]["mhd"]:
        raise SceneError(f"{scene.path}: problem 'mhd_wave' needs physics.mhd = true")
    if int(scene["domain"]["dim"]) < 2 or (scene["problem"]["mode"] == "alfven" and int(scene["domain"]["dim"]) < 3):
        raise SceneError(f"{scene.path}: domain.dim = {scene['domain']['dim']} cannot hold the "
                         f"{scene['problem']['mode']} wave (the field lies in x-y, the Alfven wave moves z)")


def background(scene: Scene) -> mw.Background:
    q = scene["problem"]
    return mw.Background(q["cs"], q["va"], q["angle"], q["rho0"])


def wavelength(scene: Scene) -> float:
    _, box = box_of(scene)
    return float(box[0]) / int(scene["problem"]["waves"])


def reference(scene: Scene, x: np.ndarray, t: float) -> dict[str, np.ndarray]:
    """The eigenmode at time t on positions x (ndim, N): rho, vel (3, N), b (3, N), P, u."""
    q = scene["problem"]
    origin, _ = box_of(scene)
    return mw.wave_state(q["mode"], background(scene), x, t, amplitude=q["amplitude"] * q["cs"],
                         wavelength=wavelength(scene), gamma=scene["physics"]["gamma"], x0=float(origin[0]))


def initial_conditions(scene: Scene, start: int = 0, stop: int | None = None) -> Setup:
    _check(scene)
    pos, vol = default_positions(scene, start, stop)
    d = pos.shape[0]
    ref = reference(scene, pos, 0.0)
    return Setup(pos, vol, ref["rho"], np.asfortranarray(ref["vel"][:d]), ref["u"],
                 fields={"b": np.asfortranarray(ref["b"][:d])})


def errors(scene: Scene, state: State, t: float, red: Reducer | None = None) -> dict[str, float]:
    if not t > 0.0:
        return {}
    red = red or Reducer()
    q = scene["problem"]
    origin, _ = box_of(scene)
    b = state.extra.get("b")
    m = mw.measure(q["mode"], background(scene), t, state.pos, state.vel, wavelength=wavelength(scene), b=b,
                   rho=state.rho, pres=state.pres, amplitude=q["amplitude"] * q["cs"], x0=float(origin[0]),
                   sums=lambda cols: exact_sums(red.comm, cols))
    out = {"u": m["u"], "u_theory": m["u_theory"], "u_rel": m["u_rel"], "amplitude_rel": m["amplitude_rel"],
           "ratio_err_max": m["ratio_err_max"]}
    out.update({f"ratio_err_{k}": v for k, v in m["ratio_err"].items()})
    return out


def plot(scene: Scene, records: list[State], path) -> None:
    """Figs. 8-9: the wave's velocity and field components along x against the eigenmode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    q = scene["problem"]
    final = records[-1]
    ev = mw.eigenvector(q["mode"], background(scene), 1.0)
    comps = [c for c in ("vx", "vy", "vz", "bx", "by", "bz") if abs(ev[c]) > 1e-3 * max(abs(ev["vx"]), abs(ev["vy"]), abs(ev["vz"]))]
    origin, box = box_of(scene)
    xs = np.linspace(origin[0], origin[0] + box[0], 400)
    ref = reference(scene, np.vstack([xs, np.zeros((final.pos.shape[0] - 1, xs.size))]), final.t)
    b0 = background(scene).b0
    fig, axes = plt.subplots(len(comps), 1, figsize=(7, 2.0 * len(comps)), sharex=True, squeeze=False)
    order = np.argsort(final.pos[0])
    for ax, c in zip(axes[:, 0], comps):
        i = "xyz".index(c[1])
        if c[0] == "v":
            exact, data = ref["vel"][i], final.vel[i] if i < final.vel.shape[0] else None
        else:
            exact = ref["b"][i] - b0[i]
            bb = final.extra.get("b")
            data = bb[i] - b0[i] if bb is not None and i < bb.shape[0] else None
        ax.plot(xs, exact, "k-", lw=1.2, label="eigenmode")
        if data is not None:
            ax.plot(final.pos[0][order], data[order], "s", ms=2.5, mfc="none", color="C0", label="particles")
        ax.set_ylabel(("d" if c[0] == "b" else "") + c)
    e = errors(scene, final, final.t) if final.t > 0 else {}
    axes[0, 0].set_title(f"{q['mode']} wave at {q['angle']:g} deg, t = {final.t:.3g}: u_rel "
                         f"{e.get('u_rel', float('nan')):+.2e}, ratio err {e.get('ratio_err_max', float('nan')):.2e}",
                         fontsize=8)
    axes[0, 0].legend(fontsize=7)
    axes[-1, 0].set_xlabel("x")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
