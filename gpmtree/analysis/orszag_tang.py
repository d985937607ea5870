"""Orszag-Tang vortex: initial state in the paper's Gaussian units and the energy diagnostics.

The standard compressible set-up (Orszag & Tang 1979, J. Fluid Mech. 90, 129, in the form of
Ryu, Jones & Frank 1995, ApJ 452, 785 and of the Athena test suite, Stone et al. 2008, ApJS 178,
137): unit periodic box, gamma = 5/3,

    rho = 25/(36 pi),   P = 5/(12 pi)   (so c_s^2 = gamma P/rho = 1),
    v = (-sin 2 pi y, sin 2 pi x, 0),
    B = B0 (-sin 2 pi y, sin 4 pi x, 0),  B0 = 1/sqrt(4 pi)   in units with magnetic pressure B^2/2.

In Gaussian units b = sqrt(4 pi) B, so b = (-sin 2 pi y, sin 4 pi x, 0): |b| = |v| = 1 rms,
mean plasma beta = P / <b^2/8pi> = 10/3, rms Mach number 1.  b derives from the vector potential
A_z = cos(4 pi x)/(4 pi) + cos(2 pi y)/(2 pi) (b = curl A_z z_hat), so div b = 0.
The thin 3-D slab takes the same fields, independent of z, with v_z = b_z = 0.

Energies (per unit area in 2-D; per unit volume in 3-D, multiplied by the volume for totals):
kinetic <rho v^2/2> = 25/(72 pi), magnetic <b^2/8pi> = 1/(8 pi), thermal <P/(gamma - 1)> =
5/(8 pi), total 79/(72 pi) = 0.34925, at t = 0.  Ideal MHD in a periodic box conserves the
total exactly; kinetic and magnetic energy go into heat at the shocks and current sheets.
Published energy histories exist only as figures in the papers consulted; no tabulated values
were found to cite, so none are reproduced here (the exact anchors are the t = 0 values, the
conservation of the total and the symmetry below).

Exact symmetry kept for all t: the initial state is invariant under the rotation by pi about
the box centre (x -> 1 - x: scalars even, vectors odd), and so is ideal MHD; `symmetry_error`
measures the departure of a particle density map from it.

Grid reference.  In place of published tables the project computes its own: the 2-D GLM-HLLD
MUSCL-Hancock solver gpmtree.analysis.mhd_grid2d, run by benchmarks/orszag_tang_reference.py
on 256^2 cells (and 128^2 for its convergence) to t = 0.5.  `load_reference` gives the 256^2
density and pressure maps at t = 0.5 and the energy histories at t = 0, 0.01, ..., 0.5;
`reference_density`, `compare_density`, `reference_energies` and `compare_energies` compare a
particle run with it (benchmarks/orszag_tang_compare.py).  Its own convergence: the 128^2
density differs from the 256^2 one (block-averaged) by L1/<rho> = 0.021 at t = 0.5, the
kinetic and magnetic histories by at most 2.8 % of their values (the magnetic energy, set by
the grid's dissipation at the current sheets, converges slowest: 0.0596 and 0.0613 at t = 0.5).
"""

from __future__ import annotations


import numpy as np

from gpmtree.analysis.stored import stored_arrays

GAMMA = 5.0 / 3.0
RHO0 = 25.0 / (36.0 * np.pi)
P0 = 5.0 / (12.0 * np.pi)
EKIN0 = 25.0 / (72.0 * np.pi)
EMAG0 = 1.0 / (8.0 * np.pi)
ETH0 = P0 / (GAMMA - 1.0)


def initial_state(pos: np.ndarray, box: float = 1.0) -> dict[str, np.ndarray]:
    """rho, vel (ndim, N), b (3, N, Gaussian), P and specific internal energy u on positions
    (ndim, N), ndim = 2 or 3 (the slab: fields independent of z), in a periodic box of side `box`
    (lengths scale with box; v, b, rho, P do not)."""
    x = np.asarray(pos, dtype=float)
    ndim = x.shape[0]
    if ndim not in (2, 3):
        raise ValueError(f"Orszag-Tang needs 2-D or 3-D positions, got {ndim}")
    k = 2.0 * np.pi / box
    n = x.shape[1]
    vel = np.zeros((ndim, n))
    vel[0] = -np.sin(k * x[1])
    vel[1] = np.sin(k * x[0])
    b = np.zeros((3, n))
    b[0] = -np.sin(k * x[1])
    b[1] = np.sin(2.0 * k * x[0])
    rho = np.full(n, RHO0)
    pres = np.full(n, P0)
    return {"rho": rho, "vel": vel, "b": b, "P": pres, "u": pres / ((GAMMA - 1.0) * rho)}


