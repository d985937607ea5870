"""Work-precision charts (issue "Speed against accuracy"): error against wall time and against
particle count over a ladder of resolutions, for GPM order 1, GPM order 2, GPM order 1 in
conservative form with the continuous weight (Sod only, see wave_methods) and reference SPH,
and for Euler against kick-drift-kick.

    gpmtree charts [--out reports/charts] [--quick] [--only soundwave,sod,sod_3d,soundwave_3d,mhd_wave,vortex,collapse]

* linear sound wave (runs/hydro/soundwave_2d.toml, one period, pseudo-random lattice with
  jitter 0.25 so the fit order matters, h = 3.13 spacings): L1 error of v_x in units of the
  amplitude against the analytic wave;
* Sod tube (runs/hydro/sod_2d.toml, t = 0.2, GPM h = 3 spacings, SPH and conservative GPM
  28 neighbours): mean L1 density error per particle against the exact Riemann solution;
* 3-D Sod tube for time to accuracy (runs/hydro/sod_3d_fast.toml and its lower rungs, each run
  under ``mpirun -n 2`` and timed as a whole command): L1(rho) per particle and volume-weighted,
  with the peer's points (Phantom, measured elsewhere: analysis/data/peers_sod3d.csv);
* 3-D sound wave (runs/hydro/soundwave_3d.toml on a 2 x 2 cross-section, 16-128 per wavelength,
  GPM order 1 and 3 at kdk CFL 0.2 and order 3 at 0.05): |omega/k - c_s|/c_s against wall time
  and against particles per wavelength, with the peers' points (analysis/data/peers_sound_wave_3d.csv);
* fast MHD wave at 45 degrees (runs/mhd/linear_wave.toml, one period): phase-speed error, GPM
  order 1 and 2 and the reference SPMHD (MHD_METHODS);
* magnetized vortex (runs/mhd/vortex.toml): rms error of b against the kinematic solution
  (and the kinetic energy left), same methods;
* isothermal collapse (runs/gravity/collapse_isothermal.toml): the final density profile's
  largest shell error against the exact hydrostatic equilibrium, GPM order 2 and 1.
Each chart names the method that reaches a common error level (the second smallest of the
methods' best errors) soonest, by log-log interpolation of wall time against error.  Writes PNG and CSV per problem.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

METHODS = [  # label, scheme, order, form (GPM), integrator, cfl
    ("GPM order 1, kdk", "gpm", 1, "gradient", "kdk", 0.1),
    ("GPM order 2, kdk", "gpm", 2, "gradient", "kdk", 0.1),
    ("GPM cons. order 1, kdk", "gpm", 1, "conservative", "kdk", 0.1),
    ("SPH, kdk", "sph", 1, "gradient", "kdk", 0.1),
    ("GPM order 2, Euler", "gpm", 2, "gradient", "euler", 0.0125),
]


def wave_methods() -> list[tuple]:
    """The wave ladder's methods: all but the conservative form, whose zeroth-order error on the
    ladder's pseudo-random particles (a uniform pressure is not force-free) leaves 12-24
    amplitudes of velocity noise at 16-64 particles per wavelength, and whose steps then
    shrink so far that the 128 rung ran for over 10 minutes (stopped); it is a shock scheme for ordered
    particles (README, "Conservative form")."""
    return [m for m in METHODS if m[3] != "conservative"]


def _scheme(scheme: str, order: int, form: str) -> list[str]:
    """Scene overrides of a method; the conservative form runs with the continuous weight, as its
    scenes do (sod_2d_conservative.toml)."""
    if scheme != "gpm":
        return [f"scheme.name={scheme}", "scheme.order=1"]   # the base scenes may set a GPM order
    weight = "gaussian_c0" if form == "conservative" else "gaussian"
    return [f"scheme.name={scheme}", f"scheme.order={order}", f"scheme.form={form}", f"scheme.weight={weight}"]


def _runs() -> Path:
    here = Path.cwd() / "runs"
    return here if (here / "hydro").is_dir() else Path(__file__).resolve().parent.parent / "runs"


def wave_ladder(quick: bool) -> list[dict]:
    from gpmtree.driver import run_scene

    rows = []
    for nx in ([16, 32] if quick else [16, 32, 64, 128]):
        for label, scheme, order, form, integ, cfl in wave_methods():
            if integ == "euler" and nx > (32 if quick else 64):
                continue   # Euler's tiny steps: the ladder's top rung would dominate the run time
            ov = [f"particles.n=[{nx},{max(nx // 8, 2)}]", "particles.arrangement=pseudorandom",
                  f"smoothing.h={3.126 / nx}", *_scheme(scheme, order, form),
                  f"time.integrator={integ}", f"time.cfl={cfl}", "time.t_end=1.0", "output.times=[]",
                  "output.plots=false", "smoothing.skin=0.2"]
            _, m = run_scene(_runs() / "hydro/soundwave_2d.toml", ov)
            rows.append({"problem": "soundwave", "method": label, "particles": m["particles"],
                         "wall_s": m["wall_time_s"], "error": m["errors"]["v_L1"], "steps": m["steps"]})
            print(f"  wave nx={nx:4d} {label:24s} L1 {rows[-1]['error']:.3e}  {m['wall_time_s']:.2f} s", flush=True)
    return rows


def sod_ladder(quick: bool) -> list[dict]:
    from gpmtree.driver import run_scene

    rows = []
    for nx in ([100, 200] if quick else [200, 400, 800]):
        for label, scheme, order, form, integ, cfl in METHODS:
            if integ == "euler" and nx > (100 if quick else 400):
                continue   # Euler's CFL of 0.0125: the top rung would dominate the run time
            spacing = 2.0 / nx
            # SPH's equal-mass particles are (rho_L/rho_R)^(1/2) sparser on the right: it needs
            # a variable h (28 neighbours = h of 3 spacings in 2-D); GPM's lattice is uniform.
            # Conservative GPM runs as its scene does (sod_2d_conservative.toml): h adapted to
            # 28 +- 10 % neighbours, so the expanded gas keeps its neighbours
            smooth = (["smoothing.mode=neighbours", "smoothing.neighbours=28"] if scheme == "sph"
                      else ["smoothing.mode=neighbours", "smoothing.neighbours=28", "smoothing.tolerance=0.1"]
                      if form == "conservative" else [f"smoothing.h={3.0 * spacing}"])
            ov = [f"particles.n=[{nx},{max(nx // 40, 4)}]", f"domain.box=[2.0,{max(nx // 40, 4) * spacing}]",
                  *smooth, *_scheme(scheme, order, form),
                  f"time.integrator={integ}", f"time.cfl={cfl}", "output.times=[]", "output.plots=false"]
            try:
                _, m = run_scene(_runs() / "hydro/sod_2d.toml", ov)
            except FloatingPointError as e:
                print(f"  sod nx={nx} {label}: failed ({e})", flush=True)
                continue
            rows.append({"problem": "sod", "method": label, "particles": m["particles"], "wall_s": m["wall_time_s"],
                         "error": m["errors"]["rho_L1"], "steps": m["steps"]})
            print(f"  sod  nx={nx:4d} {label:24s} L1 {rows[-1]['error']:.3e}  {m['wall_time_s']:.2f} s", flush=True)
    return rows


#: 3-D Sod rungs of runs/hydro/sod_3d_fast.toml (issue "Time to accuracy"): lattice spacing, particles
#: across the tube's fixed 0.035 cross-section; the tube is [-L, L) with L the measured half-length
#: 0.5 rounded up to whole planes plus the 12-plane boundary layer
SOD3D_RUNGS = {"quick": [(0.007, 5)],
               "full": [(0.007, 5), (0.005, 7), (0.0035, 10), (0.0025, 14), (0.0021875, 16)]}


def sod3d_overrides(spacing: float, across: int) -> list[str]:
    """Scene overrides of one rung of the 3-D Sod ladder (the scene's own rung: 0.0025, 14)."""
    half = int(np.ceil(0.5 / spacing - 1e-9)) + 12
    length = half * spacing
    width = across * spacing
    return [f"particles.n=[{2 * half},{across},{across}]", f"domain.box=[{2 * length:.10g},{width:.10g},{width:.10g}]",
            f"domain.origin=[{-length:.10g},0,0]"]


def sod3d_ladder(quick: bool) -> list[dict]:
    from gpmtree.bench import run_scene_command

    rows = []
    for spacing, across in SOD3D_RUNGS["quick" if quick else "full"]:
        ov = [*sod3d_overrides(spacing, across), "output.plots=false"]
        m, wall = run_scene_command(_runs() / "hydro/sod_3d_fast.toml", ov, ranks=2)
        e = m["errors"]
        rows.append({"problem": "sod_3d", "method": "GPM cons. order 1, CFL 0.3, 2 ranks", "particles": m["particles"],
                     "measured": e["measured_particles"], "wall_s": wall, "loop_s": m["wall_time_s"],
                     "error": e["rho_L1"], "error_volume": e["rho_L1_volume"], "steps": m["steps"],
                     "ranks": m["ranks"], "spacing": spacing, "across": across})
        print(f"  sod3d spacing {spacing} ({across} across): L1 {e['rho_L1']:.3e} (volume {e['rho_L1_volume']:.3e}) "
              f"{m['particles']} particles, {m['steps']} steps, {wall:.1f} s", flush=True)
    return rows


def _peers_csv(name: str) -> list[dict]:
    """Rows of a packaged peers' file (gpmtree/analysis/data/NAME; '#' lines are its source)."""
    from importlib.resources import files

    text = (files("gpmtree.analysis") / "data" / name).read_text()
    return list(csv.DictReader(line for line in text.splitlines() if not line.startswith("#")))


def sod3d_peers() -> list[dict]:
    """The peer's 3-D Sod points (Phantom, measured elsewhere on a machine like this one)."""
    return [{"method": f"Phantom {r['kernel']} {r['neighbours']} (measured elsewhere)", "particles": int(r["particles"]),
             "wall_s": float(r["wall_s"]), "error": float(r["L1_rho"])} for r in _peers_csv("peers_sod3d.csv")]


#: 3-D sound wave ladder (issue "Time to accuracy", target 3; runs/hydro/soundwave_3d.toml): label,
#: order, CFL; 58 neighbours, kdk, lattice, on a 2 x 2 periodic cross-section (on the lattice the
#: same phase speed as 12 x 12 to 1e-15: README "3-D sound wave")
WAVE3D_METHODS = [("GPM-1, kdk CFL 0.2", 1, 0.2), ("GPM-3, kdk CFL 0.2", 3, 0.2), ("GPM-3, kdk CFL 0.05", 3, 0.05)]


def wave3d_ladder(quick: bool) -> list[dict]:
    from gpmtree.driver import run_scene

    rows = []
    for n in ([16, 32] if quick else [16, 32, 64, 128]):
        dx = 1.0 / n
        for label, order, cfl in WAVE3D_METHODS:
            ov = [f"scheme.order={order}", f"smoothing.h={2.4 * dx}", f"particles.n=[{n},2,2]",
                  f"domain.box=[1.0,{2 * dx:.12g},{2 * dx:.12g}]", f"time.cfl={cfl}", "output.plots=false"]
            _, m = run_scene(_runs() / "hydro/soundwave_3d.toml", ov)
            rows.append({"problem": "soundwave_3d", "method": label, "particles": m["particles"], "per_wavelength": n,
                         "wall_s": m["wall_time_s"], "error": abs(m["errors"]["phase_speed_rel"]),
                         "signed_error": m["errors"]["phase_speed_rel"], "steps": m["steps"]})
            print(f"  wave3d {n:4d}/wl {label:22s} dc/c {rows[-1]['signed_error']:+.3e}  {m['wall_time_s']:.2f} s",
                  flush=True)
    return rows


def wave3d_peers() -> list[dict]:
    """The peers' 3-D wave points (Phantom, GIZMO; measured elsewhere, without wall times)."""
    return [{"method": f"{r['code']} {r['method']} (measured elsewhere)", "per_wavelength": int(r["per_wavelength"]),
             "error": abs(float(r["dc_over_c"]))} for r in _peers_csv("peers_sound_wave_3d.csv")]


#: MHD ladders' methods: label, scheme, order, form
MHD_METHODS = [
    ("GPM order 1", "gpm", 1, "gradient"),
    ("GPM order 2", "gpm", 2, "gradient"),
    ("SPMHD", "sph", 1, "gradient"),
]


def mhd_wave_ladder(quick: bool) -> list[dict]:
    """Fast wave at 45 degrees (runs/mhd/linear_wave.toml, the paper's 0.15625 cross-section
    filled at every rung, h = 1.6256 spacings as the paper's 0.0508 at 32), one period (t = 0.5),
    on the pseudo-random lattice (jitter 0.25: on the lattice the order-2 gradient equals the
    order-1 one, the quadratic moments decouple by symmetry): |phase speed error|."""
    from gpmtree.driver import run_scene

    rows = []
    for nx in ([16, 32] if quick else [16, 32, 64, 128]):
        ny = max(int(round(nx * 0.15625)), 3)
        for label, scheme, order, form in MHD_METHODS:
            sph = scheme == "sph"
            ov = [f"particles.n=[{nx},{ny},{ny}]", f"domain.box=[1.0,{ny / nx},{ny / nx}]",
                  "particles.arrangement=pseudorandom",
                  *(["smoothing.mode=neighbours", "smoothing.neighbours=57"] if sph else
                    [f"smoothing.h={1.6256 / nx}"]),
                  *_scheme(scheme, order, form), "time.t_end=0.5", "output.times=[]", "output.plots=false"]
            _, m = run_scene(_runs() / "mhd/linear_wave.toml", ov)
            rows.append({"problem": "mhd_wave", "method": label, "particles": m["particles"],
                         "wall_s": m["wall_time_s"], "error": max(abs(m["errors"]["u_rel"]), 1e-12),
                         "steps": m["steps"]})
            print(f"  MHD wave nx={nx:4d} {label:12s} |u_rel| {rows[-1]['error']:.3e}  {m['wall_time_s']:.2f} s",
                  flush=True)
    return rows


def vortex_ladder(quick: bool) -> list[dict]:
    """Magnetized vortex (runs/mhd/vortex.toml, pseudo-random, h = 3.94 spacings as the paper's
    0.123 at 32^2) to t = 2.5: rms field error |b - b_exact|/b0 against wall time; the kinetic
    energy left is in the CSV."""
    from gpmtree.driver import run_scene

    rows = []
    for nx in ([16, 24] if quick else [16, 24, 32, 48]):
        for label, scheme, order, form in MHD_METHODS:
            sph = scheme == "sph"
            ov = [f"particles.n=[{nx},{nx}]", *(["smoothing.mode=neighbours", "smoothing.neighbours=48"] if sph else
                                               [f"smoothing.h={3.936 / nx}"]),
                  *_scheme(scheme, order, form), f"time.t_end={1.0 if quick else 2.5}", "output.times=[]",
                  "output.plots=false"]
            _, m = run_scene(_runs() / "mhd/vortex.toml", ov)
            e = m["errors"]
            rows.append({"problem": "vortex", "method": label, "particles": m["particles"], "wall_s": m["wall_time_s"],
                         "error": e["b_err_rms"], "steps": m["steps"], "kinetic_energy_left": e["kinetic_energy_left"]})
            print(f"  vortex nx={nx:3d} {label:12s} b err {e['b_err_rms']:.3e}, KE left "
                  f"{e['kinetic_energy_left']:.3f}  {m['wall_time_s']:.2f} s", flush=True)
    return rows


def collapse_ladder(quick: bool) -> list[dict]:
    """Isothermal collapse in the eq.-19 well (runs/gravity/collapse_isothermal.toml: periodic
    box, drag to t = 6, free to t = 12; quick: drag to 2, free to 3): the largest shell error
    of the final density profile against the exact equilibrium, against wall time; GPM order 2
    (the scene) and order 1 (gradient form).  The final residual kinetic energy is in the CSV."""
    from gpmtree.driver import run_scene

    rows = []
    for nx in ([10, 12] if quick else [12, 16, 20]):
        for label, order in (("GPM order 2, kdk", 2), ("GPM order 1, kdk", 1)):
            ov = [f"particles.n=[{nx},{nx},{nx}]", f"scheme.order={order}", "output.times=[]",
                  "output.plots=false", *(["time.t_end=3.0", "damping.until=2.0"] if quick else [])]
            _, m = run_scene(_runs() / "gravity/collapse_isothermal.toml", ov)
            e = m["errors"]
            rows.append({"problem": "collapse", "method": label, "particles": m["particles"],
                         "wall_s": m["wall_time_s"], "error": e["profile_err_max"], "steps": m["steps"],
                         "profile_err_rms": e["profile_err_rms"], "kinetic_rel": e["kinetic_rel"]})
            print(f"  collapse n={nx:3d}^3 {label:16s} profile err {e['profile_err_max']:.3e}  "
                  f"{m['wall_time_s']:.2f} s", flush=True)
    return rows


def fastest(rows: list[dict]) -> tuple[float, str | None]:
    """Common error level (the second smallest of the methods' best errors, so that at least
    two methods reach it) and the method reaching it in the least wall time (log-log
    interpolation of wall time against error along each method's ladder)."""
    by: dict[str, list[dict]] = {}
    for r in rows:
        by.setdefault(r["method"], []).append(r)
    bests = sorted(min(r["error"] for r in rs) for rs in by.values())
    target = bests[1] if len(bests) > 1 else bests[0]
    best, who = np.inf, None
    for name, rs in by.items():
        rs = sorted(rs, key=lambda r: r["wall_s"])
        e = np.log([r["error"] for r in rs])
        t = np.log([r["wall_s"] for r in rs])
        if len(rs) < 2 or np.log(target) < e.min() - 1e-12:
            continue
        order = np.argsort(e)
        tt = float(np.exp(np.interp(np.log(target), e[order], t[order])))
        if tt < best:
            best, who = tt, name
    return target, who


def chart(rows: list[dict], title: str, ylabel: str, path: Path, peers: list[dict] | None = None,
          xkey: str = "particles") -> str | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    target, who = fastest(rows)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for name in dict.fromkeys(r["method"] for r in rows):
        rs = sorted((r for r in rows if r["method"] == name), key=lambda r: r["particles"])
        axes[0].loglog([r["wall_s"] for r in rs], [r["error"] for r in rs], "o-", label=name)
        axes[1].loglog([r[xkey] for r in rs], [r["error"] for r in rs], "o-", label=name)
    for name in dict.fromkeys(r["method"] for r in peers or ()):
        rs = sorted((r for r in peers if r["method"] == name), key=lambda r: r[xkey])
        for ax, key in zip(axes, ("wall_s", xkey)):
            if all(key in r for r in rs):      # (peers measured without a wall time: right panel only)
                ax.loglog([r[key] for r in rs], [r["error"] for r in rs], "s--", mfc="none", label=name)
    for ax in axes:
        ax.axhline(target, color="grey", lw=0.8, ls=":")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
        for axis, (lo, hi) in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
            if hi > 10.0 * lo:   # a decade or more has major labels: unlabelled minor ticks (no overprint)
                axis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ranks = max(int(float(r.get("ranks", 1))) for r in rows)
    axes[0].set_xlabel("wall time [s] (one core)" if ranks == 1 else f"wall time [s] ({ranks} ranks, whole command)")
    axes[1].set_xlabel({"per_wavelength": "particles per wavelength"}.get(xkey, xkey))
    axes[0].legend(fontsize=7)
    if peers:
        axes[1].legend(fontsize=7)
    among = " of gpmtree's methods" if peers else ""
    fig.suptitle(f"{title}: fastest{among} to error {target:.2e} is {who}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return who


CHARTS = {  # name: ladder, title, error label
    "soundwave": (wave_ladder, "Linear sound wave (2-D, pseudo-random, t = 1)", "L1(v_x) / amplitude"),
    "sod": (sod_ladder, "Sod tube (2-D, t = 0.2)", "mean L1(rho) per particle"),
    "sod_3d": (sod3d_ladder, "Sod tube (3-D, t = 0.2, 2 ranks)", "mean L1(rho) per particle"),
    "soundwave_3d": (wave3d_ladder, "Linear sound wave (3-D lattice, 58 neighbours, t = 1)", "|omega/k - c_s| / c_s"),
    "mhd_wave": (mhd_wave_ladder, "Fast MHD wave at 45 deg (3-D pseudo-random, t = 0.5)", "|phase speed error|"),
    "vortex": (vortex_ladder, "Magnetized vortex (2-D, pseudo-random)", "rms |b - b_exact| / b0"),
    "collapse": (collapse_ladder, "Isothermal collapse in the eq.-19 well (3-D box)",
                 "max shell error of rho vs equilibrium"),
}


#: peers' points drawn on a chart, measured elsewhere
PEERS = {"sod_3d": sod3d_peers, "soundwave_3d": wave3d_peers}
#: the right panel's abscissa where it is not the particle count
XKEY = {"soundwave_3d": "per_wavelength"}


def make_charts(out: Path, quick: bool = False, only: str = ",".join(CHARTS)) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    result = {}
    for name in only.split(","):
        if name not in CHARTS:
            raise ValueError(f"unknown chart {name!r}; known: {', '.join(CHARTS)}")
        ladder, title, ylabel = CHARTS[name]
        rows = ladder(quick)
        with (out / f"{name}.csv").open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        result[name] = chart(rows, title, ylabel, out / f"{name}.png", peers=PEERS.get(name, lambda: None)(),
                             xkey=XKEY.get(name, "particles"))
    return result
