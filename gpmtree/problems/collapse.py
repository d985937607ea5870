"""Gas in the smoothed point mass of eq. 19 (or a harmonic well): collapse and hydrostatic equilibrium (Maron & Howes
2003 sec. 4.5 and sec. 5; issue "Gravity and collapse").

Set-up (3-D, open domain): the scene's [particles] arrangement over the domain's cube, kept
inside the sphere |s - centre| < R (``problem.radius``) and stretched radially,
r = R (s/R)^p with p = ``problem.stretch`` (p > 1 puts more particles near the centre: the
number density goes as r^(-3 (p - 1)/p); each particle's volume is the lattice cell's times the
Jacobian p (r/s)^3).  GPM does not tie mass density to particle density (sec. 5), so the
particles' masses m = rho V carry the profile.  The gas is at rest with the mass
``problem.gas_mass`` and either a uniform density (``start = "uniform"``: it collapses and must
settle) or the exact isothermal equilibrium (``start = "equilibrium"``: it must stay).

Thermodynamics: the code has the adiabatic equation of state only, P = (gamma - 1) rho e.
``problem.eos = "isothermal"`` sets e = c^2/(gamma - 1) with c = ``problem.cs``, so P/rho = c^2,
and the scene runs gamma = 1 + 1e-4: e then changes by (gamma - 1) |d ln rho| per unit e, i.e.
P/rho by 1e-4 ln(rho_c/rho_edge) (5e-4 over a contrast of e^5), and the viscous heating of the
collapse (of order |Phi| per unit mass, a few c^2) by (gamma - 1) |Phi|/c^2 ~ 5e-4: isothermal
to < 1e-3.  The reference is the exact isothermal equilibrium (no polytropic correction).
``eos = "adiabatic"`` sets e = c^2/(gamma (gamma - 1)) (adiabatic sound speed c, uniform
entropy at t = 0); its reference is the hydrostatic polytrope P = K rho^gamma with the initial K
(exact for the "equilibrium" start; the collapse raises the entropy, so only indicative there).

Reference, isothermal: rho(r) = A exp(-Phi(r)/c^2), Phi of eq. 19 (gpmtree.gravity), the
constant A fixed by the mass: the gas mass measured inside r_n, the radius that holds the
fraction ``norm_fraction`` of the mass at that time, equals the integral of rho over r < r_n
(the edge of a collapsed cloud is not known beforehand; inside it the profile's shape is
exact).  Adiabatic: rho = (rho_c^(gamma-1) - (gamma-1)/(gamma K) (Phi - Phi(0)))^(1/(gamma-1)),
rho_c fixed the same way.

Errors at every output: ``balance_median`` and ``balance_p90``, the median and 90th
percentile over the particles between r_min and r_n of the hydrostatic imbalance
|grad P/rho + grad Phi| / |grad Phi| (the store's ``gbalance``: |a_total| / |a_grav|; 0 in
equilibrium, 1 without pressure support); in log-spaced shells from r_min (``problem.r_min``) to the outermost
particle, those holding >= ``problem.shell_min`` particles: e_k = sum rho_i / sum rho_ref(r_i)
- 1 (the shell's mean density against the reference at the same points); ``profile_err_max``
(max |e_k|), ``profile_err_rms`` (rms over the shells), ``shells``; ``kinetic`` (sum m v^2/2)
and ``kinetic_rel`` (against sum m |Phi|, the depth of the well); ``r_n``; ``rho_c_rel``: the
innermost shell's e_k.
"""

from __future__ import annotations

import numpy as np

from gpmtree import gravity as grav
from gpmtree.ics import arrange
from gpmtree.parallel.reduce import exact_sums
from gpmtree.problems.base import Reducer, Setup, State, box_of
from gpmtree.scene import Key, Scene

DESCRIPTION = "gas in the eq.-19 smoothed point mass: collapse to / stay in hydrostatic equilibrium"

