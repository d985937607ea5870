"""Self-gravity on the octree, direct summation and external potentials (Python face of
fortran/gravity.f90; issue 11, paper secs. 3.4, 4.5 and eq. 19).

Conventions
    * 3-D only.  ``pos`` (3, n) float64 Fortran order, column i = particle i; the tree is the
      one of ``gpmtree.tree.build_tree`` over the same positions (its ``spos``/``perm`` are read;
      the tree is not modified).  Arrays are checked, never silently converted: a wrong dtype
      raises TypeError, a wrong shape or a non-Fortran-contiguous array ValueError.
    * Sign: Phi(x) = -G sum_j w_j g(|x - x_j|), a = -grad Phi (attractive for w > 0); G is an
      argument (the scene's units).  Self is excluded by index, from the potential too (no
      self-energy), so the potential energy is ``potential_energy(mass, pot)`` = sum m Phi / 2.
    * Softening: the cubic spline of GADGET-2 (Springel 2005 eq. 4), Newtonian beyond
      h = 2.8 eps with eps the Plummer-equivalent softening (Phi(0) = -G m/eps).  Per-particle
      eps: a pair uses max(h_i, h_j) (symmetric: momentum is conserved by the direct sum).  No
      variable-softening correction term (needs dh/drho from the hydro; see the Fortran header).
    * Multipoles about the centre of |w| (the centre of mass for masses; well defined for
      signed charges of zero net sum): monopole M, dipole D (zero for masses up to round-off),
      traceless quadrupole Q = sum w (3 s s^T - s^2 I) stored (xx, xy, xz, yy, yz, zz), extent
      = max member distance from the centre.
    * Opening (per group of targets, against the group's box): a node is opened if its box
      overlaps the group's, if d <= extent + max(h_group, h_node) (so accepted nodes are
      exactly Newtonian), or if the criterion fails: "geometric" l >= theta d; "relative"
      (GADGET-2 eq. 18) G |M| l^2 >= alpha |a_old| d^4 with the group's smallest |a_old| (a
      group with any |a_old| <= 0, e.g. the first step, uses the geometric test).  theta = 0
      opens everything: the walk is then the direct sum (in another summation order).

Cost: multipoles O(n depth); walk O(n log n) with a shared interaction list per group of up to
``ngroup`` targets.  Measured (benchmarks/bench_gravity.py, one core of a shared 2-core VM,
default SSE2 build, N = 1e4..3e5, 99th-percentile force error <= 1 %): uniform cube theta 0.8,
~340-530 interactions and 7-11 us (CPU) per particle, growth exponent 1.11; Plummer sphere
theta 0.9, ~800-880 interactions and 15-18 us per particle, exponent 1.05; ~20 ns per
interaction (a -Dnative=true build with AVX2/FMA measured ~2.5x faster on the node kernel).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gpmtree import _kernels
from gpmtree.tree import Tree, _check

__all__ = [
    "CRITERIA",
    "DEFAULT_NGROUP",
    "SPLINE_H_PER_EPS",
    "GravityResult",
    "Multipoles",
    "accelerations",
    "accelerations_at",
    "direct",
    "external_harmonic",
    "external_point_mass",
    "external_uniform",
    "multipoles",
    "point_mass_potential",
    "potential_energy",
    "spline_kernel",
]

#: Spline support h per Plummer-equivalent softening eps (GADGET-2).
SPLINE_H_PER_EPS = 2.8
#: Most targets per group of the walk (one shared interaction list each); of 16..128, 64 gave
#: the fewest interactions at a given error (benchmarks/bench_gravity.py, N = 1e5).
DEFAULT_NGROUP = 64
CRITERIA = {"geometric": 0, "relative": 1}
_MP_ARRAYS = ("node_mass", "node_absw", "node_cen", "node_dip", "node_quad", "node_ext",
              "node_hmax", "node_size")


@dataclass
class Multipoles:
    """Node multipoles of a tree (arrays of the tree's node capacity ``ncap``, root = index 0).

    ``sw``, ``sh`` (n,): weights and spline supports h = 2.8 eps in tree order.  Per node:
    ``node_mass`` sum w, ``node_absw`` sum |w|, ``node_cen`` (3, ncap) centre of |w|,
    ``node_dip`` (3, ncap) dipole about it, ``node_quad`` (6, ncap) traceless quadrupole
    (xx, xy, xz, yy, yz, zz), ``node_ext`` max member distance from the centre, ``node_hmax``
    largest member h, ``node_size`` largest side of the tight box.
    """

    sw: np.ndarray
    sh: np.ndarray
    node_mass: np.ndarray
    node_absw: np.ndarray
    node_cen: np.ndarray
    node_dip: np.ndarray
    node_quad: np.ndarray
    node_ext: np.ndarray
    node_hmax: np.ndarray
    node_size: np.ndarray

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in ("sw", "sh", *_MP_ARRAYS)}


@dataclass(frozen=True)
class GravityResult:
    """acc (3, nt) and pot (nt,) (G included; gravitational part only), and the interactions
    per target: ``npn`` particle-node, ``npp`` particle-particle (int32, self excluded)."""

    acc: np.ndarray
    pot: np.ndarray
    npn: np.ndarray
    npp: np.ndarray

    @property
    def interactions(self) -> np.ndarray:
        return self.npn.astype(np.int64) + self.npp


def _check_tree3(tree: Tree) -> None:
    if tree.ndim != 3:
        raise ValueError(f"gravity needs a 3-D tree, got ndim = {tree.ndim}")


def _eps_array(eps, n: int, name: str) -> np.ndarray:
    """eps as a float64 (n,) array: a scalar is broadcast (a new array); an array is checked."""
    if np.isscalar(eps):
        e = float(eps)
        if not e >= 0.0:
            raise ValueError(f"{name} must be >= 0, got {e}")
        return np.full(n, e, dtype=np.float64)
    _check(eps, np.float64, name, (n,))
    if not np.all(eps >= 0.0):
        raise ValueError(f"{name} must be >= 0 (and not NaN)")
    return eps


def multipoles(tree: Tree, weight: np.ndarray, eps=0.0, reuse: Multipoles | None = None
               ) -> Multipoles:
    """Node multipoles of ``tree`` for weights (n,) float64 in storage order (masses, or
    signed charges) and Plummer-equivalent softenings eps (scalar or (n,) float64, >= 0).
    reuse: a previous Multipoles whose arrays are overwritten when their sizes fit."""
    _check_tree3(tree)
    n, ncap = tree.n, tree.ncap
    _check(weight, np.float64, "weight", (n,))
    eps = _eps_array(eps, n, "eps")
    if reuse is not None and reuse.sw.shape == (n,) and reuse.node_mass.shape == (ncap,):
        mp = reuse
    else:
        mp = Multipoles(
            sw=np.empty(n), sh=np.empty(n), node_mass=np.empty(ncap), node_absw=np.empty(ncap),
            node_cen=np.empty((3, ncap), order="F"), node_dip=np.empty((3, ncap), order="F"),
            node_quad=np.empty((6, ncap), order="F"), node_ext=np.empty(ncap),
            node_hmax=np.empty(ncap), node_size=np.empty(ncap))
    ierr = _kernels.gravity_multipoles_api(
        ndim=3, n=n, ncap=ncap, nnodes=tree.nnodes, perm=tree.perm, spos=tree.spos,
        node_first=tree.node_first, node_count=tree.node_count, node_child=tree.node_child,
        node_next=tree.node_next, node_bmin=tree.node_bmin, node_bmax=tree.node_bmax,
        w=weight, eps=eps, **mp.arrays())
    if ierr != 0:
        raise RuntimeError(f"gravity_multipoles_api failed, ierr={ierr}")
    return mp


def _walk_args(tree: Tree, mp: Multipoles, G: float, theta: float, criterion: str,
               alpha: float, order: int, ngroup: int) -> dict:
    _check_tree3(tree)
    if mp.sw.shape != (tree.n,) or mp.node_mass.shape != (tree.ncap,):
        raise ValueError("the multipoles were not computed on this tree")
    if criterion not in CRITERIA:
        raise ValueError(f"criterion must be one of {sorted(CRITERIA)}, got {criterion!r}")
    if order not in (1, 2):
        raise ValueError(f"order must be 1 (monopole) or 2 (quadrupole), got {order}")
    if not float(theta) >= 0.0 or not float(alpha) >= 0.0:
        raise ValueError(f"theta and alpha must be >= 0, got {theta}, {alpha}")
    if int(ngroup) < 1:
        raise ValueError(f"ngroup must be >= 1, got {ngroup}")
    return {"ndim": 3, "n": tree.n, "ncap": tree.ncap, "nnodes": tree.nnodes,
            "spos": tree.spos, "node_first": tree.node_first, "node_count": tree.node_count,
            "node_child": tree.node_child, "node_next": tree.node_next,
            "node_bmin": tree.node_bmin, "node_bmax": tree.node_bmax, **mp.arrays(),
            "crit": CRITERIA[criterion], "order": int(order), "theta": float(theta),
            "alpha": float(alpha), "gconst": float(G), "ngroup": int(ngroup)}


def _aold(aold, nt: int) -> np.ndarray:
    if aold is None:
        return np.zeros(nt, dtype=np.float64)
    _check(aold, np.float64, "aold", (nt,))
    return aold


def _result(nt: int) -> tuple[np.ndarray, ...]:
    return (np.empty((3, nt), dtype=np.float64, order="F"), np.empty(nt, dtype=np.float64),
            np.empty(nt, dtype=np.int32), np.empty(nt, dtype=np.int32))


def accelerations(tree: Tree, mp: Multipoles, nquery: int, G: float = 1.0, theta: float = 0.5,
                  criterion: str = "geometric", alpha: float = 0.005,
                  aold: np.ndarray | None = None, order: int = 2,
                  ngroup: int = DEFAULT_NGROUP, rows: np.ndarray | None = None) -> GravityResult:
    """Gravitational acceleration and potential of the tree's particles 0..nquery-1 (storage
    order) from all n tree particles, self excluded; with rows (0-based indices < nquery: the
    active particles of individual time steps) of those only (the other columns are zero).

    criterion "geometric" (theta) or "relative" (alpha, with aold (nquery,) = |a| of the
    previous step; None or entries <= 0: geometric with theta for those targets' groups).
    order 1: monopole + dipole, 2: quadrupole.  Returns a GravityResult.
    """
    nquery = int(nquery)
    if not 0 <= nquery <= tree.n:
        raise ValueError(f"nquery must be in 0..{tree.n}, got {nquery}")
    args = _walk_args(tree, mp, G, theta, criterion, alpha, order, ngroup)
    acc, pot, npn, npp = _result(nquery)
    if rows is None:
        qmask = np.ones(nquery, dtype=np.int32)
    else:
        qmask = np.zeros(nquery, dtype=np.int32)
        qmask[rows] = 1
        for a in (acc, pot, npn, npp):
            a[...] = 0
    ierr = _kernels.gravity_tree_api(nquery=nquery, perm=tree.perm, qmask=qmask, aold=_aold(aold, nquery),
                                     acc=acc, pot=pot, npn=npn, npp=npp, **args)
    if ierr != 0:
        raise RuntimeError(f"gravity_tree_api failed, ierr={ierr}")
    return GravityResult(acc, pot, npn, npp)


def accelerations_and_lists(tree: Tree, mp: Multipoles, nquery: int, rad: np.ndarray, mode: str,
                            store: np.ndarray, rank: np.ndarray, G: float = 1.0, theta: float = 0.5,
                            criterion: str = "geometric", alpha: float = 0.005,
                            aold: np.ndarray | None = None, order: int = 2, ngroup: int = DEFAULT_NGROUP,
                            capacity: int | None = None) -> tuple[GravityResult, np.ndarray, np.ndarray]:
    """accelerations() of the particles 0..nquery-1 (all of them targets) and, from the same
    walk, their neighbour lists (sec. 3.4): rad (n,) the tree particles' search radii, mode
    "gather" (r < rad_i) or "symmetric" (r < max(rad_i, rad_j)), self included; store (n,) int32
    the index of each tree particle in the caller's particle store (0-based, -1: not held), rank
    (nstore,) int32 the row order of the store's particles (a permutation: each row ascending in
    it).  Returns (GravityResult, offsets int64 (nquery + 1,), indices int32), the indices store
    indices -- gpmtree.tree.neighbours over the store, entry for entry -- and the gravity that
    of accelerations() bit for bit.  capacity: expected total list length (default 64 nquery;
    the call is repeated once if it was short)."""
    nquery = int(nquery)
    if not 0 <= nquery <= tree.n:
        raise ValueError(f"nquery must be in 0..{tree.n}, got {nquery}")
    if mode not in ("gather", "symmetric"):
        raise ValueError(f"mode must be 'gather' or 'symmetric', got {mode!r}")
    _check(rad, np.float64, "rad", (tree.n,))
    _check(store, np.int32, "store", (tree.n,))
    _check(rank, np.int32, "rank", (rank.shape[0],))
    args = _walk_args(tree, mp, G, theta, criterion, alpha, order, ngroup)
    acc, pot, npn, npp = _result(nquery)
    offsets = np.zeros(nquery + 1, dtype=np.int64)
    need = int(capacity) if capacity is not None else 64 * max(nquery, 1)
    for _ in range(2):
        indices = np.empty(max(need, 1), dtype=np.int32)
        nneeded, ierr = _kernels.gravity_tree_lists_api(
            nquery=nquery, perm=tree.perm, aold=_aold(aold, nquery), rad=rad, mode=1 if mode == "gather" else 2,
            store=store + np.int32(1), roworder=rank + np.int32(1), offsets=offsets, indices=indices, acc=acc, pot=pot,
            npn=npn, npp=npp, **args)
        if ierr != 1:
            break
        need = int(nneeded)
    if ierr == 3:
        raise RuntimeError("gravity_tree_lists_api: a neighbour is not in the store (the halo is short)")
    if ierr != 0:
        raise RuntimeError(f"gravity_tree_lists_api failed, ierr={ierr}")
    return GravityResult(acc, pot, npn, npp), offsets, indices[: offsets[-1]]


def accelerations_at(tree: Tree, mp: Multipoles, targets: np.ndarray, eps_targets=0.0,
                     G: float = 1.0, theta: float = 0.5, criterion: str = "geometric",
                     alpha: float = 0.005, aold: np.ndarray | None = None, order: int = 2,
                     ngroup: int = DEFAULT_NGROUP) -> GravityResult:
    """Acceleration and potential at arbitrary points targets (3, nt) with Plummer softenings
    eps_targets (scalar or (nt,)), from all tree particles (none excluded).  As accelerations."""
    _check(targets, np.float64, "targets", (3, None))
    nt = targets.shape[1]
    teps = _eps_array(eps_targets, nt, "eps_targets")
    args = _walk_args(tree, mp, G, theta, criterion, alpha, order, ngroup)
    acc, pot, npn, npp = _result(nt)
    ierr = _kernels.gravity_points_api(nt=nt, tpos=targets, teps=teps, aold=_aold(aold, nt),
                                       acc=acc, pot=pot, npn=npn, npp=npp, **args)
    if ierr != 0:
        raise RuntimeError(f"gravity_points_api failed, ierr={ierr}")
    return GravityResult(acc, pot, npn, npp)


def direct(pos: np.ndarray, weight: np.ndarray, eps=0.0, G: float = 1.0,
           nquery: int | None = None, targets: np.ndarray | None = None,
           eps_targets=0.0) -> tuple[np.ndarray, np.ndarray]:
    """Direct summation O(n nt), same softening as the walk: (acc (3, nt), pot (nt,)).

    Targets: the sources 0..nquery-1 (self excluded; default nquery = n), or the points
    ``targets`` (3, nt) with softenings ``eps_targets`` (nothing excluded)."""
    _check(pos, np.float64, "pos", (3, None))
    n = pos.shape[1]
    _check(weight, np.float64, "weight", (n,))
    eps = _eps_array(eps, n, "eps")
    if targets is None:
        nq = n if nquery is None else int(nquery)
        if not 0 <= nq <= n:
            raise ValueError(f"nquery must be in 0..{n}, got {nq}")
        tpos = np.asfortranarray(pos[:, :nq])
        teps = np.ascontiguousarray(eps[:nq])
        tself = np.arange(1, nq + 1, dtype=np.int32)
    else:
        if nquery is not None:
            raise ValueError("give nquery or targets, not both")
        _check(targets, np.float64, "targets", (3, None))
        tpos = targets
        nq = targets.shape[1]
        teps = _eps_array(eps_targets, nq, "eps_targets")
        tself = np.zeros(nq, dtype=np.int32)
    acc = np.empty((3, nq), dtype=np.float64, order="F")
    pot = np.empty(nq, dtype=np.float64)
    ierr = _kernels.gravity_direct_api(n=n, pos=pos, w=weight, eps=eps, nt=nq, tpos=tpos,
                                       teps=teps, tself=tself, gconst=float(G), acc=acc, pot=pot)
    if ierr != 0:
        raise RuntimeError(f"gravity_direct_api failed, ierr={ierr}")
    return acc, pot


def potential_energy(mass: np.ndarray, pot: np.ndarray) -> float:
    """Self-gravitational potential energy W = sum_i m_i Phi_i / 2 (pot without self-energy)."""
    return 0.5 * float(np.dot(mass, pot))


def spline_kernel(r: np.ndarray, h: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """The softened pair kernel at separations r >= 0 with support h (G = m = 1): returns
    (fac, wp), acceleration -fac * dx, potential wp; Newtonian (1/r^3, -1/r) for r >= h."""
    r = np.ascontiguousarray(r, dtype=np.float64).ravel()
    hh = np.broadcast_to(np.asarray(h, dtype=np.float64), r.shape).copy()
    fac = np.empty_like(r)
    wp = np.empty_like(r)
    _kernels.gravity_spline_api(m=r.size, r2=r * r, h=hh, fac=fac, wp=wp)
    return fac, wp


def _external(pos: np.ndarray, kind: int, p) -> tuple[np.ndarray, np.ndarray]:
    _check(pos, np.float64, "pos", (3, None))
    n = pos.shape[1]
    acc = np.empty((3, n), dtype=np.float64, order="F")
    pot = np.empty(n, dtype=np.float64)
    par = np.zeros(5, dtype=np.float64)
    par[: len(p)] = p
    if n == 0:    # (no targets: f2py refuses empty arrays; a rank with no active particle)
        return acc, pot
    ierr = _kernels.gravity_external_api(n=n, pos=pos, kind=kind, p=par, acc=acc, pot=pot)
    if ierr != 0:
        raise RuntimeError(f"gravity_external_api failed, ierr={ierr}")
    return acc, pot


def _vec3(v, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).ravel()
    if a.shape != (3,):
        raise ValueError(f"{name} must have 3 components, got {a.shape}")
    return a


def external_point_mass(pos: np.ndarray, GM: float, r0: float, centre=(0.0, 0.0, 0.0)
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed point mass of the paper's eq. 19 at ``centre``:
    a = -GM/r^2 (1 - exp(-(r/r0)^3)) r_hat and its potential (Phi(inf) = 0)
    Phi = -GM (1 - exp(-X))/r - (GM/r0) Gamma(2/3, X), X = (r/r0)^3 (see point_mass_potential).
    Returns (acc (3, n), pot (n,))."""
    if not float(r0) > 0.0:
        raise ValueError(f"r0 must be > 0, got {r0}")
    return _external(pos, 1, [*_vec3(centre, "centre"), float(GM), float(r0)])


def point_mass_potential(r: np.ndarray, GM: float, r0: float) -> np.ndarray:
    """Phi(r) of the eq.-19 point mass (via the Fortran kernel, on the x axis)."""
    r = np.asarray(r, dtype=np.float64).ravel()
    pos = np.zeros((3, r.size), order="F")
    pos[0] = r
    return external_point_mass(pos, GM, r0)[1]


def external_uniform(pos: np.ndarray, g) -> tuple[np.ndarray, np.ndarray]:
    """Uniform field: a = g (3,), Phi = -g.x.  Returns (acc (3, n), pot (n,))."""
    return _external(pos, 2, _vec3(g, "g"))


def external_harmonic(pos: np.ndarray, omega: float, centre=(0.0, 0.0, 0.0)
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Harmonic well: a = -omega^2 (x - centre), Phi = omega^2 |x - centre|^2 / 2."""
    return _external(pos, 3, [*_vec3(centre, "centre"), float(omega)])
