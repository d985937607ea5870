!> Space-filling curve, Barnes-Hut tree and neighbour search of gpmtree.
!>
!> Keys.  Morton (bit-interleaved) keys, int64, of the positions in a bounding cube (lo, width):
!> 21 bits per dimension in 3-D (63-bit keys), 31 in 2-D (62), 62 in 1-D (62).  Within each
!> group of ndim bits, dimension 1 is the least significant bit.  Coordinates are clamped to
!> the cube, so keys are always valid (a badly chosen cube costs only efficiency).  Keys are
!> sorted by a stable MSD radix sort (8-bit digits, no recursion, insertion sort for small
!> ranges), O(n); perm(t) is the particle (1-based) at position t of the curve.
!>
!> Tree.  An octree (quadtree in 2-D, binary tree in 1-D) over the key-sorted particles.  A node
!> is a contiguous range first..first+count-1 of the sorted order; a node is split on the
!> highest key bit group in which its first and last keys differ (levels where all its
!> particles share one digit are skipped, so every internal node has >= 2 children), and is a
!> leaf when count <= leafsize or all its keys are equal (coincident particles: such a leaf may
!> exceed leafsize).  Splitting on key bits needs no floating-point geometry; all the geometry
!> the walks use is the tight bounding box of each node's particles, so the key precision and
!> the cube affect only the efficiency, never the result.
!> Nodes are numbered in depth-first preorder (root = 1), so
!>   node_child(p) = p + 1 for an internal node, 0 for a leaf;
!>   node_next(p)  = the node after p's subtree = next sibling, or the parent's next; 0 = end.
!> A stack-free walk is  p = 1; do while (p /= 0): if open: p = node_child(p) else
!> p = node_next(p).  The children of p are c = node_child(p), c = node_next(c), ... while
!> c /= node_next(p); a bottom-up pass is a loop p = nnodes, 1, -1 (children come after p).
!> Node data are separate arrays of capacity ncap (one column per node), so more can be added
!> without touching the others:
!>   node_first, node_count, node_child, node_next        (int32)
!>   node_bmin(ndim,:), node_bmax(ndim,:)                (tight bounding box)
!>   node_rmax                                           (max search radius in the node)
!> Gravity (Barnes-Hut) will add, in the same way and filled by the same bottom-up pass as the
!> boxes (see tree_bottom_up): node_mass(ncap), node_com(ndim, ncap), node_quad(6, ncap) (or
!> (3, ncap) in 2-D), and an opening size (e.g. the box diagonal) for the opening criterion.
!> Tree-order copies of the particle data: spos(n, ndim) (transposed, so that the distance
!> loops over a leaf's particles are unit-stride and vectorise) and srad(n).
!>
!> Neighbour search (all n particles are candidates; queries are particles 1..nquery):
!>   mode 0, gather:    j is a neighbour of i iff d2 <  rad_i**2,
!>   mode 1, symmetric: j is a neighbour of i iff d2 <  max(rad_i, rad_j)**2,
!> with d2 = ((x_j(1) - x_i(1))**2 + (x_j(2) - x_i(2))**2) + (x_j(3) - x_i(3))**2 (accumulated
!> in the order d = 1..ndim, parenthesised so the compiler keeps that order) and rad**2 = rad*rad,
!> in double precision.  The comparison is strict: a particle exactly at distance rad is NOT a
!> neighbour, and self (j = i, d2 = 0) is included whenever rad_i > 0.  Every pruning test uses
!> the squared distance to a box whose faces are exact particle coordinates; rounding is
!> monotone, so a pruned pair always has d2 >= the threshold in floating point too, and the
!> lists equal a brute-force evaluation of the expression above bit for bit.
!> Algorithm (per call, no recursion, all work arrays allocated once per call):
!>   * groups: the maximal nodes with <= NGROUP particles (or leaves), in tree order.  One
!>     stack-free walk per group collects the leaves within reach of the box of the group's
!>     queries (radius: their max rad, or max(that, node rmax) in symmetric mode), and their
!>     particles that pass the box test are copied into a compact structure-of-arrays list;
!>   * sub-groups: the maximal nodes with <= NSUB particles (or leaves) inside the group; the
!>     group list is filtered again against the sub-group's query box;
!>   * each query runs one unit-stride, branch-free distance loop over its sub-group list.
!> Each group's candidate list is sorted once by the caller's row-order label of each particle
!> (``rank``: a permutation of 1..n; the identity gives rows ascending in j; the driver passes
!> the order of the particles' global keys (ID, periodic image), so that every row, and every
!> sum over it, is in an order that does not depend on storage or on the rank count) -- a pass
!> when it already is, else a radix sort -- and filtering and scanning keep that order, so
!> every row comes out ascending in rank with no per-row sort.  Rows are written in tree order into a work buffer,
!> then copied into the CSR rows in storage order.
!> Cost: build O(n) (radix sort) + O(n) (tree, depth bounded by the key bits); search
!> O(nquery (log n + m)) for m candidates ~ a few times the neighbours per query.
!>
!> k-th neighbour distances: per query the distances to the k-th and (k+1)-th nearest other
!> particle (self excluded by index; coincident distinct particles count at distance 0).
!> Passes of the same group search with a per-query radius, starting at the guess; a query
!> with >= k+1 others strictly inside is finished by a quickselect of the squared distances,
!> one with fewer grows its radius by max(2**(1/ndim), ((k+1)/found)**(1/ndim)) for the next
!> pass.  A guess ~ 1.15 x the previous smoothing length usually needs one pass.
!>
!> Indices in all tree arrays are Fortran 1-based (perm, node ids, ranges); only the CSR
!> neighbour lists are 0-based.  No module state: all work arrays are local to each call.
module gpm_tree
  use gpm_kinds, only: dp, i4, i8
  implicit none
  private
  public :: morton_bits, bounding_cube, morton_keys, radix_sort_keys, morton_sort
  public :: tree_build, tree_bottom_up, tree_rmax, tree_neighbours, tree_kth_distances, rows_kth_smoothing
  public :: rows_min_within, rows_signal_speed, tree_refit

  integer(i4), parameter, public :: MODE_GATHER = 0_i4, MODE_SYMMETRIC = 1_i4
  integer(i4), parameter :: CHUNK = 64        !< block length of the candidate box tests
  integer(i4), parameter :: NGROUP = 128      !< search groups: nodes of <= NGROUP particles
  integer(i4), parameter :: NSUB = 8          !< sub-groups: nodes of <= NSUB particles, or leaves
  integer(i4), parameter :: STACK_SIZE = 1024 !< >= depth*(2**ndim-1)+1 for every ndim
  integer(i4), parameter :: MAX_DEPTH = 64    !< > key bits per dimension + 1 (root)

contains

  !> Bits per dimension of the Morton key.
  pure integer(i4) function morton_bits(ndim) result(nb)
    integer(i4), intent(in) :: ndim
    select case (ndim)
    case (1)
      nb = 62
    case (2)
      nb = 31
    case default
      nb = 21
    end select
  end function morton_bits

  !> Smallest axis-aligned cube holding all positions: lo = per-dimension minimum, width = the
  !> largest extent (1 if all positions coincide or n = 0).
  pure subroutine bounding_cube(ndim, n, pos, lo, width)
    integer(i4), intent(in) :: ndim, n
    real(dp), intent(in) :: pos(ndim, n)
    real(dp), intent(out) :: lo(ndim), width
    real(dp) :: hi(ndim)
    integer(i4) :: i
    if (n == 0) then
      lo = 0.0_dp
      width = 1.0_dp
      return
    end if
    lo = pos(:, 1)
    hi = pos(:, 1)
    do i = 2, n
      lo = min(lo, pos(:, i))
      hi = max(hi, pos(:, i))
    end do
    width = maxval(hi - lo)
    if (.not. (width > 0.0_dp)) width = 1.0_dp
  end subroutine bounding_cube

  !> Spread the low 21 bits of x to every third bit.
  pure elemental integer(i8) function spread3(x) result(y)
    integer(i8), intent(in) :: x
    y = iand(x, int(z'1FFFFF', i8))
    y = iand(ior(y, ishft(y, 32)), int(z'1F00000000FFFF', i8))
    y = iand(ior(y, ishft(y, 16)), int(z'1F0000FF0000FF', i8))
    y = iand(ior(y, ishft(y, 8)), int(z'100F00F00F00F00F', i8))
    y = iand(ior(y, ishft(y, 4)), int(z'10C30C30C30C30C3', i8))
    y = iand(ior(y, ishft(y, 2)), int(z'1249249249249249', i8))
  end function spread3

  !> Spread the low 31 bits of x to every second bit.
  pure elemental integer(i8) function spread2(x) result(y)
    integer(i8), intent(in) :: x
    y = iand(x, int(z'7FFFFFFF', i8))
    y = iand(ior(y, ishft(y, 16)), int(z'0000FFFF0000FFFF', i8))
    y = iand(ior(y, ishft(y, 8)), int(z'00FF00FF00FF00FF', i8))
    y = iand(ior(y, ishft(y, 4)), int(z'0F0F0F0F0F0F0F0F', i8))
    y = iand(ior(y, ishft(y, 2)), int(z'3333333333333333', i8))
    y = iand(ior(y, ishft(y, 1)), int(z'5555555555555555', i8))
  end function spread2

  !> Morton keys of the positions (storage order) in the cube (lo, width).
  pure subroutine morton_keys(ndim, n, pos, lo, width, keys)
    integer(i4), intent(in) :: ndim, n
    real(dp), intent(in) :: pos(ndim, n), lo(ndim), width
    integer(i8), intent(out) :: keys(n)
    integer(i4) :: i, d, nb
    integer(i8) :: imax, ic(3)
    real(dp) :: scale, rmaxc, s
    nb = morton_bits(ndim)
    imax = ishft(1_i8, nb) - 1_i8
    rmaxc = real(imax, dp)
    scale = 2.0_dp**nb/width
    do i = 1, n
      do d = 1, ndim
        s = min(max((pos(d, i) - lo(d))*scale, 0.0_dp), rmaxc)
        ic(d) = min(int(s, i8), imax)
      end do
      select case (ndim)
      case (1)
        keys(i) = ic(1)
      case (2)
        keys(i) = ior(spread2(ic(1)), ishft(spread2(ic(2)), 1))
      case default
        keys(i) = ior(ior(spread3(ic(1)), ishft(spread3(ic(2)), 1)), ishft(spread3(ic(3)), 2))
      end select
    end do
  end subroutine morton_keys

  !> Stable sort of non-negative int64 keys below 2**nbits (on entry in storage order, on
  !> exit ascending); perm(t) = the original (1-based) index of the key now at t.
  !> MSD radix sort, 8-bit digits from the top, without recursion (an explicit stack of
  !> ranges): a digit that all keys of a range share costs only its histogram, ranges of
  !> <= 32 keys are finished by insertion sort.  The first pass is the only one over all n
  !> keys; the later ones work on ranges that fit in cache, so the cost is O(n) with a small
  !> constant, and stable (counting passes and insertion sort are both stable).
  subroutine radix_sort_keys(n, nbits, keys, perm)
    integer(i4), intent(in) :: n, nbits
    integer(i8), intent(inout) :: keys(n)
    integer(i4), intent(out) :: perm(n)
    integer(i4), parameter :: RB = 8, NBK = 2**RB, SMALL = 32, NST = 64*NBK
    integer(i4) :: cnt(0:NBK - 1), st_a(NST), st_b(NST), st_top(NST)
    logical :: st_tmp(NST)
    integer(i8), allocatable :: k2(:)
    integer(i4), allocatable :: p2(:)
    integer(i4) :: i, sp, a, b, top, pos, len, dg, s, o, m
    logical :: intmp
    do i = 1, n
      perm(i) = i
    end do
    if (n < 2) return
    allocate (k2(n), p2(n))
    sp = 1
    st_a(1) = 1
    st_b(1) = n
    st_top(1) = nbits - 1
    st_tmp(1) = .false.
    do while (sp > 0)
      a = st_a(sp)
      b = st_b(sp)
      top = st_top(sp)
      intmp = st_tmp(sp)
      sp = sp - 1
      m = b - a + 1
      if (m <= SMALL .or. top < 0) then        ! finish in place, then home to keys/perm
        if (intmp) then
          if (top >= 0) call insertion_kp(k2(a:b), p2(a:b), m)
          keys(a:b) = k2(a:b)
          perm(a:b) = p2(a:b)
        else if (top >= 0) then
          call insertion_kp(keys(a:b), perm(a:b), m)
        end if
        cycle
      end if
      pos = max(0, top - RB + 1)
      len = top - pos + 1
      cnt = 0
      if (intmp) then
        do i = a, b
          dg = int(ibits(k2(i), pos, len), i4)
          cnt(dg) = cnt(dg) + 1
        end do
      else
        do i = a, b
          dg = int(ibits(keys(i), pos, len), i4)
          cnt(dg) = cnt(dg) + 1
        end do
      end if
      if (maxval(cnt) == m) then               ! one shared digit: next digit, same range
        sp = sp + 1
        st_a(sp) = a
        st_b(sp) = b
        st_top(sp) = pos - 1
        st_tmp(sp) = intmp
        cycle
      end if
      s = a - 1                                 ! bucket starts, and the sub-ranges to do
      do dg = 0, NBK - 1
        o = cnt(dg)
        cnt(dg) = s
        if (o > 0) then
          sp = sp + 1
          st_a(sp) = s + 1
          st_b(sp) = s + o
          st_top(sp) = pos - 1
          st_tmp(sp) = .not. intmp
        end if
        s = s + o
      end do
      if (intmp) then
        do i = a, b
          dg = int(ibits(k2(i), pos, len), i4)
          o = cnt(dg) + 1
          cnt(dg) = o
          keys(o) = k2(i)
          perm(o) = p2(i)
        end do
      else
        do i = a, b
          dg = int(ibits(keys(i), pos, len), i4)
          o = cnt(dg) + 1
          cnt(dg) = o
          k2(o) = keys(i)
          p2(o) = perm(i)
        end do
      end if
    end do
  end subroutine radix_sort_keys

  !> Stable insertion sort of (k, p)(1:m) by k.
  pure subroutine insertion_kp(k, p, m)
    integer(i4), intent(in) :: m
    integer(i8), intent(inout) :: k(m)
    integer(i4), intent(inout) :: p(m)
    integer(i4) :: i, j, pv
    integer(i8) :: kv
    do i = 2, m
      kv = k(i)
      pv = p(i)
      j = i - 1
      do while (j >= 1)
        if (k(j) <= kv) exit
        k(j + 1) = k(j)
        p(j + 1) = p(j)
        j = j - 1
      end do
      k(j + 1) = kv
      p(j + 1) = pv
    end do
  end subroutine insertion_kp

  !> Morton keys in the cube (lo, width), sorted: keys(t) is the key of particle perm(t).
  subroutine morton_sort(ndim, n, pos, lo, width, keys, perm)
    integer(i4), intent(in) :: ndim, n
    real(dp), intent(in) :: pos(ndim, n), lo(ndim), width
    integer(i8), intent(out) :: keys(n)
    integer(i4), intent(out) :: perm(n)
    call morton_keys(ndim, n, pos, lo, width, keys)
    call radix_sort_keys(n, ndim*morton_bits(ndim), keys, perm)
  end subroutine morton_sort

  !> Last index e in [a, b] with ishft(keys(e), -sh) == v (keys(a) has that prefix; sorted).
  pure integer(i4) function run_end(n, keys, a, b, sh, v) result(e)
    integer(i4), intent(in) :: n, a, b, sh
    integer(i8), intent(in) :: keys(n), v
    integer(i4) :: lo, hi, mid
    lo = a
    hi = b
    do while (lo < hi)              ! invariant: prefix(lo) == v; answer in [lo, hi]
      mid = lo + (hi - lo + 1)/2
      if (ishft(keys(mid), -sh) == v) then
        lo = mid
      else
        hi = mid - 1
      end if
    end do
    e = lo
  end function run_end

  !> Tight bounding boxes of the nodes from the tree-order positions (bottom-up pass).
  !> Gravity multipoles (mass, centre of mass, quadrupole) would be accumulated here likewise.
  pure subroutine tree_bottom_up(ndim, n, ncap, nnodes, spos, node_first, node_count, &
                                 node_child, node_next, node_bmin, node_bmax)
    integer(i4), intent(in) :: ndim, n, ncap, nnodes
    real(dp), intent(in) :: spos(n, ndim)
    integer(i4), intent(in) :: node_first(ncap), node_count(ncap), node_child(ncap), node_next(ncap)
    real(dp), intent(inout) :: node_bmin(ndim, ncap), node_bmax(ndim, ncap)
    integer(i4) :: p, c, a, b, d
    do p = nnodes, 1, -1
      if (node_child(p) == 0) then
        a = node_first(p)
        b = a + node_count(p) - 1
        do d = 1, ndim
          node_bmin(d, p) = minval(spos(a:b, d))
          node_bmax(d, p) = maxval(spos(a:b, d))
        end do
      else
        c = node_child(p)
        node_bmin(:, p) = node_bmin(:, c)
        node_bmax(:, p) = node_bmax(:, c)
        c = node_next(c)
        do while (c /= node_next(p))
          node_bmin(:, p) = min(node_bmin(:, p), node_bmin(:, c))
          node_bmax(:, p) = max(node_bmax(:, p), node_bmax(:, c))
          c = node_next(c)
        end do
      end if
    end do
  end subroutine tree_bottom_up

  !> The tree's node boxes for moved particles, its topology kept (the updates between
  !> rebuilds of sec. 3.4): the tree-order positions spos from pos (ndim, n) through perm,
  !> then the tight boxes bottom-up.  Every node still holds the same particles, so a walk that
  !> opens nodes by these boxes (and by multipoles computed from spos) keeps its criterion.
  pure subroutine tree_refit(ndim, n, ncap, nnodes, pos, perm, spos, node_first, node_count, &
                             node_child, node_next, node_bmin, node_bmax)
    integer(i4), intent(in) :: ndim, n, ncap, nnodes
    real(dp), intent(in) :: pos(ndim, n)
    integer(i4), intent(in) :: perm(n)
    real(dp), intent(inout) :: spos(n, ndim)
    integer(i4), intent(in) :: node_first(ncap), node_count(ncap), node_child(ncap), node_next(ncap)
    real(dp), intent(inout) :: node_bmin(ndim, ncap), node_bmax(ndim, ncap)
    integer(i4) :: t, d
    do d = 1, ndim
      do t = 1, n
        spos(t, d) = pos(d, perm(t))
      end do
    end do
    call tree_bottom_up(ndim, n, ncap, nnodes, spos, node_first, node_count, node_child, node_next, &
                        node_bmin, node_bmax)
  end subroutine tree_refit

  !> Largest radius srad (tree order) in each node (bottom-up pass).
  pure subroutine tree_rmax(n, ncap, nnodes, srad, node_first, node_count, node_child, &
                            node_next, node_rmax)
    integer(i4), intent(in) :: n, ncap, nnodes
    real(dp), intent(in) :: srad(n)
    integer(i4), intent(in) :: node_first(ncap), node_count(ncap), node_child(ncap), node_next(ncap)
    real(dp), intent(inout) :: node_rmax(*)
    integer(i4) :: p, c, a
    do p = nnodes, 1, -1
      if (node_child(p) == 0) then
        a = node_first(p)
        node_rmax(p) = maxval(srad(a:a + node_count(p) - 1))
      else
        c = node_child(p)
        node_rmax(p) = node_rmax(c)
        c = node_next(c)
        do while (c /= node_next(p))
          node_rmax(p) = max(node_rmax(p), node_rmax(c))
          c = node_next(c)
        end do
      end if
    end do
  end subroutine tree_rmax

  !> Build the tree of n particles in the cube (lo, width).  ierr = 1: more than ncap nodes
  !> needed (grow the node arrays and call again); ierr = 2: bad arguments.
  subroutine tree_build(ndim, n, pos, rad, lo, width, leafsize, ncap, keys, perm, spos, srad, &
                        node_first, node_count, node_child, node_next, node_bmin, node_bmax, &
                        node_rmax, nnodes, ierr)
    integer(i4), intent(in) :: ndim, n, leafsize, ncap
    real(dp), intent(in) :: pos(ndim, n), rad(n), lo(ndim), width
    integer(i8), intent(out) :: keys(n)
    integer(i4), intent(out) :: perm(n)
    real(dp), intent(out) :: spos(n, ndim), srad(n)
    integer(i4), intent(out) :: node_first(ncap), node_count(ncap), node_child(ncap), node_next(ncap)
    real(dp), intent(out) :: node_bmin(ndim, ncap), node_bmax(ndim, ncap), node_rmax(ncap)
    integer(i4), intent(out) :: nnodes, ierr
    integer(i4) :: st_first(STACK_SIZE), st_count(STACK_SIZE), st_depth(STACK_SIZE)
    integer(i4) :: run_a(8), run_b(8), chain(MAX_DEPTH)
    integer(i4) :: sp, p, f, c, lev, depth, last, hb, sh, nrun, a, e, t, d
    integer(i8) :: x

    nnodes = 0
    ierr = 0
    if (ndim < 1 .or. ndim > 3 .or. n < 0 .or. leafsize < 1 .or. .not. (width > 0.0_dp)) then
      ierr = 2
      return
    end if
    call morton_sort(ndim, n, pos, lo, width, keys, perm)
    do d = 1, ndim
      do t = 1, n
        spos(t, d) = pos(d, perm(t))
      end do
    end do
    do t = 1, n
      srad(t) = rad(perm(t))
    end do
    if (n == 0) return

    ! Depth-first preorder build with an explicit stack (children pushed in reverse order).
    ! chain(1:depth) is the path from the root to the last node made; when node p is made at
    ! depth lev, the subtrees of chain(lev:depth) are complete and p is their next node.
    sp = 1
    st_first(1) = 1
    st_count(1) = n
    st_depth(1) = 1
    depth = 0
    do while (sp > 0)
      f = st_first(sp)
      c = st_count(sp)
      lev = st_depth(sp)
      sp = sp - 1
      nnodes = nnodes + 1
      if (nnodes > ncap) then
        ierr = 1
        return
      end if
      p = nnodes
      do d = lev, depth
        node_next(chain(d)) = p
      end do
      chain(lev) = p
      depth = lev
      node_first(p) = f
      node_count(p) = c
      node_child(p) = 0
      if (c <= leafsize) cycle
      last = f + c - 1
      x = ieor(keys(f), keys(last))
      if (x == 0_i8) cycle                       ! coincident keys: an oversized leaf
      hb = 63 - leadz(x)                         ! highest differing bit (0-based)
      sh = (hb/ndim)*ndim                        ! the digit of the split level
      nrun = 0
      a = f
      do while (a <= last)
        e = run_end(n, keys, a, last, sh, ishft(keys(a), -sh))
        nrun = nrun + 1
        run_a(nrun) = a
        run_b(nrun) = e
        a = e + 1
      end do
      node_child(p) = p + 1
      do a = nrun, 1, -1
        sp = sp + 1
        st_first(sp) = run_a(a)
        st_count(sp) = run_b(a) - run_a(a) + 1
        st_depth(sp) = lev + 1
      end do
    end do
    do d = 1, depth                              ! the last path ends the walk
      node_next(chain(d)) = 0
    end do
    call tree_bottom_up(ndim, n, ncap, nnodes, spos, node_first, node_count, node_child, &
                        node_next, node_bmin, node_bmax)
    call tree_rmax(n, ncap, nnodes, srad, node_first, node_count, node_child, node_next, node_rmax)
  end subroutine tree_build

  !> Grow a real buffer to at least need elements (doubling), keeping its first keep.
  subroutine grow_dp(buf, need, keep)
    real(dp), allocatable, intent(inout) :: buf(:)
    integer(i8), intent(in) :: need, keep
    real(dp), allocatable :: tmp(:)
    allocate (tmp(max(need, 2_i8*size(buf, kind=i8))))
    tmp(1:keep) = buf(1:keep)
    call move_alloc(tmp, buf)
  end subroutine grow_dp

  !> Room for need entries in a compact structure-of-arrays candidate list: positions
  !> pos(:, d), labels tp (particle indices), squared radii r2.  Work storage of one call.
  subroutine cand_reserve(ndim, need, pos, tp, r2)
    integer(i4), intent(in) :: ndim, need
    real(dp), allocatable, intent(inout) :: pos(:, :), r2(:)
    integer(i4), allocatable, intent(inout) :: tp(:)
    integer(i4) :: m
    if (allocated(tp)) then
      if (size(tp) >= need) return
      m = max(need, 2*size(tp))
      deallocate (pos, tp, r2)
    else
      m = max(need, 1024)
    end if
    allocate (pos(m, ndim), tp(m), r2(m))
  end subroutine cand_reserve

  !> Stack-free walk: the leaves whose box lies closer than r to the box (gmin, gmax) (squared
  !> box-box distance < r**2); in symmetric mode node p uses max(r, rmax(p)).  cand must hold
  !> nnodes entries; the leaves come in tree order.
  pure subroutine walk_box(ndim, ncap, node_child, node_next, node_bmin, node_bmax, rmax, &
                           symmetric, gmin, gmax, r, cand, ncand)
    integer(i4), intent(in) :: ndim, ncap
    integer(i4), intent(in) :: node_child(ncap), node_next(ncap)
    real(dp), intent(in) :: node_bmin(ndim, ncap), node_bmax(ndim, ncap), rmax(*)
    logical, intent(in) :: symmetric
    real(dp), intent(in) :: gmin(ndim), gmax(ndim), r
    integer(i4), intent(inout) :: cand(*)
    integer(i4), intent(out) :: ncand
    integer(i4) :: p, d
    real(dp) :: d2, g, rr, r2
    ncand = 0
    r2 = r*r
    p = 1
    do while (p /= 0)
      d2 = 0.0_dp
      do d = 1, ndim
        g = max(0.0_dp, node_bmin(d, p) - gmax(d), gmin(d) - node_bmax(d, p))
        d2 = d2 + g*g
      end do
      rr = r2
      if (symmetric) rr = max(r, rmax(p))**2
      if (d2 < rr) then
        if (node_child(p) == 0) then
          ncand = ncand + 1
          cand(ncand) = p
          p = node_next(p)
        else
          p = node_child(p)
        end if
      else
        p = node_next(p)
      end if
    end do
  end subroutine walk_box

  !> Squared distances bd2(1:m) from the box (gmin, gmax) to the points p(a:a+m-1, :) (0
  !> inside), accumulated over d = 1..ndim.
  pure subroutine box_point_d2(ndim, ld, p, a, m, gmin, gmax, bd2)
    integer(i4), intent(in) :: ndim, ld, a, m
    real(dp), intent(in) :: p(ld, ndim), gmin(ndim), gmax(ndim)
    real(dp), intent(out) :: bd2(*)
    integer(i4) :: c, j
    select case (ndim)
    case (1)
      do c = 1, m
        j = a + c - 1
        bd2(c) = max(0.0_dp, gmin(1) - p(j, 1), p(j, 1) - gmax(1))**2
      end do
    case (2)
      do c = 1, m
        j = a + c - 1
        bd2(c) = max(0.0_dp, gmin(1) - p(j, 1), p(j, 1) - gmax(1))**2 &
                 + max(0.0_dp, gmin(2) - p(j, 2), p(j, 2) - gmax(2))**2
      end do
    case default
      do c = 1, m
        j = a + c - 1
        bd2(c) = max(0.0_dp, gmin(1) - p(j, 1), p(j, 1) - gmax(1))**2 &
                 + max(0.0_dp, gmin(2) - p(j, 2), p(j, 2) - gmax(2))**2 &
                 + max(0.0_dp, gmin(3) - p(j, 3), p(j, 3) - gmax(3))**2
      end do
    end select
  end subroutine box_point_d2

  !> Append to (dpos, dtp, dr2)(nd+1:) the points (p, tp, pr2)(a:a+m-1) with keep(c) < 0,
  !> branch-free (each point is written, the count advances only when kept; room for m + 1).
  pure subroutine compact(ndim, ldp, p, tp, pr2, a, m, keep, ldd, dpos, dtp, dr2, nd)
    integer(i4), intent(in) :: ndim, ldp, a, m, ldd
    real(dp), intent(in) :: p(ldp, ndim), pr2(ldp), keep(*)
    integer(i4), intent(in) :: tp(ldp)
    real(dp), intent(inout) :: dpos(ldd, ndim), dr2(ldd)
    integer(i4), intent(inout) :: dtp(ldd), nd
    integer(i4) :: c, j
    select case (ndim)
    case (1)
      do c = 1, m
        j = a + c - 1
        dpos(nd + 1, 1) = p(j, 1)
        dtp(nd + 1) = tp(j)
        dr2(nd + 1) = pr2(j)
        nd = nd + merge(1, 0, keep(c) < 0.0_dp)
      end do
    case (2)
      do c = 1, m
        j = a + c - 1
        dpos(nd + 1, 1) = p(j, 1)
        dpos(nd + 1, 2) = p(j, 2)
        dtp(nd + 1) = tp(j)
        dr2(nd + 1) = pr2(j)
        nd = nd + merge(1, 0, keep(c) < 0.0_dp)
      end do
    case default
      do c = 1, m
        j = a + c - 1
        dpos(nd + 1, 1) = p(j, 1)
        dpos(nd + 1, 2) = p(j, 2)
        dpos(nd + 1, 3) = p(j, 3)
        dtp(nd + 1) = tp(j)
        dr2(nd + 1) = pr2(j)
        nd = nd + merge(1, 0, keep(c) < 0.0_dp)
      end do
    end select
  end subroutine compact

  !> Candidates of a query box: the particles of the leaves cand(1:ncand) whose squared
  !> distance to the box (gmin, gmax) is < rg**2 (gather) or < max(rg**2, sr2_j) (symmetric),
  !> copied to the compact list (cpos, ctp, cr2)(1:nc) with the label lab(t) of each (its
  !> particle index perm(t)).  The box faces are query coordinates, so by monotone rounding
  !> no pair that the exact per-query test accepts is dropped.
  subroutine gather_candidates(ndim, n, ncap, spos, sr2, lab, node_first, node_count, cand, &
                               ncand, symmetric, gmin, gmax, rg, cpos, ctp, cr2, nc)
    integer(i4), intent(in) :: ndim, n, ncap, ncand
    real(dp), intent(in) :: spos(n, ndim), sr2(n), gmin(ndim), gmax(ndim), rg
    integer(i4), intent(in) :: lab(n), node_first(ncap), node_count(ncap), cand(*)
    logical, intent(in) :: symmetric
    real(dp), allocatable, intent(inout) :: cpos(:, :), cr2(:)
    integer(i4), allocatable, intent(inout) :: ctp(:)
    integer(i4), intent(out) :: nc
    integer(i4) :: ic, pa, pb, need, s, m, c
    real(dp) :: bd2(CHUNK), r2
    need = 0
    do ic = 1, ncand
      need = need + node_count(cand(ic))
    end do
    call cand_reserve(ndim, need + 1, cpos, ctp, cr2)
    nc = 0
    r2 = rg*rg
    ic = 1
    do while (ic <= ncand)                   ! runs of consecutive leaves are one range
      pa = node_first(cand(ic))
      pb = pa + node_count(cand(ic)) - 1
      ic = ic + 1
      do while (ic <= ncand)
        if (node_first(cand(ic)) /= pb + 1) exit
        pb = pb + node_count(cand(ic))
        ic = ic + 1
      end do
      do s = pa, pb, CHUNK
        m = min(CHUNK, pb - s + 1)
        call box_point_d2(ndim, n, spos, s, m, gmin, gmax, bd2)
        if (symmetric) then
          do c = 1, m
            bd2(c) = bd2(c) - max(r2, sr2(s + c - 1))
          end do
        else
          do c = 1, m
            bd2(c) = bd2(c) - r2
          end do
        end if
        call compact(ndim, n, spos, lab, sr2, s, m, bd2, size(ctp), cpos, ctp, cr2, nc)
      end do
    end do
  end subroutine gather_candidates

  !> The same test against a smaller box, from the compact list (cpos, ctp, cr2)(1:nc) to the
  !> compact list (dpos, dtp, dr2)(1:nd); bd2 is work space of size >= nc.
  subroutine filter_candidates(ndim, nc, cpos, ctp, cr2, symmetric, gmin, gmax, rg, bd2, &
                               dpos, dtp, dr2, nd)
    integer(i4), intent(in) :: ndim, nc
    real(dp), intent(in) :: cpos(:, :), cr2(:), gmin(ndim), gmax(ndim), rg
    integer(i4), intent(in) :: ctp(:)
    logical, intent(in) :: symmetric
    real(dp), allocatable, intent(inout) :: bd2(:), dpos(:, :), dr2(:)
    integer(i4), allocatable, intent(inout) :: dtp(:)
    integer(i4), intent(out) :: nd
    integer(i4) :: c
    real(dp) :: r2
    call cand_reserve(ndim, nc + 1, dpos, dtp, dr2)
    if (size(bd2) < nc) then
      deallocate (bd2)
      allocate (bd2(size(dtp)))
    end if
    r2 = rg*rg
    call box_point_d2(ndim, size(ctp), cpos, 1, nc, gmin, gmax, bd2)
    if (symmetric) then
      do c = 1, nc
        bd2(c) = bd2(c) - max(r2, cr2(c))
      end do
    else
      do c = 1, nc
        bd2(c) = bd2(c) - r2
      end do
    end if
    nd = 0
    call compact(ndim, size(ctp), cpos, ctp, cr2, 1, nc, bd2, size(dtp), dpos, dtp, dr2, nd)
  end subroutine filter_candidates

  !> Append to buf(nb+1:) the labels ctp(c), c = 1..nc, with d2 < r2 (gather) or
  !> d2 < max(r2, cr2(c)) (symmetric), d2 = sum_d (cpos(c, d) - x(d))**2.  Branch-free:
  !> every entry is stored and the count advances only for a hit (room for nb + nc + 1).
  pure subroutine scan_candidates(ndim, ld, nc, cpos, ctp, cr2, symmetric, x, r2, buf, nb)
    integer(i4), intent(in) :: ndim, ld, nc
    real(dp), intent(in) :: cpos(ld, ndim), cr2(ld), x(ndim), r2
    integer(i4), intent(in) :: ctp(ld)
    logical, intent(in) :: symmetric
    integer(i4), intent(inout) :: buf(*)
    integer(i8), intent(inout) :: nb
    real(dp) :: d2
    integer(i4) :: c
    if (symmetric) then
      select case (ndim)
      case (1)
        do c = 1, nc
          d2 = (cpos(c, 1) - x(1))**2
          buf(nb + 1) = ctp(c)
          nb = nb + merge(1_i8, 0_i8, d2 < max(r2, cr2(c)))
        end do
      case (2)
        do c = 1, nc
          d2 = (cpos(c, 1) - x(1))**2 + (cpos(c, 2) - x(2))**2
          buf(nb + 1) = ctp(c)
          nb = nb + merge(1_i8, 0_i8, d2 < max(r2, cr2(c)))
        end do
      case default
        do c = 1, nc
          d2 = ((cpos(c, 1) - x(1))**2 + (cpos(c, 2) - x(2))**2) + (cpos(c, 3) - x(3))**2
          buf(nb + 1) = ctp(c)
          nb = nb + merge(1_i8, 0_i8, d2 < max(r2, cr2(c)))
        end do
      end select
    else
      select case (ndim)
      case (1)
        do c = 1, nc
          d2 = (cpos(c, 1) - x(1))**2
          buf(nb + 1) = ctp(c)
          nb = nb + merge(1_i8, 0_i8, d2 < r2)
        end do
      case (2)
        do c = 1, nc
          d2 = (cpos(c, 1) - x(1))**2 + (cpos(c, 2) - x(2))**2
          buf(nb + 1) = ctp(c)
          nb = nb + merge(1_i8, 0_i8, d2 < r2)
        end do
      case default
        do c = 1, nc
          d2 = ((cpos(c, 1) - x(1))**2 + (cpos(c, 2) - x(2))**2) + (cpos(c, 3) - x(3))**2
          buf(nb + 1) = ctp(c)
          nb = nb + merge(1_i8, 0_i8, d2 < r2)
        end do
      end select
    end if
  end subroutine scan_candidates

  !> Append to dbuf(nb+1:) the squared distances d2 < r2 from x to the candidates, except the
  !> one labelled tself (the query itself; branch-free; room for nb + nc + 1).
  pure subroutine scan_d2(ndim, ld, nc, cpos, ctp, x, r2, tself, dbuf, nb)
    integer(i4), intent(in) :: ndim, ld, nc, tself
    real(dp), intent(in) :: cpos(ld, ndim), x(ndim), r2
    integer(i4), intent(in) :: ctp(ld)
    real(dp), intent(inout) :: dbuf(*)
    integer(i8), intent(inout) :: nb
    real(dp) :: d2
    integer(i4) :: c
    select case (ndim)
    case (1)
      do c = 1, nc
        d2 = (cpos(c, 1) - x(1))**2
        dbuf(nb + 1) = d2
        nb = nb + merge(1_i8, 0_i8, d2 < r2 .and. ctp(c) /= tself)
      end do
    case (2)
      do c = 1, nc
        d2 = (cpos(c, 1) - x(1))**2 + (cpos(c, 2) - x(2))**2
        dbuf(nb + 1) = d2
        nb = nb + merge(1_i8, 0_i8, d2 < r2 .and. ctp(c) /= tself)
      end do
    case default
      do c = 1, nc
        d2 = ((cpos(c, 1) - x(1))**2 + (cpos(c, 2) - x(2))**2) + (cpos(c, 3) - x(3))**2
        dbuf(nb + 1) = d2
        nb = nb + merge(1_i8, 0_i8, d2 < r2 .and. ctp(c) /= tself)
      end do
    end select
  end subroutine scan_d2

  !> Sort the compact candidate list (cpos, ctp, cr2)(1:nc) by ascending label ctp (distinct
  !> particle indices in 1..n), so that every row scanned from it comes out ascending.  Already
  !> sorted (particles kept in curve order, small groups): one pass.  Otherwise a stable LSD
  !> radix sort of (label, slot) with 11-bit digits, ceil(log2(n+1)/11) passes, and one gather
  !> of the payload; the work arrays (key2, slot, slot2, wpos, wr2) follow the list's size
  !> (the payload arrays are swapped with wpos, wr2, whose shape must match).
  subroutine sort_candidates(ndim, n, nc, cpos, ctp, cr2, key2, slot, slot2, wpos, wr2)
    integer(i4), intent(in) :: ndim, n, nc
    real(dp), allocatable, intent(inout) :: cpos(:, :), cr2(:), wpos(:, :), wr2(:)
    integer(i4), allocatable, intent(inout) :: ctp(:), key2(:), slot(:), slot2(:)
    integer(i4), parameter :: RB = 11, NBK = 2**RB
    integer(i4) :: cnt(0:NBK - 1), c, ndesc, sh, nbits, s, dg, o, d, m, len
    logical :: in2
    ndesc = 0
    do c = 1, nc - 1
      ndesc = ndesc + merge(1, 0, ctp(c) > ctp(c + 1))
    end do
    if (ndesc == 0) return
    m = size(ctp)                              ! the payload work has the list's shape
    if (allocated(slot)) then
      if (size(slot) /= m) deallocate (key2, slot, slot2, wpos, wr2)
    end if
    if (.not. allocated(slot)) allocate (key2(m), slot(m), slot2(m), wpos(m, ndim), wr2(m))
    do c = 1, nc
      slot(c) = c
    end do
    nbits = bit_size(n) - leadz(n)
    in2 = .false.                              ! (keys, slots) in (ctp, slot) or (key2, slot2)
    do sh = 0, nbits - 1, RB
      len = min(RB, bit_size(n) - sh)
      cnt = 0
      if (in2) then
        do c = 1, nc
          dg = ibits(key2(c), sh, len)
          cnt(dg) = cnt(dg) + 1
        end do
      else
        do c = 1, nc
          dg = ibits(ctp(c), sh, len)
          cnt(dg) = cnt(dg) + 1
        end do
      end if
      s = 0
      do dg = 0, NBK - 1
        o = cnt(dg)
        cnt(dg) = s
        s = s + o
      end do
      if (in2) then
        do c = 1, nc
          dg = ibits(key2(c), sh, len)
          o = cnt(dg) + 1
          cnt(dg) = o
          ctp(o) = key2(c)
          slot(o) = slot2(c)
        end do
      else
        do c = 1, nc
          dg = ibits(ctp(c), sh, len)
          o = cnt(dg) + 1
          cnt(dg) = o
          key2(o) = ctp(c)
          slot2(o) = slot(c)
        end do
      end if
      in2 = .not. in2
    end do
    if (in2) then
      ctp(1:nc) = key2(1:nc)
      slot(1:nc) = slot2(1:nc)
    end if
    do d = 1, ndim
      do c = 1, nc
        wpos(c, d) = cpos(slot(c), d)
      end do
    end do
    do c = 1, nc
      wr2(c) = cr2(slot(c))
    end do
    call swap_dp2(cpos, wpos)
    call swap_dp1(cr2, wr2)
  end subroutine sort_candidates

  subroutine swap_dp2(a, b)
    real(dp), allocatable, intent(inout) :: a(:, :), b(:, :)
    real(dp), allocatable :: t(:, :)
    call move_alloc(a, t)
    call move_alloc(b, a)
    call move_alloc(t, b)
  end subroutine swap_dp2

  subroutine swap_dp1(a, b)
    real(dp), allocatable, intent(inout) :: a(:), b(:)
    real(dp), allocatable :: t(:)
    call move_alloc(a, t)
    call move_alloc(b, a)
    call move_alloc(t, b)
  end subroutine swap_dp1

  !> Box (gmin, gmax) and largest radius rg of the active queries (perm(t) <= nquery and
  !> qrad(t) >= 0) among the tree positions a..b; rg = -1 if there is none.
  pure subroutine query_box(ndim, n, nquery, perm, spos, qrad, a, b, gmin, gmax, rg)
    integer(i4), intent(in) :: ndim, n, nquery, a, b
    integer(i4), intent(in) :: perm(n)
    real(dp), intent(in) :: spos(n, ndim), qrad(n)
    real(dp), intent(out) :: gmin(ndim), gmax(ndim), rg
    integer(i4) :: t, d
    rg = -1.0_dp
    gmin = huge(1.0_dp)
    gmax = -huge(1.0_dp)
    do t = a, b
      if (perm(t) > nquery .or. qrad(t) < 0.0_dp) cycle
      rg = max(rg, qrad(t))
      do d = 1, ndim
        gmin(d) = min(gmin(d), spos(t, d))
        gmax(d) = max(gmax(d), spos(t, d))
      end do
    end do
  end subroutine query_box

  !> Next group (or sub-group) of the stack-free walk from p within the subtree ending at
  !> pend: the first node with at most nmax particles, or a leaf.  On return p is that node
  !> (0 or pend: none left) and pnext the node after its subtree.
  pure subroutine next_group(ncap, node_count, node_child, node_next, nmax, pend, p, pnext)
    integer(i4), intent(in) :: ncap, nmax, pend
    integer(i4), intent(in) :: node_count(ncap), node_child(ncap), node_next(ncap)
    integer(i4), intent(inout) :: p
    integer(i4), intent(out) :: pnext
    pnext = 0
    do while (p /= pend)
      if (node_count(p) <= nmax .or. node_child(p) == 0) then
        pnext = node_next(p)
        return
      end if
      p = node_child(p)
    end do
  end subroutine next_group

  !> Neighbour lists (CSR, 0-based, rows in storage order 1..nquery, each row ascending in
  !> rank(j); rank a permutation of 1..n, the identity for rows ascending in j).
  !> rad(1:n) are the radii of this search: they may differ from those at build (rmax is
  !> recomputed locally in symmetric mode; the tree is not modified).  work(nwork) is the
  !> row buffer (rows in tree order), indices(nidx) the result.  ierr = 1: too short, the
  !> lists need nneeded entries and the row buffer nwork_needed (offsets and indices are then
  !> undefined: call again with nidx >= nneeded, nwork >= nwork_needed); ierr = 2: bad
  !> arguments (or a negative/NaN radius).
  !> Queries go by groups (nodes of <= NGROUP particles: one tree walk and one candidate list
  !> each) and sub-groups (nodes of <= NSUB particles or leaves: a filtered candidate list).
  subroutine tree_neighbours(ndim, n, ncap, nnodes, nquery, mode, rad, rank, perm, spos, &
                             node_first, node_count, node_child, node_next, node_bmin, &
                             node_bmax, nidx, offsets, indices, nwork, work, nneeded, &
                             nwork_needed, ierr)
    integer(i4), intent(in) :: ndim, n, ncap, nnodes, nquery, mode
    real(dp), intent(in) :: rad(n)
    integer(i4), intent(in) :: rank(n), perm(n)
    real(dp), intent(in) :: spos(n, ndim)
    integer(i4), intent(in) :: node_first(ncap), node_count(ncap), node_child(ncap), node_next(ncap)
    real(dp), intent(in) :: node_bmin(ndim, ncap), node_bmax(ndim, ncap)
    integer(i8), intent(in) :: nidx, nwork
    integer(i8), intent(out) :: offsets(nquery + 1)
    integer(i4), intent(out) :: indices(nidx)
    integer(i4), intent(inout) :: work(nwork)
    integer(i8), intent(out) :: nneeded, nwork_needed
    integer(i4), intent(out) :: ierr
    real(dp), allocatable :: qrad(:), qr2(:), rmax(:), cpos(:, :), cr2(:), dpos(:, :), dr2(:), bd2(:)
    integer(i4), allocatable :: cand(:), tcnt(:), ctp(:), dtp(:), scratch(:)
    integer(i4), allocatable :: key2(:), slot(:), slot2(:), tlab(:), byrank(:)
    real(dp), allocatable :: wpos(:, :), wr2(:)
    integer(i8), allocatable :: tstart(:)
    logical :: symmetric, overflow
    integer(i4) :: gp, gnext, sg, snext, t, a, b, i, ncand, nc, nd
    integer(i8) :: nb, k, o, m0
    real(dp) :: gmin(ndim), gmax(ndim), smin(ndim), smax(ndim), xq(ndim), rg, rs

    ierr = 0
    nneeded = 0
    nwork_needed = 0
    offsets(1) = 0
    if (ndim < 1 .or. ndim > 3 .or. nquery < 0 .or. nquery > n .or. nnodes < 1 .or. &
        nnodes > ncap .or. (mode /= MODE_GATHER .and. mode /= MODE_SYMMETRIC)) then
      ierr = 2
      if (nquery == 0 .and. nnodes == 0 .and. n == 0) ierr = 0
      return
    end if
    if (nquery == 0) return
    symmetric = (mode == MODE_SYMMETRIC)

    ! radii of this search in tree order; node rmax for the symmetric test
    allocate (qrad(n), qr2(n), rmax(nnodes))
    do t = 1, n
      qrad(t) = rad(perm(t))
      qr2(t) = qrad(t)**2
    end do
    if (.not. all(qrad >= 0.0_dp)) then          ! negative or NaN radius
      ierr = 2
      return
    end if
    ! row-order labels in tree order, and the particle of each label
    allocate (tlab(n), byrank(n))
    byrank = 0
    do t = 1, n
      i = rank(perm(t))
      if (i < 1 .or. i > n) then
        ierr = 2
        return
      end if
      tlab(t) = i
      byrank(i) = perm(t)
    end do
    if (any(byrank == 0)) then                   ! rank is not a permutation of 1..n
      ierr = 2
      return
    end if
    if (symmetric) then
      call tree_rmax(n, ncap, nnodes, qrad, node_first, node_count, node_child, node_next, rmax)
    else
      rmax = 0.0_dp
    end if

    allocate (cand(nnodes), tcnt(nquery), tstart(nquery), bd2(1024), scratch(0))
    overflow = .false.
    nb = 0
    gp = 1
    do
      call next_group(ncap, node_count, node_child, node_next, NGROUP, 0, gp, gnext)
      if (gp == 0) exit
      call query_box(ndim, n, nquery, perm, spos, qrad, node_first(gp), &
                     node_first(gp) + node_count(gp) - 1, gmin, gmax, rg)
      if (rg >= 0.0_dp) then
        call walk_box(ndim, ncap, node_child, node_next, node_bmin, node_bmax, rmax, symmetric, &
                      gmin, gmax, rg, cand, ncand)
        call gather_candidates(ndim, n, ncap, spos, qr2, tlab, node_first, node_count, cand, &
                               ncand, symmetric, gmin, gmax, rg, cpos, ctp, cr2, nc)
        call sort_candidates(ndim, n, nc, cpos, ctp, cr2, key2, slot, slot2, wpos, wr2)
        sg = gp
        do
          call next_group(ncap, node_count, node_child, node_next, NSUB, gnext, sg, snext)
          if (sg == gnext) exit
          a = node_first(sg)
          b = a + node_count(sg) - 1
          call query_box(ndim, n, nquery, perm, spos, qrad, a, b, smin, smax, rs)
          if (rs >= 0.0_dp) then
            call filter_candidates(ndim, nc, cpos, ctp, cr2, symmetric, smin, smax, rs, bd2, &
                                   dpos, dtp, dr2, nd)
            do t = a, b
              i = perm(t)
              if (i > nquery) cycle
              tstart(i) = nb
              xq = spos(t, :)
              nwork_needed = max(nwork_needed, nb + nd + 1)
              if (nb + nd + 1 <= nwork) then
                call scan_candidates(ndim, size(dtp), nd, dpos, dtp, dr2, symmetric, xq, &
                                     qr2(t), work, nb)
              else                              ! work too short: count only
                overflow = .true.
                if (size(scratch) < nd + 1) then
                  deallocate (scratch)
                  allocate (scratch(size(dtp)))
                end if
                m0 = 0
                call scan_candidates(ndim, size(dtp), nd, dpos, dtp, dr2, symmetric, xq, &
                                     qr2(t), scratch, m0)
                nb = nb + m0
              end if
              tcnt(i) = int(nb - tstart(i), i4)
            end do
          end if
          sg = snext
        end do
      end if
      gp = gnext
    end do

    nneeded = nb
    if (overflow .or. nb > nidx) then
      ierr = 1
      return
    end if
    do i = 1, nquery
      offsets(i + 1) = offsets(i) + tcnt(i)
    end do
    do i = 1, nquery                             ! rows in rank order already: copy, 0-based
      o = offsets(i)
      do k = 1, tcnt(i)
        indices(o + k) = byrank(work(tstart(i) + k)) - 1
      end do
    end do
  end subroutine tree_neighbours

  !> k-th smallest s of v(1:m) (1 <= k <= m); v is reordered so that v(1:k) are the k
  !> smallest.  Quickselect with a median-of-three pivot and branch-free three-way partition
  !> passes (< pivot | == pivot | > pivot) through the work array w(m), so ties (lattices)
  !> cost no more than distinct values.
  pure subroutine select_kth(m, v, k, w, s)
    integer(i8), intent(in) :: m, k
    real(dp), intent(inout) :: v(m), w(m)
    real(dp), intent(out) :: s
    integer(i8) :: l, r, i, lo, hi
    real(dp) :: piv, x, a, b, c
    l = 1
    r = m
    do
      if (l >= r) then
        s = v(k)
        return
      end if
      a = v(l)
      b = v(l + (r - l)/2)
      c = v(r)
      piv = max(min(a, b), min(max(a, b), c))
      lo = l - 1                               ! w(l:lo) < piv, w(hi:r) >= piv
      hi = r + 1
      do i = l, r
        x = v(i)
        w(lo + 1) = x
        w(hi - 1) = x
        lo = lo + merge(1_i8, 0_i8, x < piv)
        hi = hi - merge(0_i8, 1_i8, x < piv)
      end do
      v(l:r) = w(l:r)
      if (k <= lo) then
        r = lo
        cycle
      end if
      l = lo + 1                               ! now split v(l:r) >= piv into == and >
      lo = l - 1
      hi = r + 1
      do i = l, r
        x = v(i)
        w(lo + 1) = x
        w(hi - 1) = x
        lo = lo + merge(1_i8, 0_i8, x <= piv)
        hi = hi - merge(0_i8, 1_i8, x <= piv)
      end do
      v(l:r) = w(l:r)
      if (k <= lo) then
        s = piv
        return
      end if
      l = lo + 1
    end do
  end subroutine select_kth

  !> Distances dk, dk1 of query i (1..nquery) to its k-th and (k+1)-th nearest other particle.
  !> rguess(i) > 0 is the first search radius (<= 0: a mean-density estimate).  Passes over
  !> the tree with the group/sub-group candidate lists of tree_neighbours: a query with at
  !> least k+1 others strictly inside its radius is finished by a selection; the others grow
  !> their radius by max(2**(1/ndim), ((k+1)/found)**(1/ndim)) for the next pass.
  !> ierr = 2: bad arguments (k < 1 or k + 1 > n - 1, ...).
  subroutine tree_kth_distances(ndim, n, ncap, nnodes, nquery, k, rguess, perm, spos, &
                                node_first, node_count, node_child, node_next, node_bmin, &
                                node_bmax, dk, dk1, ierr)
    integer(i4), intent(in) :: ndim, n, ncap, nnodes, nquery, k
    real(dp), intent(in) :: rguess(nquery)
    integer(i4), intent(in) :: perm(n)
    real(dp), intent(in) :: spos(n, ndim)
    integer(i4), intent(in) :: node_first(ncap), node_count(ncap), node_child(ncap), node_next(ncap)
    real(dp), intent(in) :: node_bmin(ndim, ncap), node_bmax(ndim, ncap)
    real(dp), intent(out) :: dk(nquery), dk1(nquery)
    integer(i4), intent(out) :: ierr
    real(dp), allocatable :: qrad(:), zr2(:), dbuf(:), wbuf(:), cpos(:, :), cr2(:), dpos(:, :), dr2(:), bd2(:)
    integer(i4), allocatable :: cand(:), ctp(:), dtp(:)
    integer(i4) :: gp, gnext, sg, snext, t, a, b, i, ncand, nc, nd, d, nactive
    integer(i8) :: nb, kk
    real(dp) :: gmin(ndim), gmax(ndim), smin(ndim), smax(ndim), xq(ndim), rg, rs, r, rdef, vol
    real(dp) :: grow, rsel
    real(dp) :: rmax_dummy(1)

    ierr = 0
    if (ndim < 1 .or. ndim > 3 .or. nquery < 0 .or. nquery > n .or. k < 1 .or. &
        k + 1 > n - 1 .or. nnodes < 1 .or. nnodes > ncap) then
      ierr = 2
      return
    end if
    ! default guess: the radius holding ~k+1 particles at the mean density of the root box
    vol = 1.0_dp
    do d = 1, ndim
      vol = vol*max(node_bmax(d, 1) - node_bmin(d, 1), tiny(1.0_dp))
    end do
    rdef = 0.5_dp*(vol*real(k + 1, dp)/real(n, dp))**(1.0_dp/ndim)
    if (.not. (rdef > 0.0_dp)) rdef = 1.0_dp
    grow = 2.0_dp**(1.0_dp/ndim)
    kk = k
    rmax_dummy = 0.0_dp
    ! qrad(t): current radius of an unfinished query, -1 otherwise (finished or not a query)
    allocate (qrad(n), zr2(n), cand(nnodes), dbuf(1024), wbuf(1024), bd2(1024))
    nactive = 0
    do t = 1, n
      i = perm(t)
      qrad(t) = -1.0_dp
      if (i <= nquery) then
        qrad(t) = rguess(i)
        if (.not. (qrad(t) > 0.0_dp)) qrad(t) = rdef
        nactive = nactive + 1
      end if
    end do
    zr2 = 0.0_dp
    do while (nactive > 0)
      gp = 1
      do
        call next_group(ncap, node_count, node_child, node_next, NGROUP, 0, gp, gnext)
        if (gp == 0) exit
        call query_box(ndim, n, nquery, perm, spos, qrad, node_first(gp), &
                       node_first(gp) + node_count(gp) - 1, gmin, gmax, rg)
        if (rg >= 0.0_dp) then
          call walk_box(ndim, ncap, node_child, node_next, node_bmin, node_bmax, rmax_dummy, &
                        .false., gmin, gmax, rg, cand, ncand)
          call gather_candidates(ndim, n, ncap, spos, zr2, perm, node_first, node_count, cand, &
                                 ncand, .false., gmin, gmax, rg, cpos, ctp, cr2, nc)
          sg = gp
          do
            call next_group(ncap, node_count, node_child, node_next, NSUB, gnext, sg, snext)
            if (sg == gnext) exit
            a = node_first(sg)
            b = a + node_count(sg) - 1
            call query_box(ndim, n, nquery, perm, spos, qrad, a, b, smin, smax, rs)
            if (rs >= 0.0_dp) then
              call filter_candidates(ndim, nc, cpos, ctp, cr2, .false., smin, smax, rs, bd2, &
                                     dpos, dtp, dr2, nd)
              if (nd + 1 > size(dbuf)) then
                call grow_dp(dbuf, int(nd + 1, i8), 0_i8)
                deallocate (wbuf)
                allocate (wbuf(size(dbuf)))
              end if
              do t = a, b
                r = qrad(t)
                if (r < 0.0_dp) cycle
                nb = 0
                xq = spos(t, :)
                call scan_d2(ndim, size(dtp), nd, dpos, dtp, xq, r*r, perm(t), dbuf, nb)
                if (nb >= kk + 1) then
                  i = perm(t)
                  call select_kth(nb, dbuf(1:nb), kk + 1, wbuf(1:nb), rsel)
                  dk1(i) = sqrt(rsel)
                  dk(i) = sqrt(maxval(dbuf(1:kk)))
                  qrad(t) = -1.0_dp
                  nactive = nactive - 1
                else                            ! too few: a larger radius next pass
                  qrad(t) = r*max(grow, (real(k + 1, dp)/real(max(nb, 1_i8), dp))**(1.0_dp/ndim))
                end if
              end do
            end if
            sg = snext
          end do
        end if
        gp = gnext
      end do
    end do
  end subroutine tree_kth_distances

  !> Smoothing lengths from CSR neighbour rows (gpmtree.neighbours.smoothing_from_lists): for
  !> each listed row i = rows(q) (0-based local index) the squared distances to its entries
  !> j /= i, d2 = ((x_j(1) - x_i(1))**2 + (x_j(2) - x_i(2))**2) + (x_j(3) - x_i(3))**2 (the
  !> tree's expression and order), the k-th and (k+1)-th smallest by selection, dk and dk1 their
  !> roots, and h(q) by the rule of smoothing_for_count: dk (1 + 1e-6) where dk1 - dk <= 1e-9 dk
  !> (a tied shell, enclosed whole), else (dk + dk1)/2; cnt(q) the entries with d2 < h**2.
  !> A row with fewer than k + 1 others gets dk1 = huge (the caller refuses it).
  subroutine rows_kth_smoothing(ndim, ntot, nloc, nq, k, rows, pos, offsets, indices, dk1, h, cnt)
    integer(i4), intent(in) :: ndim, ntot, nloc, nq, k
    integer(i4), intent(in) :: rows(nq)
    real(dp), intent(in) :: pos(ndim, ntot)
    integer(i8), intent(in) :: offsets(nloc + 1)
    integer(i4), intent(in) :: indices(*)
    real(dp), intent(out) :: dk1(nq), h(nq)
    integer(i4), intent(out) :: cnt(nq)
    real(dp), allocatable :: v(:), w(:)
    real(dp) :: x(3), d2, dk, rsel, hh
    integer(i8) :: e, nb, m
    integer(i4) :: q, i, j
    m = 0
    do q = 1, nq
      i = rows(q) + 1
      m = max(m, offsets(i + 1) - offsets(i))
    end do
    allocate (v(max(m, 1_i8)), w(max(m, 1_i8)))
    do q = 1, nq
      i = rows(q) + 1
      x = 0.0_dp
      x(1:ndim) = pos(:, i)
      nb = 0
      do e = offsets(i) + 1, offsets(i + 1)
        j = indices(e) + 1
        if (j == i) cycle
        select case (ndim)
        case (1)
          d2 = (pos(1, j) - x(1))**2
        case (2)
          d2 = (pos(1, j) - x(1))**2 + (pos(2, j) - x(2))**2
        case default
          d2 = ((pos(1, j) - x(1))**2 + (pos(2, j) - x(2))**2) + (pos(3, j) - x(3))**2
        end select
        nb = nb + 1
        v(nb) = d2
      end do
      if (nb < k + 1) then
        dk1(q) = huge(1.0_dp)
        h(q) = huge(1.0_dp)
        cnt(q) = 0
        cycle
      end if
      call select_kth(nb, v(1:nb), int(k + 1, i8), w(1:nb), rsel)
      dk1(q) = sqrt(rsel)
      dk = sqrt(maxval(v(1:k)))
      if (dk1(q) - dk <= 1.0e-9_dp*dk) then
        hh = dk*(1.0_dp + 1.0e-6_dp)
      else
        hh = 0.5_dp*(dk + dk1(q))
      end if
      h(q) = hh
      cnt(q) = int(count(v(1:nb) < hh*hh), i4)
    end do
  end subroutine rows_kth_smoothing

  !> For each local particle i, the smallest value v(j) over the entries j of its CSR row that
  !> lie within h_i (|x_j - x_i| < h_i, or j = i): the neighbours proper of a list with a skin,
  !> so the result does not depend on the skin or on the order of the row (the time-step
  !> limiter's shortest neighbouring step).  vmin(i) = v(i) when no other entry is inside.
  !> pair = 1: within max(h_i, h_j) instead (the pairs of a symmetric list proper).
  subroutine rows_min_within(ndim, ntot, nloc, pos, h, v, offsets, indices, vmin, pair)
    integer(i4), intent(in) :: ndim, ntot, nloc, pair
    real(dp), intent(in) :: pos(ndim, ntot), h(ntot)
    integer(i8), intent(in) :: v(ntot)
    integer(i8), intent(in) :: offsets(nloc + 1)
    integer(i4), intent(in) :: indices(*)
    integer(i8), intent(out) :: vmin(nloc)
    integer(i8) :: e, m
    integer(i4) :: i, j
    real(dp) :: d2, h2
    do i = 1, nloc
      m = v(i)
      h2 = h(i)*h(i)
      do e = offsets(i) + 1, offsets(i + 1)
        j = indices(e) + 1
        if (v(j) >= m) cycle
        d2 = sum((pos(:, j) - pos(:, i))**2)
        if (d2 < h2 .or. (pair == 1 .and. d2 < h(j)*h(j))) m = v(j)
      end do
      vmin(i) = m
    end do
  end subroutine rows_min_within

  !> Signal speed of the local particles rows(1:nrow) from their neighbours within h_i (CSR rows
  !> with a skin): vsig(k) = max over j of (c_i + c_j)/2 + 3/2 max(0, -w_ij), w_ij = (v_j - v_i).
  !> (x_j - x_i)/|x_j - x_i| (negative when approaching), i = rows(k); c_i for a particle alone.
  !> A cold particle beside hot gas gets the hot sound speed's half, and an approaching pair its
  !> closing speed (individual time steps: the step must see a signal before it arrives).
  subroutine rows_signal_speed(ndim, ntot, nloc, nrow, rows, pos, vel, cs, h, offsets, indices, vsig)
    integer(i4), intent(in) :: ndim, ntot, nloc, nrow
    integer(i4), intent(in) :: rows(nrow)
    real(dp), intent(in) :: pos(ndim, ntot), vel(ndim, ntot), cs(ntot), h(ntot)
    integer(i8), intent(in) :: offsets(nloc + 1)
    integer(i4), intent(in) :: indices(*)
    real(dp), intent(out) :: vsig(nrow)
    integer(i8) :: e
    integer(i4) :: k, i, j
    real(dp) :: d2, h2, w, s, dx(3), dv(3)
    do k = 1, nrow
      i = rows(k)
      s = cs(i)
      h2 = h(i)*h(i)
      do e = offsets(i) + 1, offsets(i + 1)
        j = indices(e) + 1
        if (j == i) cycle
        dx(1:ndim) = pos(:, j) - pos(:, i)
        d2 = sum(dx(1:ndim)**2)
        if (d2 >= h2 .or. d2 <= 0.0_dp) cycle
        dv(1:ndim) = vel(:, j) - vel(:, i)
        w = sum(dv(1:ndim)*dx(1:ndim))/sqrt(d2)
        s = max(s, 0.5_dp*(cs(i) + cs(j)) + 1.5_dp*max(0.0_dp, -w))
      end do
      vsig(k) = s
    end do
  end subroutine rows_signal_speed

end module gpm_tree