PARAMS = {
    "start": Key(str, "uniform", "initial gas: uniform density at rest (collapses), or the exact "
                 "equilibrium", choices=("uniform", "equilibrium")),
    "eos": Key(str, "isothermal", "thermal set-up and reference: isothermal (run with gamma "
               "close to 1) or adiabatic (uniform entropy)", choices=("isothermal", "adiabatic")),
    "radius": Key(float, 1.0, "radius R of the gas sphere", lo=0.0, lo_open=True),
    "stretch": Key(float, 1.0, "radial stretch p: r = R (s/R)^p (1: uniform particle density)",
                   lo=1.0, hi=4.0),
    "gas_mass": Key(float, 1.0, "total gas mass", lo=0.0, lo_open=True),
    "cs": Key(float, 0.5, "sound speed c (isothermal: P/rho = c^2; adiabatic: gamma P/rho)",
              lo=0.0, lo_open=True),
    "r_min": Key(float, 0.02, "inner edge of the innermost error shell", lo=0.0, lo_open=True),
    "shells": Key(int, 16, "log-spaced error shells from r_min to the outermost particle", lo=1),
    "shell_min": Key(int, 100, "shells holding fewer particles are left out of the errors", lo=1),
    "norm_fraction": Key(float, 0.9, "the reference's constant from the mass inside the radius "
                         "holding this fraction of it", lo=0.0, hi=1.0, lo_open=True),
}


def _check(scene: Scene) -> None:
    from gpmtree.scene import SceneError

    if int(scene["domain"]["dim"]) != 3:
        raise SceneError(f"{scene.path}: problem 'collapse' needs domain.dim = 3")
    if scene["physics"]["gravity"] != "external" or scene["gravity"]["potential"] == "uniform":
        raise SceneError(f"{scene.path}: problem 'collapse' needs physics.gravity = 'external' and a "
                         f"radial gravity.potential ('point_mass' or 'harmonic')")


def centre(scene: Scene) -> np.ndarray:
    return np.asarray(scene["gravity"]["centre"], dtype=float)


def potential(scene: Scene, r: np.ndarray) -> np.ndarray:
    """Phi(r) of the scene's radial potential: eq. 19's point mass (Phi(inf) = 0) or the
    harmonic well (Phi(centre) = 0)."""
    g = scene["gravity"]
    r = np.asarray(r, dtype=float)
    if g["potential"] == "harmonic":
        return 0.5 * float(g["omega"]) ** 2 * r * r
    return grav.point_mass_potential(r, float(g["G"]) * float(g["mass"]), float(g["r0"]))


def stretched_sphere(scene: Scene, centre: np.ndarray, R: float, p: float) -> tuple[np.ndarray, np.ndarray]:
    """The scene's [particles] arrangement over the domain, kept inside |s - centre| < R and
    stretched radially, r = R (s/R)^p: positions (3, N) and volumes (N,) (the lattice cell's
    times the Jacobian p (r/s)^3), in index order, the same on all ranks."""
    part = scene["particles"]
    origin, box = box_of(scene)
    n = tuple(int(v) for v in part["n"])
    s = arrange(part["arrangement"], n, origin, box, part["jitter"], part["seed"])
    c = np.asarray(centre, dtype=float)[:, None]
    d = s - c
    rs = np.sqrt(np.sum(d * d, axis=0))
    keep = (rs < R) & (rs > 0.0)
    d, rs = d[:, keep], rs[keep]
    r = R * (rs / R) ** p
    vol = float(np.prod(box)) / float(np.prod(n)) * p * (r / rs) ** 3
    return np.asfortranarray(c + d * (r / rs)), vol


