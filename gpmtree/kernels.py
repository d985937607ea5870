"""Typed Python face of the compiled kernels (gpmtree._kernels).

Every array crossing into Fortran is checked here to be float64/int32/int64 and Fortran-
contiguous, so f2py never makes a silent copy (or, worse, a float32 one).  Arrays are
(ndim, n) with column i particle i; CSR lists are 0-based (offsets int64, indices int32).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gpmtree import _kernels as _k

F64 = np.dtype(np.float64)
I32 = np.dtype(np.int32)
I64 = np.dtype(np.int64)

#: A fit whose scaled moment matrix has an estimated reciprocal condition number below this
#: falls back to first order (see fortran/gpm.f90).  1e-12 leaves 4 digits of 16 in the solve.
RCOND_MIN = 1.0e-12

#: GPM fit weights (``scheme.weight``), W = exp(-4 r^2/h^2) - cut for r < h, 0 beyond; the value
#: is the cut.  "gaussian" is the paper's truncated Gaussian (eqs. 11-13), which steps from e^-4
#: to 0 at r = h, so each neighbour crossing h changes a fit (and a force) by a finite amount;
#: "gaussian_c0" subtracts e^-4 so that W and the fits are continuous in the positions.
WEIGHTS: dict[str, float] = {"gaussian": 0.0, "gaussian_c0": float(np.exp(-4.0))}


def weight_cut(weight: str) -> float:
    """The cut of the named GPM weight (see WEIGHTS)."""
    try:
        return WEIGHTS[weight]
    except KeyError:
        raise ValueError(f"unknown GPM weight {weight!r}; known: {', '.join(WEIGHTS)}") from None


def check(name: str, a: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """Raise TypeError unless a is a Fortran-contiguous array of dtype (no copy at the call)."""
    if not isinstance(a, np.ndarray):
        raise TypeError(f"{name}: expected a numpy array, got {type(a).__name__}")
    if a.dtype != dtype:
        raise TypeError(f"{name}: expected dtype {dtype}, got {a.dtype}")
    if not a.flags.f_contiguous:
        raise TypeError(f"{name}: array must be Fortran-contiguous")
    return a


def nbasis(ndim: int, order: int) -> int:
    """Size of the GPM moment matrix: C(ndim + order, order)."""
    return int(_k.gpm_nbasis_api(ndim, order))


@dataclass(frozen=True)
class FitResult:
    value: np.ndarray  # (nf, nloc) fitted value at each particle
    grad: np.ndarray  # (ndim, nf, nloc)
    lap: np.ndarray  # (nf, nloc), zero at first order
    nfall: int  # particles that dropped to first order
    nfail: int  # particles with no usable fit (gradients zero)


def gpm_fit(
    order: int,
    pos: np.ndarray,
    mass: np.ndarray,
    h: np.ndarray,
    fields: np.ndarray,
    offsets: np.ndarray,
    indices: np.ndarray,
    rcond_min: float = RCOND_MIN,
    weight: str = "gaussian",
) -> FitResult:
    """GPM least-squares fits of fields (nf, ntot) at the len(offsets)-1 local particles."""
    for n, a, t in (("pos", pos, F64), ("mass", mass, F64), ("h", h, F64), ("fields", fields, F64),
                    ("offsets", offsets, I64), ("indices", indices, I32)):
        check(n, a, t)
    value, grad, lap, nfall, nfail = _k.gpm_fit_api(order, pos, mass, h, weight_cut(weight), fields, offsets,
                                                      indices, rcond_min)
    return FitResult(value, grad, lap, int(nfall), int(nfail))


@dataclass(frozen=True)
class HydroRates:
    """Right-hand sides for the local particles plus what the time step needs."""

    acc: np.ndarray  # (ndim, nloc)
    drho: np.ndarray | None  # (nloc,), None when density is not evolved (SPH sums it)
    du: np.ndarray  # (nloc,) d(specific internal energy)/dt
    snn: np.ndarray  # distance to the nearest other particle
    vrel: np.ndarray  # speed relative to that particle
    nneigh: np.ndarray | None  # neighbours inside h_i (self excluded)
    nfall: int = 0
    nfail: int = 0
    db: np.ndarray | None = None  # (ndim, nloc) d(b)/dt, MHD only
    divb: np.ndarray | None = None  # (nloc,) the fitted div b, MHD only


def _rows1(rows: np.ndarray) -> np.ndarray:
    """The kernels' row subset: checked int32 0-based local indices as the Fortran's 1-based."""
    return check("rows", rows, I32) + 1


def _optional(name: str, a: np.ndarray | None, ntot: int) -> np.ndarray:
    """An optional per-particle array argument (the field b, the balance's lam): a checked
    (k, ntot) array, or an empty (0, ntot) one when absent (the kernels' k = 0)."""
    if a is None:
        return np.zeros((0, ntot), order="F")
    return check(name, a, F64)


def gpm_hydro(order, pos, vel, mass, rho, pres, cs, h, offsets, indices, alpha, beta, eps,
              rcond_min: float = RCOND_MIN, weight: str = "gaussian", b: np.ndarray | None = None,
              nu: float = 0.0, eta: float = 0.0, balsara: bool = False, fit_damping: float = 0.0,
              residual_rate: float = 0.0, rows: np.ndarray | None = None) -> HydroRates:
    """GPM (M)HD in the paper's gradient form (eqs. 6-9, 14-17 of Maron & Howes 2003); b (ndim,
    ntot) in Gaussian units adds the Lorentz force and the induction; nu, eta the explicit
    viscosity and resistivity of sec. 3.2.2 (order >= 2); balsara scales the artificial viscosity
    by the Balsara switch; fit_damping relaxes v and b toward their fitted values at the rate
    fit_damping * v_sig/h; residual_rate = gamma stabilises the explicit Laplacian by the same
    relaxation at gamma nu/h^2 for v and gamma eta/h^2 for b (see fortran/gpm.f90).  rows (int32, 0-based local indices): only those
    particles (the active ones of individual time steps), with compact outputs (column k is
    particle rows[k]); None: every local particle."""
    for n, a in (("pos", pos), ("vel", vel), ("mass", mass), ("rho", rho), ("pres", pres),
                 ("cs", cs), ("h", h)):
        check(n, a, F64)
    check("offsets", offsets, I64)
    check("indices", indices, I32)
    bf = _optional("b", b, pos.shape[1])
    common = (order, pos, vel, mass, rho, pres, cs, h, weight_cut(weight), bf, offsets, indices)
    tail = (alpha, beta, eps, rcond_min, nu, eta, int(bool(balsara)), fit_damping)
    if rows is None:
        out = _k.gpm_hydro_api(*common, *tail, lstab=residual_rate)
    else:
        out = _k.gpm_hydro_rows_api(*common, _rows1(rows), *tail, lstab=residual_rate)
    acc, drho, de, _divv, db, divb, snn, vrel, nn, nfall, nfail = out
    mhd = b is not None
    return HydroRates(acc, drho, de, snn, vrel, nn, int(nfall), int(nfail), db if mhd else None,
                      divb if mhd else None)


def sph_density(pos, mass, h, offsets, indices) -> tuple[np.ndarray, np.ndarray]:
    """Summed SPH density (B2) and neighbour counts over a gather list."""
    for n, a in (("pos", pos), ("mass", mass), ("h", h)):
        check(n, a, F64)
    check("offsets", offsets, I64)
    check("indices", indices, I32)
    rho, nn = _k.sph_density_api(pos, mass, h, offsets, indices)
    return rho, nn


def sph_forces(pos, vel, mass, rho, pres, cs, h, offsets, indices, alpha, beta) -> HydroRates:
    """Reference SPH forces and heating (B3-B5, B7) over a symmetric list."""
    for n, a in (("pos", pos), ("vel", vel), ("mass", mass), ("rho", rho), ("pres", pres),
                 ("cs", cs), ("h", h)):
        check(n, a, F64)
    check("offsets", offsets, I64)
    check("indices", indices, I32)
    acc, de, snn, vrel = _k.sph_forces_api(pos, vel, mass, rho, pres, cs, h, offsets, indices, alpha, beta)
    return HydroRates(acc, None, de, snn, vrel, None)


@dataclass(frozen=True)
class MHDRates:
    """Right-hand sides of the reference SPMHD (sph_mhd_forces) for the nloc local particles."""

    acc: np.ndarray  # (ndim, nloc) dv/dt, pressure + magnetic stress + viscosity (+ Borve term)
    de: np.ndarray  # (nloc,) d(specific internal energy)/dt, as sph_forces (no magnetic part)
    db: np.ndarray  # (ndim, nloc) db/dt, the "B" form of the induction equation
    divb: np.ndarray  # (nloc,) SPH divergence of b (difference form), a monitor
    snn: np.ndarray  # distance to the nearest other particle
    vrel: np.ndarray  # speed relative to that particle


def sph_mhd_forces(pos, vel, mass, rho, pres, cs, h, b, offsets, indices, alpha, beta,
                   borve: bool = False) -> MHDRates:
    """Reference SPMHD (Price & Monaghan 2005; Price 2012 sec. 5; Phantom) over a symmetric list,
    Gaussian units (magnetic stress (b b - |b|^2/2 I)/(4 pi)); b is (ndim, ntot) like vel.  The
    momentum and induction sums use sph_forces' kernel average Wbar_ij; with b = 0 acc and de
    equal sph_forces' bit for bit.  borve=True subtracts b_i (div b)_i/rho_i (Borve et al. 2001),
    which breaks exact momentum and energy conservation.  Equations: fortran/sph.f90."""
    for n, a in (("pos", pos), ("vel", vel), ("mass", mass), ("rho", rho), ("pres", pres),
                 ("cs", cs), ("h", h), ("b", b)):
        check(n, a, F64)
    check("offsets", offsets, I64)
    check("indices", indices, I32)
    if b.shape != vel.shape:
        raise ValueError(f"b: expected shape {vel.shape} (as vel), got {b.shape}")
    acc, de, db, divb, snn, vrel = _k.sph_mhd_forces_api(pos, vel, mass, rho, pres, cs, h, b, offsets, indices,
                                                         alpha, beta, int(bool(borve)))
    return MHDRates(acc, de, db, divb, snn, vrel)


def gpm_operators(order, pos, mass, h, offsets, indices, rcond_min: float = RCOND_MIN,
                  weight: str = "gaussian", rows: np.ndarray | None = None) -> tuple[np.ndarray, int, int]:
    """GPM gradient operators B_i (nb, ndim, nloc) of the local particles, with the fall-back
    and failure counts; see gpm_operators in fortran/gpm.f90.  rows: as gpm_hydro (nb, ndim,
    rows.size), column k particle rows[k]."""
    bop, nfall, nfail, _ = gpm_operators_and_gradients(order, pos, mass, h, offsets, indices, None, rcond_min,
                                                       weight, rows)
    return bop, nfall, nfail


def gpm_operators_and_gradients(order, pos, mass, h, offsets, indices, fields: np.ndarray | None,
                                rcond_min: float = RCOND_MIN, weight: str = "gaussian",
                                rows: np.ndarray | None = None) -> tuple[np.ndarray, int, int, np.ndarray]:
    """gpm_operators and, from the same fits, the gradients (ndim, nf, nloc or rows.size) of the
    fields (nf, ntot) through those operators: grad[d, e, k] = d f_e/d x_d = sum_j G_kj,d
    (f_e,j - f_e,k), the conservative form's fitted gradient (its div v is the trace for f = v).
    fields None: no gradients (a (ndim, 0, n) array)."""
    for n, a in (("pos", pos), ("mass", mass), ("h", h)):
        check(n, a, F64)
    check("offsets", offsets, I64)
    check("indices", indices, I32)
    f = _optional("fields", fields, pos.shape[1])
    nb = nbasis(pos.shape[0], order)
    if rows is None:
        bop, nfall, nfail, grad = _k.gpm_operators_api(order, pos, mass, h, weight_cut(weight), offsets, indices,
                                                       rcond_min, nb, f)
    else:
        bop, nfall, nfail, grad = _k.gpm_operators_rows_api(order, pos, mass, h, weight_cut(weight), offsets,
                                                            indices, _rows1(rows), rcond_min, nb, f)
    return bop, int(nfall), int(nfail), grad


def gpm_hydro_conservative(order, pos, vel, mass, rho, pres, cs, h, bop, offsets, indices, alpha, beta,
                           eps, weight: str = "gaussian", b: np.ndarray | None = None,
                           lam: np.ndarray | None = None, rows: np.ndarray | None = None,
                           gradv: np.ndarray | None = None) -> HydroRates:
    """GPM (M)HD in conservative (adjoint) form over a symmetric list; bop (nb, ndim, ntot) from
    gpm_operators with the ghosts' columns refreshed; b (ndim, ntot) adds the Maxwell stress and
    the induction; lam (ndim, ntot), the solution of the balance system (gpmtree.balance), makes
    the pair vectors balanced (a uniform stress exerts no force).  rows: as gpm_hydro (the pair
    sums of those particles only; bop must still hold every neighbour's operator); gradv
    (ndim * ndim, ntot), the fitted velocity gradients d v_e/d x_d at row d + ndim e (from
    gpm_operators_and_gradients, ghosts refreshed), makes the viscosity see each pair's approach
    reconstructed to the midpoint, van Leer limited (none in a linear flow)."""
    for n, a in (("pos", pos), ("vel", vel), ("mass", mass), ("rho", rho), ("pres", pres),
                 ("cs", cs), ("h", h), ("bop", bop)):
        check(n, a, F64)
    check("offsets", offsets, I64)
    check("indices", indices, I32)
    bf = _optional("b", b, pos.shape[1])
    lf = _optional("lam", lam, pos.shape[1])
    gf = _optional("gradv", gradv, pos.shape[1])
    common = (order, pos, vel, mass, rho, pres, cs, h, weight_cut(weight), bop, bf, lf, gf, offsets, indices)
    if rows is None:
        out = _k.gpm_hydro_conservative_api(*common, alpha, beta, eps)
    else:
        out = _k.gpm_hydro_conservative_rows_api(*common, _rows1(rows), alpha, beta, eps)
    acc, drho, de, _divv, db, divb, snn, vrel, nn = out
    mhd = b is not None
    return HydroRates(acc, drho, de, snn, vrel, nn, db=db if mhd else None, divb=divb if mhd else None)


def gpm_balance_residual(order, pos, mass, rho, h, bop, offsets, indices, weight: str = "gaussian") -> np.ndarray:
    """res_k = sum_j (V_k G_kj - V_j G_jk) (ndim, nloc) over a symmetric list (fortran/gpm.f90)."""
    for n, a in (("pos", pos), ("mass", mass), ("rho", rho), ("h", h), ("bop", bop)):
        check(n, a, F64)
    check("offsets", offsets, I64)
    check("indices", indices, I32)
    return _k.gpm_balance_residual_api(order, pos, mass, rho, h, weight_cut(weight), bop, offsets, indices)


def gpm_balance_weights(pos, mass, rho, h, offsets, indices) -> tuple[np.ndarray, np.ndarray]:
    """The balance's pair weights s_kj along the list (nnz,) and the diagonal sum_j s_kj (nloc,)
    of its graph Laplacian (fortran/gpm.f90)."""
    for n, a in (("pos", pos), ("mass", mass), ("rho", rho), ("h", h)):
        check(n, a, F64)
    check("offsets", offsets, I64)
    check("indices", indices, I32)
    return _k.gpm_balance_weights_api(pos, mass, rho, h, offsets, indices)


def gpm_balance_apply(s, x, offsets, indices) -> np.ndarray:
    """y_k = sum_j s_kj (x_k - x_j) (nc, nloc), the balance's graph Laplacian, with s from
    gpm_balance_weights over the same list (fortran/gpm.f90)."""
    check("s", s, F64)
    check("x", x, F64)
    check("offsets", offsets, I64)
    check("indices", indices, I32)
    return _k.gpm_balance_apply_api(x, s, offsets, indices)


def gpm_pair_vectors(order, pos, mass, rho, h, bop, offsets, indices,
                     weight: str = "gaussian") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The conservative form's pair vectors along a symmetric list (fortran/gpm.f90
    gpm_pair_vectors): gkj (ndim, nnz) = G_kj, ajk (ndim, nnz) = (V_j/V_k) G_jk, gsum (ndim,
    nloc) = sum_j G_kj, bop (nb, ndim, ntot) with the ghosts' columns refreshed."""
    for n, a in (("pos", pos), ("mass", mass), ("rho", rho), ("h", h), ("bop", bop)):
        check(n, a, F64)
    check("offsets", offsets, I64)
    check("indices", indices, I32)
    return _k.gpm_pair_vectors_api(order, pos, mass, rho, h, weight_cut(weight), bop, offsets, indices)


def gpm_pair_divergence(gkj, u, offsets, indices) -> np.ndarray:
    """(D u)_k = sum_j G_kj.(u_j - u_k) (nloc,), u (ndim, ntot), gkj of gpm_pair_vectors."""
    check("gkj", gkj, F64)
    check("u", u, F64)
    check("offsets", offsets, I64)
    check("indices", indices, I32)
    return _k.gpm_pair_divergence_api(gkj, offsets, indices, u)


def gpm_pair_adjoint(ajk, gsum, psi, offsets, indices) -> np.ndarray:
    """(D* psi)_k = sum_j (V_j/V_k) G_jk psi_j - psi_k sum_j G_kj (ndim, nloc), psi (ntot,): the
    adjoint of gpm_pair_divergence in the volume-weighted inner product."""
    for n, a in (("ajk", ajk), ("gsum", gsum), ("psi", psi)):
        check(n, a, F64)
    check("offsets", offsets, I64)
    check("indices", indices, I32)
    return _k.gpm_pair_adjoint_api(ajk, gsum, offsets, indices, psi)
