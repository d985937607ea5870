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
      sorted by ascending j.  Fortran consumers: do k = offsets(i)+1, offsets(i+1);
      j = indices(k)+1.
    * Tie rule (strict ``<``): with d2 = sum_d (x_j[d] - x_i[d])**2 accumulated over
      d = 0..ndim-1 in that order, in float64, j is a gather neighbour of i iff
      ``d2 < rad[i]*rad[i]`` and a symmetric neighbour iff ``d2 < max(rad[i], rad[j])**2``.
      A particle exactly at distance rad is NOT a neighbour (on an exact lattice with
      rad = spacing the nearest lattice neighbours are excluded); self is included when
      rad[i] > 0.  The tree's pruning is exact for this rule: the lists equal a brute-force
      evaluation of the same expression bit for bit.  (A ``-Dnative=true`` build may contract
      the sum into FMAs, which can move a pair lying within an ulp of the radius.)
    * Tree arrays are the Fortran kernels' working storage and use Fortran 1-based indices
      (``perm``: tree position -> particle, node ids, node ranges; 0 in node_child/node_next
      means none).  ``Tree.order`` gives the 0-based permutation.
    * ``neighbours`` and ``kth_distances`` read the tree's sorted copy of the positions;
      ``pos`` must be the positions the tree was built from.  Radii may change after build.

Complexity and cost
    build: O(n) Morton keys + O(n) radix sort + O(n) tree (depth bounded by the key bits).
    neighbours: O(nquery (log n + m)) with m ~ 2 x the neighbours per row (the candidates
    tested); kth_distances likewise with m ~ k, one pass when the guess holds > k others.
    Measured (benchmarks/bench_tree.py, one core, 45 neighbours in 3-D, N = 1e4..1e6):
    build ~0.05 us per particle, gather search ~0.45-0.6 us per particle with the local
    particles in curve order (``curve_order``; ~0.5-1 us in random order), both O(N).  Reuse
    a ``SearchBuffers`` (and ``build_tree(reuse=old_tree)``) across steps: fresh result
    memory costs first-touch page faults, up to ~+75 % of the search at N = 1e6 on a VM.
    Memory: the tree ~ (20 + 8 ndim) n + (24 + 16 ndim) nnodes bytes (nnodes ~ 0.15-0.35 n
    at leafsize 16); a search uses the result and a row buffer of the lists' size.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gpmtree import _kernels

__all__ = [
    "DEFAULT_LEAFSIZE",
    "SearchBuffers",
    "Tree",
    "bounding_cube",
    "build_tree",
    "curve_order",
    "kth_distances",
    "morton_keys",
    "neighbours",
]

DEFAULT_LEAFSIZE = 16
_NODE_ARRAYS = ("node_first", "node_count", "node_child", "node_next", "node_bmin", "node_bmax",
                "node_rmax")
_MODES = {"gather": 0, "symmetric": 1}


