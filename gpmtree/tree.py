"""Barnes-Hut tree, Morton curve and neighbour search (Python face of fortran/tree.f90).

Purpose
    One tree per step over ALL particles the rank holds -- the local ones first, then the
    ghost copies the caller appended (periodic images, later other ranks' particles; the tree
    itself is not periodic) -- serves the neighbour lists of the local particles (the first
    ``nquery``), the k-th-neighbour distances that set variable smoothing lengths, and later
    the gravity multipoles.  The Morton order it sorts by is also exposed (``curve_order``,
    ``morton_keys``) so the driver can keep local particles in curve order (cache locality)
    and the MPI decomposition can cut the curve into per-rank key ranges.

Conventions
    * ``pos`` has shape (ndim, n), float64, Fortran order (column i = particle i), ndim 1..3;
      ``rad`` (n,) float64 is each particle's search radius (support radius h_i times the
      caller's skin factor).  Inputs are checked, never silently converted: a wrong dtype
      raises TypeError, a wrong shape or a non-Fortran-contiguous array raises ValueError.
    * Neighbour lists are CSR, 0-based: ``offsets`` int64 (nquery+1,), offsets[0] = 0;
      ``indices`` int32; row i (query i, storage order) is indices[offsets[i]:offsets[i+1]],
      sorted by ascending j, self included.
    * Tie rule (strict ``<``): with d2 = sum_d (x_j[d] - x_i[d])**2 accumulated over d in
      order, in float64, j is a gather neighbour of i iff ``d2 < rad[i]*rad[i]`` and a
      symmetric neighbour iff ``d2 < max(rad[i], rad[j])**2``.  A particle exactly at
      distance rad is NOT a neighbour.  The tree's pruning is exact for this rule: the lists
      equal a brute-force evaluation of the same expression bit for bit (compiled without
      FMA contraction, the default non-native build).
    * Tree arrays are the Fortran kernels' working storage and use Fortran 1-based indices
      (``perm``: tree position -> particle, node ids, node ranges; 0 in node_child/node_next
      means none).  ``Tree.order`` gives the 0-based permutation.

Complexity
    build: O(n) Morton keys + O(n) radix sort + O(n) tree (depth bounded by the key bits);
    neighbours: O(nquery (log n + m)) for m neighbours per row; kth_distances likewise with
    m ~ k.  Memory: the tree is ~ (8 + 8 ndim + 4) n + (16 + 16 ndim + 8) nnodes bytes; a
    search also holds a transient row buffer the size of ``indices``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gpmtree import _kernels

__all__ = [
    "DEFAULT_LEAFSIZE",
    "Tree",
    "bounding_cube",
    "build_tree",
    "curve_order",
    "kth_distances",
    "morton_keys",
    "neighbours",
]

DEFAULT_LEAFSIZE = 8
_MODES = {"gather": 0, "symmetric": 1}


def _check(arr, dtype, name: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """Return ``arr`` unchanged if it is a numpy array of ``dtype``, Fortran-contiguous and of
    ``shape`` (None entries: any); else raise TypeError (type/dtype) or ValueError."""
    if not isinstance(arr, np.ndarray):
        raise TypeError(f"{name} must be a numpy.ndarray, got {type(arr).__name__}")
    if arr.dtype != np.dtype(dtype):
        raise TypeError(f"{name} must have dtype {np.dtype(dtype)}, got {arr.dtype}")
    if shape is not None:
        if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
            want = tuple("any" if s is None else s for s in shape)
            raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if not arr.flags.f_contiguous:
        raise ValueError(f"{name} must be Fortran-contiguous (np.asfortranarray), it is not")
    return arr


def _check_pos(pos) -> tuple[int, int]:
    if isinstance(pos, np.ndarray) and pos.ndim != 2:
        raise ValueError(f"pos must have shape (ndim, n), got {pos.shape}")
    _check(pos, np.float64, "pos", (None, None))
    ndim, n = pos.shape
    if not 1 <= ndim <= 3:
        raise ValueError(f"pos must have shape (ndim, n) with ndim in 1..3, got {pos.shape}")
    return ndim, n


@dataclass
class Tree:
    """The tree over n particles in ndim dimensions (arrays owned by Python, filled by Fortran).

    Particle data in tree (curve) order: ``keys`` int64 (n,), sorted Morton keys;
    ``perm`` int32 (n,), 1-based particle index at each tree position; ``spos`` (n, ndim)
    float64, positions (transposed for unit-stride distance loops); ``srad`` (n,) radii at build.
    Nodes (capacity ``ncap`` >= ``nnodes``, depth-first preorder, root = 1): ``node_first``,
    ``node_count`` (range of tree positions), ``node_child`` (first child, 0 = leaf),
    ``node_next`` (threaded skip pointer, 0 = end), ``node_bmin``/``node_bmax`` (ndim, ncap)
    tight boxes, ``node_rmax`` max radius.  ``lo``, ``width``: the Morton cube.
    """

    ndim: int
    n: int
    leafsize: int
    nnodes: int
    lo: np.ndarray
    width: float
    keys: np.ndarray
    perm: np.ndarray
    spos: np.ndarray
    srad: np.ndarray
    node_first: np.ndarray
    node_count: np.ndarray
    node_child: np.ndarray
    node_next: np.ndarray
    node_bmin: np.ndarray
    node_bmax: np.ndarray
    node_rmax: np.ndarray

    @property
    def ncap(self) -> int:
        return int(self.node_first.shape[0])

    @property
    def order(self) -> np.ndarray:
        """0-based permutation: tree position -> particle index (``pos[:, tree.order]``)."""
        return self.perm.astype(np.intp) - 1

    @property
    def nleaves(self) -> int:
        return int(np.count_nonzero(self.node_child[: self.nnodes] == 0))


def bounding_cube(pos: np.ndarray) -> tuple[np.ndarray, float]:
    """Smallest cube (lo, width) holding pos (width 1 if all points coincide)."""
    ndim, n = _check_pos(pos)
    lo = np.zeros(ndim, dtype=np.float64)
    width = _kernels.tree_bounding_cube_api(pos=pos, lo=lo, ndim=ndim, n=n)
    return lo, float(width)


def _cube(pos, lo, width, ndim):
    if lo is None or width is None:
        if lo is not None or width is not None:
            raise ValueError("give both lo and width, or neither")
        return bounding_cube(pos)
    lo = _check(np.asarray(lo, dtype=np.float64).reshape(-1).copy(order="F"), np.float64, "lo", (ndim,))
    width = float(width)
    if not width > 0.0:
        raise ValueError(f"width must be positive, got {width}")
    return lo, width


def morton_keys(pos: np.ndarray, lo=None, width=None) -> tuple[np.ndarray, np.ndarray]:
    """Morton keys of pos in the cube (lo, width) (default: the bounding cube), sorted.

    Returns (keys, perm): keys int64 (n,) ascending; perm int32 (n,) 0-based, keys[t] is the
    key of particle perm[t].  21 bits per dimension in 3-D, 31 in 2-D, 62 in 1-D; within a
    group of ndim bits, x is the least significant.  Positions outside the cube are clamped.
    Give an explicit (lo, width) -- e.g. the global domain -- for keys comparable across ranks.
    """
    ndim, n = _check_pos(pos)
    lo, width = _cube(pos, lo, width, ndim)
    keys = np.empty(n, dtype=np.int64)
    perm = np.empty(n, dtype=np.int32)
    _kernels.tree_morton_sort_api(pos=pos, lo=lo, width=width, keys=keys, perm=perm, ndim=ndim, n=n)
    perm -= 1
    return keys, perm


def curve_order(pos: np.ndarray, lo=None, width=None) -> np.ndarray:
    """0-based permutation (intp) sorting pos along the Morton curve: ``pos[:, curve_order(pos)]``."""
    return morton_keys(pos, lo, width)[1].astype(np.intp)


def build_tree(pos: np.ndarray, rad: np.ndarray, leafsize: int = DEFAULT_LEAFSIZE,
               lo=None, width=None) -> Tree:
    """Build the tree of all particles pos (ndim, n) with search radii rad (n,).

    leafsize: most particles in a leaf (coincident particles may exceed it).  The node arrays
    start at a capacity estimate and are grown (x2) and the build retried if they overflow.
    """
    ndim, n = _check_pos(pos)
    _check(rad, np.float64, "rad", (n,))
    leafsize = int(leafsize)
    if leafsize < 1:
        raise ValueError(f"leafsize must be >= 1, got {leafsize}")
    lo, width = _cube(pos, lo, width, ndim)
    keys = np.empty(n, dtype=np.int64)
    perm = np.empty(n, dtype=np.int32)
    spos = np.empty((n, ndim), dtype=np.float64, order="F")
    srad = np.empty(n, dtype=np.float64)
    # uniform data need ~ 0.3 n/leafsize nodes (leafsize 8); clustered data somewhat more
    ncap = max(64, (3 * n) // (2 * leafsize) + 64)
    while True:
        nodes = dict(
            node_first=np.empty(ncap, dtype=np.int32),
            node_count=np.empty(ncap, dtype=np.int32),
            node_child=np.empty(ncap, dtype=np.int32),
            node_next=np.empty(ncap, dtype=np.int32),
            node_bmin=np.empty((ndim, ncap), dtype=np.float64, order="F"),
            node_bmax=np.empty((ndim, ncap), dtype=np.float64, order="F"),
            node_rmax=np.empty(ncap, dtype=np.float64),
        )
        nnodes, ierr = _kernels.tree_build_api(
            pos=pos, rad=rad, lo=lo, width=width, leafsize=leafsize, keys=keys, perm=perm,
            spos=spos, srad=srad, ndim=ndim, n=n, ncap=ncap, **nodes)
        if ierr == 0:
            break
        if ierr != 1:
            raise RuntimeError(f"tree_build_api failed, ierr={ierr}")
        ncap *= 2
    return Tree(ndim=ndim, n=n, leafsize=leafsize, nnodes=int(nnodes), lo=lo, width=width,
                keys=keys, perm=perm, spos=spos, srad=srad, **nodes)


def _check_tree_pos(tree: Tree, pos) -> None:
    ndim, n = _check_pos(pos)
    if (ndim, n) != (tree.ndim, tree.n):
        raise ValueError(f"pos has shape {pos.shape}, the tree was built for ({tree.ndim}, {tree.n})")


def _nquery(tree: Tree, nquery) -> int:
    nquery = int(nquery)
    if not 0 <= nquery <= tree.n:
        raise ValueError(f"nquery must be in 0..{tree.n}, got {nquery}")
    return nquery


def _node_args(tree: Tree) -> dict:
    return dict(perm=tree.perm, spos=tree.spos, node_first=tree.node_first,
                node_count=tree.node_count, node_child=tree.node_child,
                node_next=tree.node_next, node_bmin=tree.node_bmin, node_bmax=tree.node_bmax,
                ndim=tree.ndim, n=tree.n, ncap=tree.ncap)


def neighbours(tree: Tree, pos: np.ndarray, rad: np.ndarray, nquery: int,
               mode: str = "gather", capacity: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour lists (CSR, 0-based) of particles 0..nquery-1 among all tree particles.

    pos: the (ndim, n) positions the tree was built from (checked; the kernel reads the
    tree's sorted copy).  rad (n,): the radii of this search (may differ from those at build;
    the tree is not modified).  mode "gather": d2 < rad_i**2; "symmetric": d2 <
    max(rad_i, rad_j)**2 (strict, self included).  capacity: initial length of the indices
    buffer (default 64 per query); if too short the kernel reports the size needed and is
    called once more.  Returns (offsets int64 (nquery+1,), indices int32 (offsets[-1],)), the
    latter a contiguous view of the buffer, each row ascending.
    """
    _check_tree_pos(tree, pos)
    _check(rad, np.float64, "rad", (tree.n,))
    nquery = _nquery(tree, nquery)
    if mode not in _MODES:
        raise ValueError(f"mode must be one of {sorted(_MODES)}, got {mode!r}")
    cap = 64 * nquery + 64 if capacity is None else max(int(capacity), 1)
    offsets = np.zeros(nquery + 1, dtype=np.int64)
    args = _node_args(tree)
    for _ in range(2):
        indices = np.empty(cap, dtype=np.int32)
        nneeded, ierr = _kernels.tree_neighbours_api(
            nnodes=tree.nnodes, mode=_MODES[mode], rad=rad, offsets=offsets, indices=indices,
            nquery=nquery, nidx=cap, **args)
        if ierr == 0:
            return offsets, indices[: offsets[-1]]
        if ierr != 1:
            raise RuntimeError(f"tree_neighbours_api failed, ierr={ierr}")
        cap = int(nneeded)
    raise RuntimeError("tree_neighbours_api overflowed twice")  # pragma: no cover


