"""A decaying shear wave of v or of b under explicit viscosity or resistivity (Maron & Howes
2003 sec. 3.2.2): the exact answer is exp(-D k^2 t) times the initial wave.

``problem.field = "v"``: v_y = A c_s sin(k x) in a uniform fluid (incompressible: no pressure
reply), decaying with D = dissipation.viscosity.  ``"b"``: b_y = A sqrt(4 pi rho) c_s sin(k x)
with v = 0 and no background field (the magnetic pressure acts at second order in A only),
decaying with D = dissipation.resistivity.  k = 2 pi waves / L_x.  Errors at each output: the
amplitude of the least-squares sinusoid over its exact value, minus one (``decay_rel``), the
number of e-folds D k^2 t, and the phase drift of the wave (radians).  The paper saw "a slowly
growing instability" with real viscosity; a growth shows as decay_rel rising without bound.
"""

from __future__ import annotations

import numpy as np

from gpmtree.problems.base import Reducer, Setup, State, box_of, default_positions, lattice_count
from gpmtree.problems.soundwave import fit_sinusoid
from gpmtree.scene import Key, Scene

DESCRIPTION = "shear wave of v or b decaying under explicit viscosity / resistivity, exp(-D k^2 t)"

PARAMS = {
    "field": Key(str, "v", "the decaying field", choices=("v", "b")),
    "amplitude": Key(float, 1.0e-3, "amplitude A (v: in units of c_s; b: of sqrt(4 pi rho) c_s)",
                     lo=0.0, lo_open=True),
    "cs": Key(float, 1.0, "sound speed", lo=0.0, lo_open=True),
    "rho0": Key(float, 1.0, "density", lo=0.0, lo_open=True),
    "waves": Key(int, 1, "wavelengths along x", lo=1),
}

count = lattice_count


def _params(scene: Scene):
    from gpmtree.scene import SceneError

    q = scene["problem"]
    if scene["physics"]["dissipation"] != "explicit":
        raise SceneError(f"{scene.path}: problem 'diffusion' needs physics.dissipation = 'explicit'")
    if int(scene["domain"]["dim"]) < 2:
        raise SceneError(f"{scene.path}: problem 'diffusion' needs domain.dim >= 2 (the wave is along y)")
    if q["field"] == "b" and not scene["physics"]["mhd"]:
        raise SceneError(f"{scene.path}: problem.field = 'b' needs physics.mhd = true")
    key = "viscosity" if q["field"] == "v" else "resistivity"
    dcoef = float(scene["dissipation"][key])
    if not dcoef > 0.0:
        raise SceneError(f"{scene.path}: problem.field = {q['field']!r} needs dissipation.{key} > 0")
    _, box = box_of(scene)
    k = 2.0 * np.pi * q["waves"] / box[0]
    unit = q["cs"] if q["field"] == "v" else np.sqrt(4.0 * np.pi * q["rho0"]) * q["cs"]
    return q["amplitude"] * unit, k, dcoef


def initial_conditions(scene: Scene, start: int = 0, stop: int | None = None) -> Setup:
    amp, k, _ = _params(scene)
    q = scene["problem"]
    pos, vol = default_positions(scene, start, stop)
    n, d = pos.shape[1], pos.shape[0]
    g = scene["physics"]["gamma"]
    p0 = q["rho0"] * q["cs"] ** 2 / g
    vel = np.zeros((d, n), order="F")
    fields = {}
    wave = amp * np.sin(k * pos[0])
    if q["field"] == "v":
        vel[1] = wave
        if scene["physics"]["mhd"]:
            fields["b"] = np.zeros((d, n), order="F")
    else:
        b = np.zeros((d, n), order="F")
        b[1] = wave
        fields["b"] = b
    return Setup(pos, vol, np.full(n, q["rho0"]), vel, np.full(n, p0 / ((g - 1.0) * q["rho0"])), fields=fields)


def reference(scene: Scene, x: np.ndarray, t: float) -> dict[str, np.ndarray]:
    amp, k, dcoef = _params(scene)
    return {"wave": amp * np.exp(-dcoef * k * k * t) * np.sin(k * np.asarray(x)[0])}


def errors(scene: Scene, state: State, t: float, red: Reducer | None = None) -> dict[str, float]:
    red = red or Reducer()
    amp, k, dcoef = _params(scene)
    y = state.vel[1] if scene["problem"]["field"] == "v" else state.extra["b"][1]
    a, phi = fit_sinusoid(state.pos[0], y, k, red)
    exact = amp * np.exp(-dcoef * k * k * t)
    return {"decay_rel": a / exact - 1.0, "efolds": dcoef * k * k * t, "phase_rad": phi}


def plot(scene: Scene, records: list[State], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    amp, k, dcoef = _params(scene)
    ts = np.array([r.t for r in records])
    es = [errors(scene, r, r.t) for r in records]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.8))
    tt = np.linspace(0.0, ts[-1], 200)
    a1.semilogy(tt, np.exp(-dcoef * k * k * tt), "k-", label="exp(-D k^2 t)")
    a1.semilogy(ts, [(1.0 + e["decay_rel"]) * np.exp(-e["efolds"]) for e in es], "o", label="particles")
    a1.set_xlabel("t")
    a1.set_ylabel("amplitude / A")
    a1.legend(fontsize=8)
    a2.plot(ts, [e["decay_rel"] for e in es], "o-")
    a2.set_xlabel("t")
    a2.set_ylabel("amplitude / exact - 1")
    fig.suptitle(f"decaying {scene['problem']['field']} wave, {scene['particles']['arrangement']}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