def _check(arr, dtype, name: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """Return ``arr`` unchanged if it is a numpy array of ``dtype``, Fortran-contiguous and of
    ``shape`` (None entries: any); else raise TypeError (type/dtype) or ValueError."""
    if not isinstance(arr, np.ndarray):
        raise TypeError(f"{name} must be a numpy.ndarray, got {type(arr).__name__}")
    if arr.dtype != np.dtype(dtype):
        raise TypeError(f"{name} must have dtype {np.dtype(dtype)}, got {arr.dtype}")
    if shape is not None and (
            arr.ndim != len(shape)
            or any(s is not None and s != a for s, a in zip(shape, arr.shape, strict=True))):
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
    lo = np.asarray(lo, dtype=np.float64).reshape(-1).copy(order="F")
    _check(lo, np.float64, "lo", (ndim,))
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
    """0-based permutation (intp) sorting pos along the Morton curve:
    ``pos[:, curve_order(pos)]`` is in curve order."""
    return morton_keys(pos, lo, width)[1].astype(np.intp)


def build_tree(pos: np.ndarray, rad: np.ndarray, leafsize: int = DEFAULT_LEAFSIZE,
               lo=None, width=None, ncap: int | None = None, reuse: Tree | None = None) -> Tree:
    """Build the tree of all particles pos (ndim, n) with search radii rad (n,).

    leafsize: most particles in a leaf (coincident particles may exceed it).  (lo, width): the
    Morton cube (default: the bounding cube).  ncap: initial node capacity (default: an
    estimate); if the nodes overflow it the arrays are doubled and the build repeated.
    reuse: a previous Tree whose arrays are overwritten when their sizes fit (the driver's
    steady state: no fresh memory per step); it must not be used afterwards.
    """
    ndim, n = _check_pos(pos)
    _check(rad, np.float64, "rad", (n,))
    leafsize = int(leafsize)
    if leafsize < 1:
        raise ValueError(f"leafsize must be >= 1, got {leafsize}")
    lo, width = _cube(pos, lo, width, ndim)
    old = reuse if reuse is not None and (reuse.ndim, reuse.n) == (ndim, n) else None
    if old is not None:
        keys, perm, spos, srad = old.keys, old.perm, old.spos, old.srad
    else:
        keys = np.empty(n, dtype=np.int64)
        perm = np.empty(n, dtype=np.int32)
        spos = np.empty((n, ndim), dtype=np.float64, order="F")
        srad = np.empty(n, dtype=np.float64)
    # measured: 0.13-0.37 n nodes for leafsize 8-16 (uniform and clustered), <= 2n - 1 always
    if ncap is None:
        ncap = int(n * min(2.0, 0.3 + 3.0 / leafsize)) + 64
    ncap = max(int(ncap), 1)
    while True:
        if old is not None and old.ncap >= ncap:
            nodes = {name: getattr(old, name) for name in _NODE_ARRAYS}
            ncap = old.ncap
        else:
            nodes = {
                "node_first": np.empty(ncap, dtype=np.int32),
                "node_count": np.empty(ncap, dtype=np.int32),
                "node_child": np.empty(ncap, dtype=np.int32),
                "node_next": np.empty(ncap, dtype=np.int32),
                "node_bmin": np.empty((ndim, ncap), dtype=np.float64, order="F"),
                "node_bmax": np.empty((ndim, ncap), dtype=np.float64, order="F"),
                "node_rmax": np.empty(ncap, dtype=np.float64),
            }
        nnodes, ierr = _kernels.tree_build_api(
            pos=pos, rad=rad, lo=lo, width=width, leafsize=leafsize, keys=keys, perm=perm,
            spos=spos, srad=srad, ndim=ndim, n=n, ncap=ncap, **nodes)
        if ierr == 0:
            break
        if ierr != 1 or ncap >= 2 * n - 1:     # 2n - 1 nodes always suffice
            raise RuntimeError(f"tree_build_api failed, ierr={ierr}, ncap={ncap}")
        ncap = min(2 * ncap, 2 * n - 1)
        old = None
    return Tree(ndim=ndim, n=n, leafsize=leafsize, nnodes=int(nnodes), lo=lo, width=width,
                keys=keys, perm=perm, spos=spos, srad=srad, **nodes)


def _check_tree_pos(tree: Tree, pos) -> None:
    ndim, n = _check_pos(pos)
    if (ndim, n) != (tree.ndim, tree.n):
        raise ValueError(f"pos has shape {pos.shape}, "
                         f"the tree was built for ({tree.ndim}, {tree.n})")


def _nquery(tree: Tree, nquery) -> int:
    nquery = int(nquery)
    if not 0 <= nquery <= tree.n:
        raise ValueError(f"nquery must be in 0..{tree.n}, got {nquery}")
    return nquery


def _node_args(tree: Tree) -> dict:
    return {"perm": tree.perm, "spos": tree.spos, "node_first": tree.node_first,
            "node_count": tree.node_count, "node_child": tree.node_child,
            "node_next": tree.node_next, "node_bmin": tree.node_bmin,
            "node_bmax": tree.node_bmax, "ndim": tree.ndim, "n": tree.n, "ncap": tree.ncap}


@dataclass
class SearchBuffers:
    """Reusable storage for ``neighbours``: the result buffer ``indices`` and the row buffer
    ``work`` (int32).  Pass the same object every step so that the lists do not need fresh
    memory (page faults) on each call; the arrays grow when needed, never shrink.  The
    indices a call returns are a view of ``indices``, valid until the next call with it."""

    indices: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int32))
    work: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int32))

    def reserve(self, nindices: int, nwork: int) -> None:
        if self.indices.shape[0] < nindices:
            self.indices = np.empty(nindices, dtype=np.int32)
        if self.work.shape[0] < nwork:
            self.work = np.empty(nwork, dtype=np.int32)