def kth_distances(tree: Tree, pos: np.ndarray, nquery: int, k: int,
                  rguess: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Distances (dk, dk1) of particles 0..nquery-1 to their k-th and (k+1)-th nearest OTHER
    particle (self excluded; a distinct particle at the same position counts, at distance 0).

    rguess (nquery,) float64: first search radius per particle (e.g. the previous step's
    h_i); entries <= 0, or rguess None, use a mean-density estimate.  A too-small guess
    costs retries (radius x 2**(1/ndim) or more), a too-large one costs candidates.  The
    driver sets h_i = (dk + dk1)/2 so that exactly k others lie strictly inside h_i.
    """
    _check_tree_pos(tree, pos)
    nquery = _nquery(tree, nquery)
    k = int(k)
    if k < 1 or k + 1 > tree.n - 1:
        raise ValueError(f"k must be in 1..n-2 = {tree.n - 2}, got {k}")
    if rguess is None:
        rguess = np.zeros(nquery, dtype=np.float64)
    _check(rguess, np.float64, "rguess", (nquery,))
    dk = np.empty(nquery, dtype=np.float64)
    dk1 = np.empty(nquery, dtype=np.float64)
    ierr = _kernels.tree_kth_distance_api(nnodes=tree.nnodes, k=k, rguess=rguess, dk=dk, dk1=dk1,
                                          nquery=nquery, **_node_args(tree))
    if ierr != 0:
        raise RuntimeError(f"tree_kth_distance_api failed, ierr={ierr}")
    return dk, dk1