def vector_potential(pos: np.ndarray, box: float = 1.0) -> np.ndarray:
    """A_z with b = curl(A_z z_hat) = (dA_z/dy, -dA_z/dx) (Gaussian)."""
    x = np.asarray(pos, dtype=float)
    k = 2.0 * np.pi / box
    return np.cos(2.0 * k * x[0]) / (2.0 * k) + np.cos(k * x[1]) / k


def initial_energies(measure: float = 1.0) -> dict[str, float]:
    """Exact t = 0 energies over an area (2-D) or volume (slab) `measure`."""
    e = {"kinetic": EKIN0, "magnetic": EMAG0, "thermal": ETH0}
    e = {k: v * measure for k, v in e.items()}
    e["total"] = sum(e.values())
    return e


def energies(
    mass: np.ndarray, rho: np.ndarray, vel: np.ndarray, b: np.ndarray, u: np.ndarray, reduce=None
) -> dict[str, float]:
    """Particle sums: kinetic sum m v^2/2, magnetic sum (m/rho) b^2/8pi, thermal sum m u, total.

    `reduce`: a global sum over ranks of an array (Reducer.sum), None for this rank only."""
    m = np.asarray(mass, dtype=float)
    vol = m / np.asarray(rho, dtype=float)
    v = np.asarray(vel, dtype=float)
    bb = np.asarray(b, dtype=float)
    sums = np.array(
        [
            np.sum(0.5 * m * np.sum(v * v, axis=0)),
            np.sum(vol * np.sum(bb * bb, axis=0)) / (8.0 * np.pi),
            np.sum(m * np.asarray(u, dtype=float)),
        ]
    )
    if reduce is not None:
        sums = np.asarray(reduce(sums))
    e = {"kinetic": float(sums[0]), "magnetic": float(sums[1]), "thermal": float(sums[2])}
    e["total"] = e["kinetic"] + e["magnetic"] + e["thermal"]
    return e


def symmetry_error(
    pos: np.ndarray, q: np.ndarray, box: float = 1.0, bins: int = 32, reduce=None
) -> float:
    """L1 departure of the binned map of q from its rotation by pi about the box centre,
    relative to the map's mean |q|: sum |Q_ij - Q_(n-1-i)(n-1-j)| / (2 sum |Q_ij|) over bins
    of x, y (z, if any, averaged over).  Exact zero needs bins that map onto each other
    (a lattice symmetric about the centre, with a whole number of columns per bin).
    `reduce`: a global sum over ranks (Reducer.sum), None for this rank only."""
    x = np.mod(np.asarray(pos, dtype=float)[:2] / box, 1.0)
    idx = np.minimum((x * bins).astype(int), bins - 1)
    flat = idx[0] * bins + idx[1]
    tot = np.bincount(flat, weights=np.asarray(q, dtype=float), minlength=bins * bins)
    cnt = np.bincount(flat, minlength=bins * bins).astype(float)
    both = np.concatenate([tot, cnt])
    if reduce is not None:
        both = np.asarray(reduce(both))
    tot, cnt = both[: bins * bins], both[bins * bins :]
    mean = np.where(cnt > 0, tot / np.maximum(cnt, 1.0), 0.0).reshape(bins, bins)
    rot = mean[::-1, ::-1]
    return float(np.sum(np.abs(mean - rot)) / (2.0 * np.sum(np.abs(mean))))


# ----------------------------------------------------------------------------------------------
# The grid reference (gpmtree.analysis.mhd_grid2d; benchmarks/orszag_tang_reference.py writes it)

REFERENCE_FILE = "orszag_tang_reference.npz"
REFERENCE_ENERGIES = ("kinetic", "magnetic", "thermal")