def neighbours(tree: Tree, pos: np.ndarray, rad: np.ndarray, nquery: int,
               mode: str = "gather", capacity: int | None = None,
               buffers: SearchBuffers | None = None,
               row_order: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour lists (CSR, 0-based) of particles 0..nquery-1 among all tree particles.

    pos: the (ndim, n) positions the tree was built from (checked; the kernel reads the
    tree's sorted copy).  rad (n,) >= 0: the radii of this search (may differ from those at
    build; the tree is not modified).  mode "gather": d2 < rad_i**2; "symmetric": d2 <
    max(rad_i, rad_j)**2 (strict; self included when rad_i > 0).  capacity: expected total
    length of the lists (default: the size of ``buffers`` if given and used before, else
    an estimate from counting the first ~1 % of the queries); if the buffers are too short
    the kernel reports the sizes needed and is called once more.  buffers: reusable storage
    (see SearchBuffers; default: fresh arrays).  Returns (offsets int64 (nquery+1,), indices int32
    (offsets[-1],)), indices a contiguous view of the buffer, each row ascending.
    row_order: int32 (n,), a permutation of 0..n-1; each row is then ascending in
    row_order[j] instead of j (the driver passes the rank of each particle's global key, so
    that the order of every neighbour sum is independent of storage and of the rank count).
    """
    _check_tree_pos(tree, pos)
    _check(rad, np.float64, "rad", (tree.n,))
    nquery = _nquery(tree, nquery)
    if mode not in _MODES:
        raise ValueError(f"mode must be one of {sorted(_MODES)}, got {mode!r}")
    buf = SearchBuffers() if buffers is None else buffers
    args = _node_args(tree)
    if row_order is None:
        rank = np.arange(1, tree.n + 1, dtype=np.int32)
    else:
        _check(row_order, np.int32, "row_order", (tree.n,))
        rank = row_order + np.int32(1)

    def call(nq, indices, work, offsets):
        nneeded, nwork_needed, ierr = _kernels.tree_neighbours_api(
            nnodes=tree.nnodes, mode=_MODES[mode], rad=rad, roworder=rank, offsets=offsets, indices=indices,
            nidx=indices.shape[0], work=work, nwork=work.shape[0], nquery=nq, **args)
        if ierr == 2:
            raise ValueError("neighbours: bad arguments (negative or NaN radius, or row_order not a permutation?)")
        if ierr not in (0, 1):
            raise RuntimeError(f"tree_neighbours_api failed, ierr={ierr}")
        return int(nneeded), int(nwork_needed), ierr

    if capacity is not None:
        cap = max(int(capacity), 1)
    elif buf.indices.shape[0] > 0:
        cap = buf.indices.shape[0]                   # what the last call needed
    else:
        # probe: count the lists of the first ~1 % of the queries (nothing is stored: the
        # kernel reports the size needed), scale up with a margin; buffer pages that are
        # never written cost no memory, and a short guess costs one more call
        nprobe = min(nquery, 1000 + nquery // 100)
        one = np.empty(1, dtype=np.int32)
        nprobe_nnz, _, _ = call(nprobe, one, one.copy(), np.zeros(nprobe + 1, dtype=np.int64))
        cap = int(1.25 * nprobe_nnz * nquery / max(nprobe, 1)) + 64
    buf.reserve(cap, cap + tree.n + 1)           # a row may overshoot by its candidates
    offsets = np.zeros(nquery + 1, dtype=np.int64)
    for _ in range(2):
        nneeded, nwork_needed, ierr = call(nquery, buf.indices, buf.work, offsets)
        if ierr == 0:
            return offsets, buf.indices[: offsets[-1]]
        buf.reserve(nneeded, nwork_needed)
    raise RuntimeError("tree_neighbours_api overflowed twice")  # pragma: no cover


def kth_distances(tree: Tree, pos: np.ndarray, nquery: int, k: int,
                  rguess: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Distances (dk, dk1) of particles 0..nquery-1 to their k-th and (k+1)-th nearest OTHER
    particle (self excluded; a distinct particle at the same position counts, at distance 0).

    rguess (nquery,) float64: first search radius per particle; entries <= 0, or rguess None,
    use a mean-density estimate.  A query with fewer than k+1 others strictly inside is
    retried with the radius grown by max(2**(1/ndim), ((k+1)/found)**(1/ndim)); a too-large
    guess costs candidates.  About 1.15 x the previous step's h_i usually needs one pass
    (h_i itself holds exactly k others, so it would always need a second).  The driver sets
    h_i = (dk + dk1)/2 so that exactly k others lie strictly inside h_i (if dk < dk1).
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


def rows_kth_smoothing(pos: np.ndarray, offsets: np.ndarray, indices: np.ndarray, rows: np.ndarray,
                       k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(dk1, h, count) of the listed local rows from their CSR entries (self excluded by index):
    the (k+1)-th nearest entry's distance, the smoothing length by the rule of
    gpmtree.neighbours.smoothing_for_count from the k-th and (k+1)-th (the tree's squared
    distances, so the same bits when the row holds the k+1 nearest), and the entries inside it.
    A row with fewer than k+1 others gets dk1 = h = huge."""
    _check_pos(pos)
    _check(offsets, np.int64, "offsets", (None,))
    _check(indices, np.int32, "indices", (None,))
    rows = np.ascontiguousarray(rows, dtype=np.int32)
    nq = rows.size
    dk1, h = np.empty(nq), np.empty(nq)
    cnt = np.empty(nq, dtype=np.int32)
    if nq:
        _kernels.rows_kth_smoothing_api(k=int(k), rows=rows, pos=pos, offsets=offsets,
                                        indices=indices if indices.size else np.zeros(1, dtype=np.int32),
                                        dk1=dk1, h=h, cnt=cnt)
    return dk1, h, cnt


def rows_min_within(pos: np.ndarray, h: np.ndarray, v: np.ndarray, offsets: np.ndarray,
                    indices: np.ndarray, pair: bool = False) -> np.ndarray:
    """int64 (nloc,): for each local row, the smallest v (int64, all entries) over its CSR
    entries within h_i of it (pair: within max(h_i, h_j), the pairs of a symmetric list),
    itself included (independent of the list's skin and row order)."""
    _check_pos(pos)
    _check(offsets, np.int64, "offsets", (None,))
    _check(indices, np.int32, "indices", (None,))
    _check(h, np.float64, "h", (pos.shape[1],))
    _check(v, np.int64, "v", (pos.shape[1],))
    nloc = offsets.size - 1
    out = np.empty(nloc, dtype=np.int64)
    if nloc:
        _kernels.rows_min_within_api(pos=pos, h=h, v=v, offsets=offsets,
                                     indices=indices if indices.size else np.zeros(1, dtype=np.int32), vmin=out,
                                     pair=int(bool(pair)))
    return out


def refit_tree(tree: Tree, pos: np.ndarray) -> Tree:
    """The tree's node boxes for moved particles pos (ndim, n), in place, its topology and
    particle order kept (the node updates between rebuilds, sec. 3.4): every node holds the
    same particles, its box is again the tight box of their new positions.  The Morton keys
    and the radii (srad, node_rmax) are the build's: for walks that use the boxes (gravity),
    not for neighbour searches."""
    ndim, n = _check_pos(pos)
    if (ndim, n) != (tree.ndim, tree.n):
        raise ValueError(f"pos is ({ndim}, {n}), the tree holds ({tree.ndim}, {tree.n})")
    _kernels.tree_refit_api(pos=pos, perm=tree.perm, spos=tree.spos, nnodes=tree.nnodes,
                            node_first=tree.node_first, node_count=tree.node_count, node_child=tree.node_child,
                            node_next=tree.node_next, node_bmin=tree.node_bmin, node_bmax=tree.node_bmax)
    return tree


def rows_signal_speed(pos: np.ndarray, vel: np.ndarray, cs: np.ndarray, h: np.ndarray, offsets: np.ndarray,
                      indices: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """(rows.size,): each listed local particle's signal speed from its neighbours within h_i,
    max_j (c_i + c_j)/2 + 3/2 max(0, -w_ij) (w_ij < 0 approaching), at least c_i (fortran/tree.f90)."""
    _check_pos(pos)
    _check(vel, np.float64, "vel", pos.shape)
    _check(cs, np.float64, "cs", (pos.shape[1],))
    _check(h, np.float64, "h", (pos.shape[1],))
    _check(offsets, np.int64, "offsets", (None,))
    _check(indices, np.int32, "indices", (None,))
    rows = np.ascontiguousarray(rows, dtype=np.int32) + 1
    out = np.empty(rows.size, dtype=np.float64)
    if rows.size:
        _kernels.rows_signal_speed_api(rows=rows, pos=pos, vel=vel, cs=cs, h=h, offsets=offsets,
                                       indices=indices if indices.size else np.zeros(1, dtype=np.int32), vsig=out)
    return out
