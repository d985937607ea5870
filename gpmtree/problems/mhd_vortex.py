"""The magnetized vortex (Maron & Howes 2003 sec. 4.3, eq. 18, fig. 10) against the exact
kinematic field.

Eq. 18's steady vortex (gpmtree.analysis.vortex: v_phi = v0 (r/r0) exp(a (1 - r^2/r0^2)), the
pressure in centrifugal balance, uniform density) winds a weak uniform field b0 x_hat along the
flow map; with |b|^2/8pi << P the field is kinematic and b(x, t) is known exactly.  Errors:
|b - b_exact(x, t)|/b0 over the particles (rms, max) and the fractions of the vortex's kinetic
energy and angular momentum about the centre left (the paper: SPH's vortex stops after about a
quarter turn).  2-D, or 3-D as a slab (the same vortex in x-y, uniform along z, v_z = b_z = 0:
for the 3-D-only Poisson cleaning of issue 12); the exponent a = 1 as printed (see
gpmtree.analysis.vortex for the 1/2 that the text's "one turn in 10.47" needs).
"""

from __future__ import annotations

import numpy as np

from gpmtree.analysis.vortex import Vortex
from gpmtree.parallel.reduce import exact_sums
from gpmtree.problems.base import Reducer, Setup, State, box_of, default_positions, lattice_count
from gpmtree.scene import Key, Scene

DESCRIPTION = "eq. 18 vortex winding a weak field, against the exact kinematic solution"

PARAMS = {
    "v0": Key(float, 0.1, "velocity scale v0 of eq. 18", lo=0.0, lo_open=True),
    "r0": Key(float, 0.1667, "radius r0 of eq. 18", lo=0.0, lo_open=True),
    "a": Key(float, 1.0, "exponent a of eq. 18 (1 as printed)", lo=0.0, lo_open=True),
    "b0": Key(float, 1.0e-3, "initial field b0 x_hat (Gaussian)", lo=0.0, lo_open=True),
    "cs": Key(float, 1.0, "sound speed of the gas at rest far out", lo=0.0, lo_open=True),
    "rho0": Key(float, 1.0, "density", lo=0.0, lo_open=True),
}

count = lattice_count


def vortex(scene: Scene) -> Vortex:
    q = scene["problem"]
    origin, box = box_of(scene)
    c = origin[:2] + 0.5 * box[:2]
    return Vortex(v0=q["v0"], r0=q["r0"], centre=(float(c[0]), float(c[1])), a=q["a"], rho0=q["rho0"],
                  cs=q["cs"], gamma=scene["physics"]["gamma"], b0=q["b0"])


def initial_conditions(scene: Scene, start: int = 0, stop: int | None = None) -> Setup:
    from gpmtree.scene import SceneError

    if int(scene["domain"]["dim"]) not in (2, 3):
        raise SceneError(f"{scene.path}: problem 'mhd_vortex' is 2-D or a 3-D slab (domain.dim = 2 or 3), "
                         f"got domain.dim = {scene['domain']['dim']}")
    pos, vol = default_positions(scene, start, stop)
    s = vortex(scene).initial_state(pos[:2])
    fields = {"b": _pad(s["b"], pos.shape[0])} if scene["physics"]["mhd"] else {}
    return Setup(pos, vol, s["rho"], _pad(s["vel"], pos.shape[0]), s["u"], fields=fields)


def _pad(a: np.ndarray, ndim: int) -> np.ndarray:
    """A planar (2, n) vector field as (ndim, n), zero along z in a 3-D slab."""
    out = np.zeros((ndim, a.shape[1]), order="F")
    out[:2] = a
    return out


def reference(scene: Scene, x: np.ndarray, t: float) -> dict[str, np.ndarray]:
    vx = vortex(scene)
    r, _ = vx.polar(x[:2])
    d = x.shape[0]
    return {"vel": _pad(vx.velocity(x[:2]), d), "P": vx.pressure(r), "b": _pad(vx.field(x[:2], t), d)}


def _spin(vx: Vortex, m: np.ndarray, x: np.ndarray, v: np.ndarray, comm) -> np.ndarray:
    d = x[:2] - np.asarray(vx.centre)[:, None]
    return exact_sums(comm, [0.5 * m * np.sum(v[:2] ** 2, axis=0), m * (d[0] * v[1] - d[1] * v[0])])


def errors(scene: Scene, state: State, t: float, red: Reducer | None = None) -> dict[str, float]:
    red = red or Reducer()
    vx = vortex(scene)
    # the initial totals from the initial conditions of every particle (small 2-D sets: each
    # rank recomputes them; exact sums, so the same bits on every rank)
    s0 = initial_conditions(scene, 0, count(scene))
    k0, l0 = _spin(vx, s0.rho * s0.vol, s0.pos, s0.vel, None)
    k1, l1 = _spin(vx, state.mass, state.pos, state.vel, red.comm)
    out = {"kinetic_energy_left": float(k1 / k0), "angular_momentum_left": float(l1 / l0)}
    b = state.extra.get("b")
    if b is not None:
        e = np.sqrt(np.sum((b[:2] - vx.field(state.pos[:2], t)) ** 2, axis=0) + np.sum(b[2:] ** 2, axis=0)) / vx.b0
        out.update({"b_err_rms": float(np.sqrt(red.mean(e * e))), "b_err_max": red.amax(e)})
    return out


def plot(scene: Scene, records: list[State], path) -> None:
    """Fig. 10: field lines (arrows) on the particles against the exact field, and the errors
    against time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    vx = vortex(scene)
    f = records[-1]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4.5))
    if "b" in f.extra:
        ex = vx.field(f.pos[:2], f.t)
        a1.quiver(f.pos[0], f.pos[1], ex[0], ex[1], color="0.6", scale=None, width=0.003, label="exact")
        a1.quiver(f.pos[0], f.pos[1], f.extra["b"][0], f.extra["b"][1], color="C0", scale=None, width=0.002,
                  label="particles")
        a1.legend(fontsize=7, loc="upper right")
    a1.set_aspect("equal")
    a1.set_title(f"b at t = {f.t:.3g} ({scene['scheme']['name']})", fontsize=9)
    ts = [r.t for r in records]
    es = [errors(scene, r, r.t) for r in records]
    a2.plot(ts, [e["kinetic_energy_left"] for e in es], "o-", label="kinetic energy left")
    a2.plot(ts, [e["angular_momentum_left"] for e in es], "s-", label="angular momentum left")
    if "b_err_rms" in es[0]:
        a2.plot(ts, [e["b_err_rms"] for e in es], "^-", label="|b - b_exact|/b0 rms")
    a2.set_xlabel("t")
    a2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
