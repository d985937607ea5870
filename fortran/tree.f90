!> Space-filling curve, Barnes-Hut tree and neighbour search of gpmtree.
!>
!> Keys.  Morton (bit-interleaved) keys, int64, of the positions in a bounding cube (lo, width):
!> 21 bits per dimension in 3-D (63-bit keys), 31 in 2-D (62), 62 in 1-D (62).  Within each
!> group of ndim bits, dimension 1 is the least significant bit.  Coordinates are clamped to
!> the cube, so keys are always valid (a badly chosen cube costs only efficiency).  Keys are
!> sorted by a stable LSD radix sort (11-bit digits, at most 6 passes, a pass skipped when all
!> keys share its digit), O(n); perm(t) is the particle (1-based) at position t of the curve.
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
!> with d2 = sum_d (x_j(d) - x_i(d))**2 accumulated in the order d = 1..ndim and the radius
!> squared as rad*rad, in double precision.  The comparison is strict: a particle exactly at
!> distance rad is NOT a neighbour.  Self (j = i) is always included.  Pruning uses the same
!> expression on the distance to a node's box, whose faces are exact particle coordinates, so
!> it is monotone in rounding and never drops a pair the brute-force test accepts.
!> Algorithm: queries are taken leaf by leaf in tree order; one walk per leaf collects the
!> candidate leaves within the group's (box, max radius); each query of the group then tests
!> the candidate leaves' boxes and, for those it may touch, runs a unit-stride distance loop
!> over their (merged, contiguous) particle ranges.  Rows are written to a buffer in tree
!> order, then copied into CSR rows in storage order, each row sorted by ascending j.
!> Cost: build O(n) (radix sort) + O(n) (tree, bounded depth); search O(nquery (log n + m))
!> for m neighbours per query.
!>
!> k-th neighbour distances: per query the distances to the k-th and (k+1)-th nearest other
!> particle (self excluded by index; coincident distinct particles count at distance 0).
!> First try with the guess radius (group walk as above), then, for a query with fewer than k+1
!> others strictly inside, grow its radius by max(2**(1/ndim), ((k+1)/found)**(1/ndim)) and
!> retry with a single-point walk; finally a quickselect on the squared distances.
!>
!> Indices in all tree arrays are Fortran 1-based (perm, node ids, ranges); only the CSR
!> neighbour lists are 0-based.  No module state: all work arrays are local to each call.
module gpm_tree
  use gpm_kinds, only: dp, i4, i8
  implicit none
  private
  public :: morton_bits, bounding_cube, morton_keys, radix_sort_keys, morton_sort
  public :: tree_build, tree_bottom_up, tree_rmax, tree_neighbours, tree_kth_distances

  integer(i4), parameter, public :: MODE_GATHER = 0_i4, MODE_SYMMETRIC = 1_i4
  integer(i4), parameter :: CHUNK = 64        !< length of the distance-loop blocks
  integer(i4), parameter :: STACK_SIZE = 1024 !< >= depth*(2**ndim-1)+1 for every ndim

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

  !> One counting-sort pass of the LSD radix sort: scatter (ks, ps) into (kd, pd) by the digit
  !> at bit shift sh; off holds the exclusive prefix sums of the digit histogram.
  pure subroutine radix_pass(n, ks, ps, kd, pd, sh, off)
    integer(i4), intent(in) :: n, sh
    integer(i8), intent(in) :: ks(n)
    integer(i4), intent(in) :: ps(n)
    integer(i8), intent(out) :: kd(n)
    integer(i4), intent(out) :: pd(n)
    integer(i4), intent(inout) :: off(0:)
    integer(i4) :: i, dg, o
    integer(i8) :: mask
    mask = int(size(off) - 1, i8)
    do i = 1, n
      dg = int(iand(ishft(ks(i), -sh), mask), i4)
      o = off(dg) + 1
      off(dg) = o
      kd(o) = ks(i)
      pd(o) = ps(i)
    end do
  end subroutine radix_pass

  !> Stable LSD radix sort of non-negative int64 keys (on entry in storage order, on exit
  !> sorted); perm(t) = the original (1-based) index of the key now at t.
  subroutine radix_sort_keys(n, keys, perm)
    integer(i4), intent(in) :: n
    integer(i8), intent(inout) :: keys(n)
    integer(i4), intent(out) :: perm(n)
    integer(i4), parameter :: RB = 11, NBK = 2**RB, NPASS = 6
    integer(i4) :: hist(0:NBK - 1, NPASS), off(0:NBK - 1)
    integer(i8), allocatable :: k2(:)
    integer(i4), allocatable :: p2(:)
    integer(i4) :: i, ip, s, c
    integer(i8) :: mask
    logical :: in_tmp
    do i = 1, n
      perm(i) = i
    end do
    if (n < 2) return
    mask = int(NBK - 1, i8)
    hist = 0
    do i = 1, n
      do ip = 1, NPASS
        c = int(iand(ishft(keys(i), -(ip - 1)*RB), mask), i4)
        hist(c, ip) = hist(c, ip) + 1
      end do
    end do
    allocate (k2(n), p2(n))
    in_tmp = .false.
    do ip = 1, NPASS
      if (maxval(hist(:, ip)) == n) cycle     ! every key has the same digit: nothing to do
      s = 0
      do c = 0, NBK - 1
        off(c) = s
        s = s + hist(c, ip)
      end do
      if (in_tmp) then
        call radix_pass(n, k2, p2, keys, perm, (ip - 1)*RB, off)
      else
        call radix_pass(n, keys, perm, k2, p2, (ip - 1)*RB, off)
      end if
      in_tmp = .not. in_tmp
    end do
    if (in_tmp) then
      keys = k2
      perm = p2
    end if
  end subroutine radix_sort_keys

  !> Morton keys in the cube (lo, width), sorted: keys(t) is the key of particle perm(t).
  subroutine morton_sort(ndim, n, pos, lo, width, keys, perm)
    integer(i4), intent(in) :: ndim, n
    real(dp), intent(in) :: pos(ndim, n), lo(ndim), width
    integer(i8), intent(out) :: keys(n)
    integer(i4), intent(out) :: perm(n)
    call morton_keys(ndim, n, pos, lo, width, keys)
    call radix_sort_keys(n, keys, perm)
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
    integer(i4) :: st_first(STACK_SIZE), st_count(STACK_SIZE), st_parent(STACK_SIZE)
    integer(i4) :: run_a(8), run_b(8)
    integer(i4), allocatable :: parent(:), nsub(:)
    integer(i4) :: sp, p, f, c, par, last, hb, sh, nrun, a, e, t, d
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
    allocate (parent(ncap))
    sp = 1
    st_first(1) = 1
    st_count(1) = n
    st_parent(1) = 0
    do while (sp > 0)
      f = st_first(sp)
      c = st_count(sp)
      par = st_parent(sp)
      sp = sp - 1
      nnodes = nnodes + 1
      if (nnodes > ncap) then
        ierr = 1
        return
      end if
      p = nnodes
      node_first(p) = f
      node_count(p) = c
      node_child(p) = 0
      parent(p) = par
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
        st_parent(sp) = p
      end do
    end do

    ! Threaded skip pointers from subtree sizes: next(p) = p + size(p), 0 past the end.
    allocate (nsub(nnodes))
    nsub = 1
    do p = nnodes, 2, -1
      nsub(parent(p)) = nsub(parent(p)) + nsub(p)
    end do
    do p = 1, nnodes
      node_next(p) = p + nsub(p)
      if (node_next(p) > nnodes) node_next(p) = 0
    end do
    call tree_bottom_up(ndim, n, ncap, nnodes, spos, node_first, node_count, node_child, &
                        node_next, node_bmin, node_bmax)
    call tree_rmax(n, ncap, nnodes, srad, node_first, node_count, node_child, node_next, node_rmax)
  end subroutine tree_build

  !> Grow an int32 buffer to at least need elements (doubling), keeping its first keep.
  subroutine grow_i4(buf, need, keep)
    integer(i4), allocatable, intent(inout) :: buf(:)
    integer(i8), intent(in) :: need, keep
    integer(i4), allocatable :: tmp(:)
    allocate (tmp(max(need, 2_i8*size(buf, kind=i8))))
    tmp(1:keep) = buf(1:keep)
    call move_alloc(tmp, buf)
  end subroutine grow_i4

  subroutine grow_dp(buf, need, keep)
    real(dp), allocatable, intent(inout) :: buf(:)
    integer(i8), intent(in) :: need, keep
    real(dp), allocatable :: tmp(:)
    allocate (tmp(max(need, 2_i8*size(buf, kind=i8))))
    tmp(1:keep) = buf(1:keep)
    call move_alloc(tmp, buf)
  end subroutine grow_dp

  !> Stack-free walk: the leaves whose box lies closer than r to the box (gmin, gmax); in
  !> symmetric mode the radius of node p is max(r, rmax(p)).  cand must hold nnodes entries.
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
      if (symmetric) then
        rr = max(r, rmax(p))
        rr = rr*rr
      else
        rr = r2
      end if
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

  !> Squared distance from point x to the box of node p (0 inside), accumulated over d = 1..ndim.
  pure real(dp) function box_d2(ndim, ncap, node_bmin, node_bmax, p, x) result(d2)
    integer(i4), intent(in) :: ndim, ncap, p
    real(dp), intent(in) :: node_bmin(ndim, ncap), node_bmax(ndim, ncap), x(ndim)
    integer(i4) :: d
    real(dp) :: g
    d2 = 0.0_dp
    do d = 1, ndim
      g = max(0.0_dp, node_bmin(d, p) - x(d), x(d) - node_bmax(d, p))
      d2 = d2 + g*g
    end do
  end function box_d2

  !> Squared distances d2(1:m) from x to the tree-order particles a..a+m-1 (m <= CHUNK).
  pure subroutine dist2_block(ndim, n, spos, x, a, m, d2)
    integer(i4), intent(in) :: ndim, n, a, m
    real(dp), intent(in) :: spos(n, ndim), x(ndim)
    real(dp), intent(out) :: d2(CHUNK)
    integer(i4) :: jj, j
    select case (ndim)
    case (1)
      do jj = 1, m
        j = a + jj - 1
        d2(jj) = (spos(j, 1) - x(1))**2
      end do
    case (2)
      do jj = 1, m
        j = a + jj - 1
        d2(jj) = (spos(j, 1) - x(1))**2 + (spos(j, 2) - x(2))**2
      end do
    case default
      do jj = 1, m
        j = a + jj - 1
        d2(jj) = (spos(j, 1) - x(1))**2 + (spos(j, 2) - x(2))**2 + (spos(j, 3) - x(3))**2
      end do
    end select
  end subroutine dist2_block

  !> Append to buf(nb+1:) the tree positions j in [ra, rb] with d2 < r2 (gather) or
  !> d2 < max(r2, srad(j)**2) (symmetric).  buf must have room for nb + (rb - ra + 1) + 1.
  pure subroutine scan_range(ndim, n, spos, srad, symmetric, x, r2, ra, rb, buf, nb)
    integer(i4), intent(in) :: ndim, n, ra, rb
    real(dp), intent(in) :: spos(n, ndim), srad(n), x(ndim), r2
    logical, intent(in) :: symmetric
    integer(i4), intent(inout) :: buf(*)
    integer(i8), intent(inout) :: nb
    real(dp) :: d2(CHUNK), thr(CHUNK)
    integer(i4) :: s, m, jj
    do s = ra, rb, CHUNK
      m = min(CHUNK, rb - s + 1)
      call dist2_block(ndim, n, spos, x, s, m, d2)
      if (symmetric) then
        do jj = 1, m
          thr(jj) = max(r2, srad(s + jj - 1)**2)
        end do
        do jj = 1, m
          buf(nb + 1) = s + jj - 1
          if (d2(jj) < thr(jj)) nb = nb + 1
        end do
      else
        do jj = 1, m
          buf(nb + 1) = s + jj - 1
          if (d2(jj) < r2) nb = nb + 1
        end do
      end if
    end do
  end subroutine scan_range

  !> Sort v(1:m) ascending: insertion sort for short rows, Shell sort (Ciura gaps) otherwise.
  pure subroutine sort_row(m, v)
    integer(i8), intent(in) :: m
    integer(i4), intent(inout) :: v(m)
    integer(i4), parameter :: gaps(8) = [701, 301, 132, 57, 23, 10, 4, 1]
    integer(i8) :: i, j, g
    integer(i4) :: ig, key
    do ig = 1, 8
      g = gaps(ig)
      if (g > m/2 .and. g > 1) cycle
      do i = g + 1, m
        key = v(i)
        j = i - g
        do while (j >= 1)
          if (v(j) <= key) exit
          v(j + g) = v(j)
          j = j - g
        end do
        v(j + g) = key
      end do
    end do
  end subroutine sort_row

  !> Neighbour lists (CSR, 0-based, rows in storage order 1..nquery, each row ascending).
  !> The tree must have been built from the current positions; rad(1:n) are the radii of this
  !> search (they may differ from those at build: rmax is recomputed locally in symmetric
  !> mode; the tree is not modified).  nidx = size of indices.  ierr = 1: the lists need
  !> nneeded > nidx entries (offsets/indices undefined; call again with nidx >= nneeded);
  !> ierr = 2: bad arguments.
  subroutine tree_neighbours(ndim, n, ncap, nnodes, nquery, mode, rad, perm, spos, &
                             node_first, node_count, node_child, node_next, node_bmin, &
                             node_bmax, nidx, offsets, indices, nneeded, ierr)
    integer(i4), intent(in) :: ndim, n, ncap, nnodes, nquery, mode
    real(dp), intent(in) :: rad(n)
    integer(i4), intent(in) :: perm(n)
    real(dp), intent(in) :: spos(n, ndim)
    integer(i4), intent(in) :: node_first(ncap), node_count(ncap), node_child(ncap), node_next(ncap)
    real(dp), intent(in) :: node_bmin(ndim, ncap), node_bmax(ndim, ncap)
    integer(i8), intent(in) :: nidx
    integer(i8), intent(out) :: offsets(nquery + 1)
    integer(i4), intent(out) :: indices(nidx)
    integer(i8), intent(out) :: nneeded
    integer(i4), intent(out) :: ierr
    real(dp), allocatable :: qrad(:), rmax(:)
    integer(i4), allocatable :: buf(:), cand(:), tcnt(:)
    integer(i8), allocatable :: tstart(:)
    logical :: symmetric
    integer(i4) :: leaf, t, a, b, i, ncand, ic, p, ra, rb, pa, pb, d
    integer(i8) :: nb, nb0, k, o
    real(dp) :: gmin(3), gmax(3), rg, x(3), ri, r2, rr

    ierr = 0
    nneeded = 0
    offsets(1) = 0
    if (ndim < 1 .or. ndim > 3 .or. nquery < 0 .or. nquery > n .or. nnodes < 0 .or. &
        nnodes > ncap .or. (mode /= MODE_GATHER .and. mode /= MODE_SYMMETRIC)) then
      ierr = 2
      return
    end if
    if (nquery == 0) return
    symmetric = (mode == MODE_SYMMETRIC)

    ! Radii of this search in tree order; node rmax for the symmetric test.
    allocate (qrad(n), rmax(max(nnodes, 1)))
    do t = 1, n
      qrad(t) = rad(perm(t))
    end do
    if (symmetric) then
      call tree_rmax(n, ncap, nnodes, qrad, node_first, node_count, node_child, node_next, rmax)
    else
      rmax = 0.0_dp
    end if

    allocate (buf(max(nidx, 1024_i8)), cand(nnodes), tcnt(nquery), tstart(nquery))
    nb = 0
    do leaf = 1, nnodes
      if (node_child(leaf) /= 0) cycle
      a = node_first(leaf)
      b = a + node_count(leaf) - 1
      ! group box and radius of the queries in this leaf
      rg = -1.0_dp
      gmin(1:ndim) = huge(1.0_dp)
      gmax(1:ndim) = -huge(1.0_dp)
      do t = a, b
        if (perm(t) > nquery) cycle
        rg = max(rg, qrad(t))
        do d = 1, ndim
          gmin(d) = min(gmin(d), spos(t, d))
          gmax(d) = max(gmax(d), spos(t, d))
        end do
      end do
      if (rg < 0.0_dp) cycle                      ! no query in this leaf
      call walk_box(ndim, ncap, node_child, node_next, node_bmin, node_bmax, rmax, symmetric, &
                    gmin(1:ndim), gmax(1:ndim), rg, cand, ncand)
      do t = a, b
        i = perm(t)
        if (i > nquery) cycle
        x(1:ndim) = spos(t, 1:ndim)
        ri = qrad(t)
        r2 = ri*ri
        nb0 = nb
        ra = 1
        rb = 0
        do ic = 1, ncand
          p = cand(ic)
          if (symmetric) then
            rr = max(ri, rmax(p))
            rr = rr*rr
          else
            rr = r2
          end if
          if (box_d2(ndim, ncap, node_bmin, node_bmax, p, x(1:ndim)) >= rr) cycle
          pa = node_first(p)
          pb = pa + node_count(p) - 1
          if (pa == rb + 1) then                ! contiguous with the pending range
            rb = pb
          else
            if (rb >= ra) then
              if (nb + (rb - ra + 2) > size(buf, kind=i8)) call grow_i4(buf, nb + (rb - ra + 2), nb)
              call scan_range(ndim, n, spos, qrad, symmetric, x(1:ndim), r2, ra, rb, buf, nb)
            end if
            ra = pa
            rb = pb
          end if
        end do
        if (rb >= ra) then
          if (nb + (rb - ra + 2) > size(buf, kind=i8)) call grow_i4(buf, nb + (rb - ra + 2), nb)
          call scan_range(ndim, n, spos, qrad, symmetric, x(1:ndim), r2, ra, rb, buf, nb)
        end if
        tstart(i) = nb0
        tcnt(i) = int(nb - nb0, i4)
      end do
    end do

    nneeded = nb
    if (nb > nidx) then
      ierr = 1
      return
    end if
    do i = 1, nquery
      offsets(i + 1) = offsets(i) + tcnt(i)
    end do
    do i = 1, nquery
      o = offsets(i)
      do k = 1, tcnt(i)
        indices(o + k) = perm(buf(tstart(i) + k)) - 1
      end do
      call sort_row(int(tcnt(i), i8), indices(o + 1:o + tcnt(i)))
    end do
  end subroutine tree_neighbours

  !> k-th smallest of v(1:m) (1 <= k <= m), partially reordering v so that v(1:k-1) <= v(k).
  pure subroutine select_kth(m, v, k, s)
    integer(i8), intent(in) :: m
    real(dp), intent(inout) :: v(m)
    integer(i8), intent(in) :: k
    real(dp), intent(out) :: s
    integer(i8) :: l, r, i, j
    real(dp) :: piv, tmp
    l = 1
    r = m
    do while (l < r)
      piv = v(l + (r - l)/2)
      i = l
      j = r
      do while (i <= j)
        do while (v(i) < piv)
          i = i + 1
        end do
        do while (v(j) > piv)
          j = j - 1
        end do
        if (i <= j) then
          tmp = v(i)
          v(i) = v(j)
          v(j) = tmp
          i = i + 1
          j = j - 1
        end if
      end do
      if (k <= j) then
        r = j
      else if (k >= i) then
        l = i
      else
        exit
      end if
    end do
    s = v(k)
  end subroutine select_kth

  !> Squared distances (< r2, self at tree position ts excluded) from x to the particles of
  !> the candidate leaves, appended to dbuf(nb+1:), grown as needed.
  subroutine collect_d2(ndim, n, ncap, spos, node_first, node_count, node_bmin, node_bmax, &
                        cand, ncand, x, r2, ts, dbuf, nb)
    integer(i4), intent(in) :: ndim, n, ncap, ncand, ts
    real(dp), intent(in) :: spos(n, ndim)
    integer(i4), intent(in) :: node_first(ncap), node_count(ncap), cand(*)
    real(dp), intent(in) :: node_bmin(ndim, ncap), node_bmax(ndim, ncap), x(ndim), r2
    real(dp), allocatable, intent(inout) :: dbuf(:)
    integer(i8), intent(inout) :: nb
    real(dp) :: d2(CHUNK)
    integer(i4) :: ic, p, pa, pb, s, m, jj
    do ic = 1, ncand
      p = cand(ic)
      if (box_d2(ndim, ncap, node_bmin, node_bmax, p, x) >= r2) cycle
      pa = node_first(p)
      pb = pa + node_count(p) - 1
      if (nb + (pb - pa + 2) > size(dbuf, kind=i8)) call grow_dp(dbuf, nb + (pb - pa + 2), nb)
      do s = pa, pb, CHUNK
        m = min(CHUNK, pb - s + 1)
        call dist2_block(ndim, n, spos, x, s, m, d2)
        if (ts >= s .and. ts < s + m) d2(ts - s + 1) = huge(1.0_dp)     ! not self
        do jj = 1, m
          dbuf(nb + 1) = d2(jj)
          if (d2(jj) < r2) nb = nb + 1
        end do
      end do
    end do
  end subroutine collect_d2

  !> Distances dk, dk1 of query i (1..nquery) to its k-th and (k+1)-th nearest other particle.
  !> rguess(i) > 0 is the first search radius (<= 0: a mean-spacing estimate).  ierr = 2: bad
  !> arguments (k < 1 or k + 1 > n - 1, ...).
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
    real(dp), allocatable :: dbuf(:)
    integer(i4), allocatable :: cand(:), cand1(:)
    integer(i4) :: leaf, t, a, b, i, ncand, ncand1, d
    integer(i8) :: nb, kk
    real(dp) :: gmin(3), gmax(3), rg, x(3), r, rdef, vol, grow, rsel, dummy(1)

    ierr = 0
    if (ndim < 1 .or. ndim > 3 .or. nquery < 0 .or. nquery > n .or. k < 1 .or. &
        k + 1 > n - 1 .or. nnodes < 1 .or. nnodes > ncap) then
      ierr = 2
      return
    end if
    ! default guess: radius of a ball holding ~k+1 particles at the mean density of the root box
    vol = 1.0_dp
    do d = 1, ndim
      vol = vol*max(node_bmax(d, 1) - node_bmin(d, 1), tiny(1.0_dp))
    end do
    rdef = 0.5_dp*(vol*real(k + 1, dp)/real(n, dp))**(1.0_dp/ndim)
    grow = 2.0_dp**(1.0_dp/ndim)
    kk = k
    allocate (dbuf(4*(k + 2)), cand(nnodes), cand1(nnodes))
    dummy = 0.0_dp
    do leaf = 1, nnodes
      if (node_child(leaf) /= 0) cycle
      a = node_first(leaf)
      b = a + node_count(leaf) - 1
      rg = -1.0_dp
      gmin(1:ndim) = huge(1.0_dp)
      gmax(1:ndim) = -huge(1.0_dp)
      do t = a, b
        i = perm(t)
        if (i > nquery) cycle
        r = rguess(i)
        if (.not. (r > 0.0_dp)) r = rdef
        rg = max(rg, r)
        do d = 1, ndim
          gmin(d) = min(gmin(d), spos(t, d))
          gmax(d) = max(gmax(d), spos(t, d))
        end do
      end do
      if (rg < 0.0_dp) cycle
      call walk_box(ndim, ncap, node_child, node_next, node_bmin, node_bmax, dummy, .false., &
                    gmin(1:ndim), gmax(1:ndim), rg, cand, ncand)
      do t = a, b
        i = perm(t)
        if (i > nquery) cycle
        x(1:ndim) = spos(t, 1:ndim)
        r = rguess(i)
        if (.not. (r > 0.0_dp)) r = rdef
        nb = 0
        call collect_d2(ndim, n, ncap, spos, node_first, node_count, node_bmin, node_bmax, &
                        cand, ncand, x(1:ndim), r*r, t, dbuf, nb)
        do while (nb < kk + 1)                  ! too few: grow the radius, single-point walk
          r = r*max(grow, (real(k + 1, dp)/real(max(nb, 1_i8), dp))**(1.0_dp/ndim))
          call walk_box(ndim, ncap, node_child, node_next, node_bmin, node_bmax, dummy, &
                        .false., x(1:ndim), x(1:ndim), r, cand1, ncand1)
          nb = 0
          call collect_d2(ndim, n, ncap, spos, node_first, node_count, node_bmin, node_bmax, &
                          cand1, ncand1, x(1:ndim), r*r, t, dbuf, nb)
        end do
        call select_kth(nb, dbuf(1:nb), kk + 1, rsel)
        dk1(i) = sqrt(rsel)
        dk(i) = sqrt(maxval(dbuf(1:kk)))
      end do
    end do
  end subroutine tree_kth_distances

end module gpm_tree