def load_reference() -> dict[str, np.ndarray]:
    """The stored grid reference (read-only arrays, read once; see
    benchmarks/orszag_tang_reference.py): "rho", "P" the n x n maps at t = 0.5 on cell centres
    ((i + 1/2)/n, (j + 1/2)/n) of the unit box, index [i, j] = [x, y] (float32); "t" the 51
    times 0, 0.01, ..., 0.5 and the energies per unit area "kinetic", "magnetic" (b^2/8pi),
    "thermal", "energy" (their sum), "psi_energy" (GLM's, outside the sum), "divb_max",
    "divb_mean", "divb_l1" at those times; "n", "cfl", "wall_seconds", "steps"; and for each
    coarser run m the same histories as "<name>_<m>" and "L1_rho_<m>" (its density's L1 against
    the stored map restricted to m x m, over <rho>)."""
    return dict(stored_arrays(REFERENCE_FILE))


def reference_density(pos: np.ndarray, box: float = 1.0, ref: dict | None = None) -> np.ndarray:
    """The reference density at t = 0.5 at positions (ndim, N) (x, y used; z ignored), bilinear
    interpolation between cell centres, periodic, in a box of side `box` (the map scales with
    it: the solution depends on x/box at t = 0.5 box)."""
    ref = ref or load_reference()
    rho = np.asarray(ref["rho"], dtype=float)
    n = rho.shape[0]
    x = np.mod(np.asarray(pos, dtype=float)[:2] / box, 1.0) * n - 0.5
    i0 = np.floor(x).astype(int)
    f = x - i0
    i0 %= n
    i1 = (i0 + 1) % n
    fx, fy = f[0], f[1]
    return ((1.0 - fx) * ((1.0 - fy) * rho[i0[0], i0[1]] + fy * rho[i0[0], i1[1]])
            + fx * ((1.0 - fy) * rho[i1[0], i0[1]] + fy * rho[i1[0], i1[1]]))


def compare_density(
    pos: np.ndarray, rho: np.ndarray, vol: np.ndarray, box: float = 1.0, reduce=None,
    ref: dict | None = None,
) -> dict[str, float]:
    """A t = 0.5 particle density against the reference interpolated to the particles:
    "L1_particle" = mean |rho - rho_ref| / <rho> over particles, "L1_volume" = sum V |rho -
    rho_ref| / sum V / <rho> (V = m/rho), "bias" = mean (rho - rho_ref) / <rho>, with <rho> =
    RHO0 (the box mean, exactly conserved).  `reduce`: a global sum over ranks, None for serial."""
    r = np.asarray(rho, dtype=float)
    v = np.asarray(vol, dtype=float)
    d = r - reference_density(pos, box, ref)
    s = np.array([np.sum(np.abs(d)), float(d.size), np.sum(v * np.abs(d)), np.sum(v), np.sum(d)])
    if reduce is not None:
        s = np.asarray(reduce(s))
    return {"L1_particle": float(s[0] / s[1] / RHO0), "L1_volume": float(s[2] / s[3] / RHO0),
            "bias": float(s[4] / s[1] / RHO0)}


def reference_energies(
    t: np.ndarray, measure: float = 1.0, ref: dict | None = None
) -> dict[str, np.ndarray]:
    """The reference's kinetic, magnetic and thermal energies at times t (0 <= t <= 0.5, linear
    interpolation in the 0.01 table) over an area (2-D) or volume (slab) `measure`."""
    ref = ref or load_reference()
    t = np.asarray(t, dtype=float)
    if np.any(t < -1.0e-12) or np.any(t > ref["t"][-1] * (1.0 + 1.0e-12)):
        raise ValueError(f"reference energies cover 0 <= t <= {ref['t'][-1]}")
    return {k: np.interp(t, ref["t"], ref[k]) * measure for k in REFERENCE_ENERGIES}


def compare_energies(t: np.ndarray, energies: dict[str, np.ndarray], measure: float = 1.0,
                     ref: dict | None = None) -> dict[str, float]:
    """Energy histories (kinetic, magnetic, thermal: any given, at times t) against the
    reference: for each, "<k>_max_rel" = max over t of |E - E_ref| / E_ref(t) and
    "<k>_end_rel" = (E - E_ref)/E_ref at the last time."""
    e_ref = reference_energies(t, measure, ref)
    out: dict[str, float] = {}
    for k, e in energies.items():
        rel = (np.asarray(e, dtype=float) - e_ref[k]) / e_ref[k]
        out[f"{k}_max_rel"] = float(np.max(np.abs(rel)))
        out[f"{k}_end_rel"] = float(rel[-1])
    return out