def _all_points(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Every particle's position (3, N) and volume (N,), in index order (the same on all ranks)."""
    q = scene["problem"]
    return stretched_sphere(scene, centre(scene), float(q["radius"]), float(q["stretch"]))


def count(scene: Scene) -> int:
    _check(scene)
    return int(_all_points(scene)[1].size)


def _thermal(scene: Scene) -> tuple[float, float]:
    """(e, gamma): the specific internal energy of the set-up and the adiabatic index."""
    g, c = float(scene["physics"]["gamma"]), float(scene["problem"]["cs"])
    if scene["problem"]["eos"] == "isothermal":
        return c * c / (g - 1.0), g
    return c * c / (g * (g - 1.0)), g


def profile_shape(scene: Scene, r: np.ndarray, K: float | None = None) -> np.ndarray:
    """The equilibrium density up to its constant, as a function of r (1 at r = 0).

    Isothermal: exp(-(Phi - Phi0)/c^2).  Adiabatic (P = K rho^gamma, K given or the set-up's
    for unit central density): (1 - (gamma-1)/(gamma K) (Phi - Phi0))^(1/(gamma-1)), 0 beyond."""
    phi = potential(scene, r) - potential(scene, np.zeros(1))[0]
    c = float(scene["problem"]["cs"])
    if scene["problem"]["eos"] == "isothermal":
        return np.exp(-phi / (c * c))
    g = float(scene["physics"]["gamma"])
    if K is None:
        K = c * c / g  # unit central density: gamma K = c^2
    base = np.maximum(1.0 - (g - 1.0) / (g * K) * phi, 0.0)
    return base ** (1.0 / (g - 1.0))


def _shell_integral(scene: Scene, rmax: float) -> float:
    """int_0^rmax 4 pi r^2 shape(r) dr (Simpson, 4001 points: converged to ~1e-12)."""
    r = np.linspace(0.0, rmax, 4001)
    f = 4.0 * np.pi * r * r * profile_shape(scene, r)
    hstep = r[1] - r[0]
    return float(hstep / 3.0 * (f[0] + f[-1] + 4.0 * np.sum(f[1:-1:2]) + 2.0 * np.sum(f[2:-1:2])))


def initial_conditions(scene: Scene, start: int = 0, stop: int | None = None) -> Setup:
    _check(scene)
    q = scene["problem"]
    pos, vol = _all_points(scene)
    stop = pos.shape[1] if stop is None else stop
    pos, vol = np.asfortranarray(pos[:, start:stop]), vol[start:stop]
    R, M = float(q["radius"]), float(q["gas_mass"])
    r = np.sqrt(np.sum((pos - centre(scene)[:, None]) ** 2, axis=0))
    if q["start"] == "uniform":
        rho = np.full(r.size, M / (4.0 / 3.0 * np.pi * R**3))
    else:
        rho = M / _shell_integral(scene, R) * profile_shape(scene, r)
    e, _ = _thermal(scene)
    if q["eos"] == "adiabatic" and q["start"] == "equilibrium":
        # uniform entropy: P = K rho^gamma with K fixed at the centre (e = c^2/(g(g-1)) there)
        g = float(scene["physics"]["gamma"])
        rho_c = M / _shell_integral(scene, R)
        u = e * (rho / rho_c) ** (g - 1.0)
    else:
        u = np.full(r.size, e)
    return Setup(pos, vol, rho, np.zeros_like(pos), u)


def reference(scene: Scene, x: np.ndarray, t: float, amplitude: float = 1.0) -> dict:
    """Equilibrium density at positions x (3, N), with the constant ``amplitude`` (see errors)."""
    r = np.sqrt(np.sum((x - centre(scene)[:, None]) ** 2, axis=0))
    return {"rho": amplitude * profile_shape(scene, r), "r": r}


def _radii(scene: Scene, state: State) -> np.ndarray:
    return np.sqrt(np.sum((state.pos - centre(scene)[:, None]) ** 2, axis=0))


def norm_radius(scene: Scene, r: np.ndarray, m: np.ndarray, red: Reducer) -> tuple[float, float]:
    """(r_n, M(< r_n)): the radius holding the fraction norm_fraction of the mass (to 1/4000 of
    the outermost radius) and the mass inside it, over all ranks."""
    rmax = red.max(float(np.max(r, initial=0.0)))
    edges = np.linspace(0.0, rmax * (1.0 + 1e-12), 4001)
    b = np.clip(np.searchsorted(edges, r, side="right") - 1, 0, 3999)
    from gpmtree.parallel.reduce import exact_grouped_sums

    hist = exact_grouped_sums(red.comm, b, m, 4000)
    cum = np.cumsum(hist)
    k = int(np.searchsorted(cum, float(scene["problem"]["norm_fraction"]) * cum[-1]))
    return float(edges[k + 1]), float(cum[k])


def _kinetic(state: State, red: Reducer) -> float:
    return float(exact_sums(red.comm, [0.5 * state.mass * np.sum(state.vel**2, axis=0)])[0])


def shell_errors(scene: Scene, state: State, red: Reducer) -> dict:
    """Per-shell errors against the mass-normalised reference (module docstring)."""
    q = scene["problem"]
    r = _radii(scene, state)
    rn, mn = norm_radius(scene, r, state.mass, red)
    amp = mn / _shell_integral(scene, rn)
    ref = amp * profile_shape(scene, r)
    rmax = red.max(float(np.max(r, initial=0.0)))
    nsh = int(q["shells"])
    edges = np.geomspace(float(q["r_min"]), rmax * (1.0 + 1e-12), nsh + 1)
    b = np.searchsorted(edges, r, side="right") - 1
    inside = (b >= 0) & (b < nsh)
    from gpmtree.parallel.reduce import exact_grouped_sums

    bi = np.where(inside, b, 0)
    cnt = red.sum(np.bincount(bi[inside], minlength=nsh).astype(np.float64))
    srho = exact_grouped_sums(red.comm, bi, np.where(inside, state.rho, 0.0), nsh)
    sref = exact_grouped_sums(red.comm, bi, np.where(inside, ref, 0.0), nsh)
    ok = cnt >= int(q["shell_min"])
    err = np.where(ok, srho / np.where(ok, sref, 1.0) - 1.0, np.nan)
    return {"edges": edges, "count": cnt, "err": err, "ok": ok, "r_n": rn, "amplitude": amp}


def errors(scene: Scene, state: State, t: float, red: Reducer) -> dict:
    s = shell_errors(scene, state, red)
    e = s["err"][s["ok"]]
    r = _radii(scene, state)
    depth = float(exact_sums(red.comm, [state.mass * np.abs(potential(scene, r))])[0])
    kin = _kinetic(state, red)
    bal = {}
    if "gbalance" in state.extra:   # |grad P/rho + grad Phi| / |grad Phi| over r_min < r < r_n
        b = state.extra["gbalance"][(r > float(scene["problem"]["r_min"])) & (r < s["r_n"])]
        ball = b if red.comm is None or red.comm.size == 1 else red.comm.allgatherv(b[None, :])[0]
        bal = {"balance_median": float(np.median(ball)) if ball.size else float("nan"),
               "balance_p90": float(np.percentile(ball, 90)) if ball.size else float("nan")}
    return {**bal,
        "profile_err_max": float(np.max(np.abs(e))) if e.size else float("nan"),
        "profile_err_rms": float(np.sqrt(np.mean(e * e))) if e.size else float("nan"),
        "rho_c_rel": float(e[0]) if e.size else float("nan"),
        "shells": int(e.size),
        "r_n": s["r_n"],
        "kinetic": kin,
        "kinetic_rel": kin / depth,
    }


def plot(scene: Scene, records: list[State], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    red = Reducer()
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.5))
    final = records[-1]
    for rec, col in ((records[0], "0.6"), (final, "C0")):
        r = _radii(scene, rec)
        ax[0].loglog(r, rec.rho, ".", ms=1.5, color=col, label=f"particles t = {rec.t:.3g}")
    s = shell_errors(scene, final, red)
    rr = np.geomspace(float(scene["problem"]["r_min"]) / 2, s["edges"][-1], 300)
    ax[0].loglog(rr, s["amplitude"] * profile_shape(scene, rr), "k-", lw=1,
                 label=f"equilibrium ({scene['problem']['eos']}), mass-normalised")
    ax[0].set(xlabel="r", ylabel="density", title="radial profile")
    ax[0].legend(fontsize=8)
    mid = np.sqrt(s["edges"][1:] * s["edges"][:-1])
    ax[1].semilogx(mid[s["ok"]], 100 * s["err"][s["ok"]], "o-", label=f"t = {final.t:.3g}")
    if len(records) > 1:
        s0 = shell_errors(scene, records[0], red)
        ax[1].semilogx(mid[s0["ok"]], 100 * s0["err"][s0["ok"]], "s--", color="0.6", label=f"t = {records[0].t:.3g}")
    ax[1].axhline(0.0, color="k", lw=0.5)
    ax[1].set(xlabel="r (shells holding >= %d particles)" % int(scene["problem"]["shell_min"]),
              ylabel="shell density error (%)", title="profile error")
    ax[1].legend(fontsize=8)
    later = [rec for rec in records if rec.t > 0.0]      # at rest at t = 0
    ax[2].semilogy([rec.t for rec in later], [errors(scene, rec, rec.t, red)["kinetic_rel"] for rec in later], "o-")
    ax[2].set(xlabel="t", ylabel="kinetic energy / sum m|Phi|", title="residual kinetic energy")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
