"""Sod shock tube (Sod 1978; Maron & Howes 2003 sec. 4.4, fig. 11; exact Riemann solution).

The tube runs along x (times redundant directions) with the interface at x = 0: left state
(rho, p) = (1, 1), right state (0.125, 0.1), gamma from the scene (1.4 as in Sod's paper).
Three layouts: a periodic tube [-1, 1), whose second, mirrored interface at x = +-1 sends waves
that stay out of the measured region |x| < 0.5 until t ~ 0.28 (shock speed 1.75 from x = 1,
rarefaction head c_L = 1.18 from x = -1); an open tube (x not periodic) a little longer
than the measured region, whose end particles stay in their uniform states until the waves
arrive (a GPM fit of a uniform field is exactly flat even one-sided: the paper's gradient form
only); or an open tube whose particles with |x| >= problem.fixed are boundary particles held in
their initial state (as Phantom's set-up does): they act on their neighbours but neither move
nor change, so the conservative form, whose force on a one-sided neighbourhood is that of a
free surface, sees a tube that continues.  Until t = 0.2 no wave reaches |x| = 0.5 (rarefaction
head at -0.237, shock at +0.350), so a boundary at 0.5 is exact.  The boundary layer must be
wider than the reach of the fits next to it (2 h, and the one-sided h at the very end).

GPM particles are a uniform lattice with masses rho V (density is a particle property, sec. 3.1;
problem.layout = "uniform"), or equal-mass lattices ("equal_mass", sec. 5: GPM allows both) as
SPH needs: the right half coarser by (rho_L/rho_R)^(1/d) per axis.  Initial discontinuities are
smoothed with the first-order GPM average (sec. 5, problem.smooth = f_sm).

Errors (against gpmtree.analysis.riemann): the mean per-particle L1 errors of rho, P, v_x and e
in |x| < problem.measure, the volume-weighted L1(rho) sum V |rho - rho_exact| / sum V (V = m/rho,
independent of how the particles are spaced), and the rms scatter of rho across the redundant
directions.
"""

from __future__ import annotations

import numpy as np

from gpmtree.analysis.riemann import exact_riemann, wave_speeds
from gpmtree.ics import arrange
from gpmtree.parallel.reduce import exact_sums
from gpmtree.problems.base import (Reducer, Setup, State, box_of, default_positions, lattice_count,
                                   redundant_scatter)
from gpmtree.scene import Key, Scene

DESCRIPTION = "Sod shock tube against the exact Riemann solution"

PARAMS = {
    "rho_left": Key(float, 1.0, "left density", lo=0.0, lo_open=True),
    "p_left": Key(float, 1.0, "left pressure", lo=0.0, lo_open=True),
    "rho_right": Key(float, 0.125, "right density", lo=0.0, lo_open=True),
    "p_right": Key(float, 0.1, "right pressure", lo=0.0, lo_open=True),
    "measure": Key(float, 0.5, "errors are measured in |x| < measure", lo=0.0, lo_open=True),
    "smooth": Key(float, 1.0, "initial smoothing fraction f_sm (sec. 5)", lo=0.0, hi=1.0),
    "bins": Key(int, 200, "x bins for the redundant-direction scatter", lo=1),
    "fixed": Key(float, 0.0, "particles with |x| >= fixed are boundary particles held in their initial state "
                             "(0: none; at least problem.measure)", lo=0.0),
    "layout": Key(str, None, "GPM particles: a uniform lattice with masses rho V (the default) or equal-mass "
                             "lattices; SPH always uses equal masses (not given)", choices=("uniform", "equal_mass")),
}


def _states(scene: Scene):
    q = scene["problem"]
    return (q["rho_left"], 0.0, q["p_left"]), (q["rho_right"], 0.0, q["p_right"])


def _check_box(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """The interface sits at x = 0; the tube must extend past the measured region on both sides,
    and boundary particles (problem.fixed) must lie outside it and inside the tube."""
    from gpmtree.scene import SceneError

    origin, box = box_of(scene)
    w = scene["problem"]["measure"]
    if not (origin[0] < -w and origin[0] + box[0] > w):
        raise SceneError(f"{scene.path}: the sod tube [{origin[0]}, {origin[0] + box[0]}) must contain the measured "
                         f"region |x| < problem.measure = {w} (domain.origin, domain.box)")
    if scene["scheme"]["name"] == "sph" and scene["problem"]["layout"] is not None:
        raise SceneError(f"{scene.path}: problem.layout = {scene['problem']['layout']!r} is only meaningful with "
                         f"scheme.name = 'gpm' (SPH always uses equal-mass lattices; leave it out)")
    f = scene["problem"]["fixed"]
    if f > 0.0 and f < w:
        raise SceneError(f"{scene.path}: problem.fixed = {f} would hold particles of the measured region |x| < "
                         f"problem.measure = {w} fixed (it must be 0 or at least {w})")
    if f > 0.0 and not (origin[0] < -f and origin[0] + box[0] > f):
        raise SceneError(f"{scene.path}: problem.fixed = {f} leaves no boundary particles in the tube "
                         f"[{origin[0]}, {origin[0] + box[0]}) (domain.origin, domain.box)")
    return origin, box


def fixed_particles(scene: Scene) -> bool:
    """Boundary particles |x| >= problem.fixed (the optional hook of gpmtree.problems)."""
    return scene["problem"]["fixed"] > 0.0


def _equal_mass(scene: Scene) -> bool:
    return scene["scheme"]["name"] == "sph" or scene["problem"]["layout"] == "equal_mass"


def _equal_mass_lattices(scene: Scene):
    """Equal-mass lattices: the right half coarser by (rho_L/rho_R)^(1/d) per axis."""
    origin, box = _check_box(scene)
    (rl, _, _), (rr, _, _) = _states(scene)
    n = [int(v) for v in scene["particles"]["n"]]
    ratio = (rl / rr) ** (1.0 / len(n))
    lbox, rbox = box.copy(), box.copy()
    lbox[0], rbox[0] = -origin[0], origin[0] + box[0]
    nl = [max(1, int(round(n[0] * lbox[0] / box[0]))), *n[1:]]
    nr = [max(1, int(round(v / ratio))) for v in nl]
    nr[0] = max(1, int(round(nr[0] * rbox[0] / lbox[0])))
    o2 = origin.copy()
    o2[0] = 0.0
    return (tuple(nl), origin, lbox), (tuple(nr), o2, rbox)


def count(scene: Scene) -> int:
    if not _equal_mass(scene):
        return lattice_count(scene)
    (nl, _, _), (nr, _, _) = _equal_mass_lattices(scene)
    return int(np.prod(nl) + np.prod(nr))


def _equal_mass_positions(scene: Scene, start: int, stop: int):
    part = scene["particles"]
    parts, vols = [], []
    offset = 0
    for k, (n, o, b) in enumerate(_equal_mass_lattices(scene)):
        total = int(np.prod(n))
        a, z = max(start - offset, 0), min(stop - offset, total)
        if z > a:
            parts.append(arrange(part["arrangement"], n, o, b, part["jitter"], part["seed"] + k, a, z))
            vols.append(np.full(z - a, np.prod(b) / total))
        offset += total
    ndim = len(part["n"])
    pos = np.asfortranarray(np.hstack(parts)) if parts else np.zeros((ndim, 0), order="F")
    return pos, (np.concatenate(vols) if vols else np.zeros(0))


def initial_conditions(scene: Scene, start: int = 0, stop: int | None = None) -> Setup:
    _check_box(scene)
    stop = count(scene) if stop is None else stop
    if _equal_mass(scene):
        pos, vol = _equal_mass_positions(scene, start, stop)
    else:
        pos, vol = default_positions(scene, start, stop)
    (rl, _, pl), (rr, _, pr) = _states(scene)
    g = scene["physics"]["gamma"]
    left = pos[0] < 0.0
    rho = np.where(left, rl, rr)
    p = np.where(left, pl, pr)
    fixed = np.abs(pos[0]) >= scene["problem"]["fixed"] if fixed_particles(scene) else None
    return Setup(pos, vol, rho, np.zeros_like(pos, order="F"), p / ((g - 1.0) * rho), fixed=fixed)


def reference(scene: Scene, x: np.ndarray, t: float) -> dict[str, np.ndarray]:
    """Exact solution for the interface at 0 (valid in the measured region)."""
    left, right = _states(scene)
    sol = exact_riemann(np.asarray(x[0]), t, left, right, scene["physics"]["gamma"], 0.0)
    return {"rho": sol["rho"], "vx": sol["v"], "p": sol["p"], "u": sol["u"]}


def errors(scene: Scene, state: State, t: float, red: Reducer | None = None) -> dict[str, float]:
    red = red or Reducer()
    m = np.abs(state.pos[0]) < scene["problem"]["measure"]
    x = state.pos[:, m]
    ref = reference(scene, x, t)
    # reproducible sums (the same bits for any rank count and storage order)
    vol = state.mass[m] / state.rho[m]
    drho = np.abs(state.rho[m] - ref["rho"])
    sums = exact_sums(red.comm, [drho, np.abs(state.pres[m] - ref["p"]),
                                 np.abs(state.vel[0, m] - ref["vx"]), np.abs(state.u[m] - ref["u"]),
                                 np.ones(int(np.count_nonzero(m))), vol * drho, vol])
    cnt = max(sums[4], 1.0)
    out = {"rho_L1": float(sums[0] / cnt), "p_L1": float(sums[1] / cnt), "v_L1": float(sums[2] / cnt),
           "e_L1": float(sums[3] / cnt), "measured_particles": int(sums[4]),
           "rho_L1_volume": float(sums[5] / max(sums[6], 1e-300))}
    if t > 0.0:
        out.update(_l1_shares(scene, x[0], drho, state.h[m], t, cnt, red))
    if state.pos.shape[0] > 1:
        w = 2.0 * scene["problem"]["measure"]
        out["rho_scatter_redundant"] = redundant_scatter(x[0], state.rho[m], scene["problem"]["bins"], -0.5 * w, w,
                                                         red)
    return out


def _l1_shares(scene: Scene, x: np.ndarray, err: np.ndarray, h: np.ndarray, t: float, cnt: float,
               red: Reducer) -> dict[str, float]:
    """Where L1(rho) comes from: its parts (summing to rho_L1) within 2 h_max of the left wave
    (a fan from head to tail, or a shock), of the contact and of the right wave, and elsewhere."""
    w = 2.0 * red.max(float(np.max(h, initial=0.0)))
    left, right = _states(scene)
    waves = wave_speeds(left, right, scene["physics"]["gamma"])
    parts, rest = [], np.ones(x.shape, dtype=bool)
    for name in ("left", "contact", "right"):
        a, b = waves[name]
        inside = (x > a * t - w) & (x < b * t + w) & rest
        rest &= ~inside
        parts.append(np.where(inside, err, 0.0))
    parts.append(np.where(rest, err, 0.0))
    sums = exact_sums(red.comm, parts)
    return {f"rho_L1_{k}": float(v / cnt) for k, v in zip(("left_wave", "contact", "right_wave", "elsewhere"), sums)}


def plot(scene: Scene, records: list[State], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    final = records[-1]
    xs = np.linspace(-0.5, 0.5, 1000)
    ref = reference(scene, xs[None, :], final.t)
    fig, axes = plt.subplots(2, 2, figsize=(9, 6.5), sharex=True)
    panels = [("rho", final.rho, "density"), ("p", final.pres, "pressure"), ("u", final.u, "energy e"),
              ("vx", final.vel[0], "velocity v_x")]
    shown = np.abs(final.pos[0]) <= 0.5
    for ax, (key, val, label) in zip(axes.flat, panels):
        ax.plot(final.pos[0][shown], val[shown], ".", ms=1.5, color="C0", alpha=0.5, label=f"{scene['scheme']['name'].upper()}")
        ax.plot(xs, ref[key], "k-", lw=1.0, label="exact")
        ax.set_ylabel(label)
        ax.set_xlim(-0.5, 0.5)
    for ax in axes[1]:
        ax.set_xlabel("x")
    axes[0, 0].legend(fontsize=8)
    e = errors(scene, final, final.t)
    fig.suptitle(f"Sod, {final.pos.shape[0]}-D, {final.pos.shape[1]} particles, t = {final.t:.3g}: "
                 f"L1(rho) = {e['rho_L1']:.3e}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
