!> f2py entry points of the tree (gpm_tree, fortran/tree.f90): thin wrappers, explicit-shape
!> arrays only.  Every array is preallocated by Python (gpmtree/tree.py checks dtype and
!> Fortran contiguity first) and passed intent(inout), so f2py copies nothing; scalars that come
!> back are intent(out).  Tree arrays use Fortran 1-based indices; CSR lists are 0-based
!> (offsets int64, nquery+1; indices int32).

!> Bounding cube (lo, width) of pos(ndim, n).
subroutine tree_bounding_cube_api(ndim, n, pos, lo, width)
  use gpm_kinds, only: dp, i4, i8
  use gpm_tree, only: bounding_cube
  implicit none
  integer(i4), intent(in) :: ndim, n
  real(dp), intent(in) :: pos(ndim, n)
  real(dp), intent(inout) :: lo(ndim)
  real(dp), intent(out) :: width
  call bounding_cube(ndim, n, pos, lo, width)
end subroutine tree_bounding_cube_api

!> Morton keys in the cube (lo, width), sorted along the curve; perm(t) (1-based) is the
!> particle with the t-th smallest key keys(t).
subroutine tree_morton_sort_api(ndim, n, pos, lo, width, keys, perm)
  use gpm_kinds, only: dp, i4, i8
  use gpm_tree, only: morton_sort
  implicit none
  integer(i4), intent(in) :: ndim, n
  real(dp), intent(in) :: pos(ndim, n), lo(ndim), width
  integer(i8), intent(inout) :: keys(n)
  integer(i4), intent(inout) :: perm(n)
  call morton_sort(ndim, n, pos, lo, width, keys, perm)
end subroutine tree_morton_sort_api

!> Build the tree; ierr = 1: more than ncap nodes needed, 2: bad arguments.
subroutine tree_build_api(ndim, n, ncap, pos, rad, lo, width, leafsize, keys, perm, spos, srad, &
                          node_first, node_count, node_child, node_next, node_bmin, node_bmax, &
                          node_rmax, nnodes, ierr)
  use gpm_kinds, only: dp, i4, i8
  use gpm_tree, only: tree_build
  implicit none
  integer(i4), intent(in) :: ndim, n, ncap, leafsize
  real(dp), intent(in) :: pos(ndim, n), rad(n), lo(ndim), width
  integer(i8), intent(inout) :: keys(n)
  integer(i4), intent(inout) :: perm(n)
  real(dp), intent(inout) :: spos(n, ndim), srad(n)
  integer(i4), intent(inout) :: node_first(ncap), node_count(ncap), node_child(ncap), node_next(ncap)
  real(dp), intent(inout) :: node_bmin(ndim, ncap), node_bmax(ndim, ncap), node_rmax(ncap)
  integer(i4), intent(out) :: nnodes, ierr
  call tree_build(ndim, n, pos, rad, lo, width, leafsize, ncap, keys, perm, spos, srad, &
                  node_first, node_count, node_child, node_next, node_bmin, node_bmax, &
                  node_rmax, nnodes, ierr)
end subroutine tree_build_api

!> Neighbour lists of queries 1..nquery, mode 0 gather / 1 symmetric, rows ascending in rank
!> (a permutation of 1..n giving the row order of the particles); work is
!> the row buffer.  ierr = 1: indices or work too short (nneeded, nwork_needed entries are
!> needed); 2: bad arguments.
subroutine tree_neighbours_api(ndim, n, ncap, nnodes, nquery, mode, rad, roworder, perm, spos, &
                               node_first, node_count, node_child, node_next, node_bmin, &
                               node_bmax, nidx, offsets, indices, nwork, work, nneeded, &
                               nwork_needed, ierr)
  use gpm_kinds, only: dp, i4, i8
  use gpm_tree, only: tree_neighbours
  implicit none
  integer(i4), intent(in) :: ndim, n, ncap, nnodes, nquery, mode
  real(dp), intent(in) :: rad(n)
  integer(i4), intent(in) :: roworder(n), perm(n)
  real(dp), intent(in) :: spos(n, ndim)
  integer(i4), intent(in) :: node_first(ncap), node_count(ncap), node_child(ncap), node_next(ncap)
  real(dp), intent(in) :: node_bmin(ndim, ncap), node_bmax(ndim, ncap)
  integer(i8), intent(in) :: nidx, nwork
  integer(i8), intent(inout) :: offsets(nquery + 1)
  integer(i4), intent(inout) :: indices(nidx), work(nwork)
  integer(i8), intent(out) :: nneeded, nwork_needed
  integer(i4), intent(out) :: ierr
  call tree_neighbours(ndim, n, ncap, nnodes, nquery, mode, rad, roworder, perm, spos, node_first, &
                       node_count, node_child, node_next, node_bmin, node_bmax, nidx, offsets, &
                       indices, nwork, work, nneeded, nwork_needed, ierr)
end subroutine tree_neighbours_api

!> Distances to the k-th and (k+1)-th nearest other particle of queries 1..nquery.
!> ierr = 2: bad arguments.
subroutine tree_kth_distance_api(ndim, n, ncap, nnodes, nquery, k, rguess, perm, spos, &
                                 node_first, node_count, node_child, node_next, node_bmin, &
                                 node_bmax, dk, dk1, ierr)
  use gpm_kinds, only: dp, i4, i8
  use gpm_tree, only: tree_kth_distances
  implicit none
  integer(i4), intent(in) :: ndim, n, ncap, nnodes, nquery, k
  real(dp), intent(in) :: rguess(nquery)
  integer(i4), intent(in) :: perm(n)
  real(dp), intent(in) :: spos(n, ndim)
  integer(i4), intent(in) :: node_first(ncap), node_count(ncap), node_child(ncap), node_next(ncap)
  real(dp), intent(in) :: node_bmin(ndim, ncap), node_bmax(ndim, ncap)
  real(dp), intent(inout) :: dk(nquery), dk1(nquery)
  integer(i4), intent(out) :: ierr
  call tree_kth_distances(ndim, n, ncap, nnodes, nquery, k, rguess, perm, spos, node_first, &
                          node_count, node_child, node_next, node_bmin, node_bmax, dk, dk1, ierr)
end subroutine tree_kth_distance_api

!> Smoothing lengths of the listed rows from their CSR entries (gpm_tree rows_kth_smoothing).
subroutine rows_kth_smoothing_api(ndim, ntot, nloc, nq, nnz, k, rows, pos, offsets, indices, dk1, h, cnt)
  use gpm_kinds, only: dp, i4, i8
  use gpm_tree, only: rows_kth_smoothing
  implicit none
  integer(i4), intent(in) :: ndim, ntot, nloc, nq, k
  integer(i8), intent(in) :: nnz
  integer(i4), intent(in) :: rows(nq)
  real(dp), intent(in) :: pos(ndim, ntot)
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz)
  real(dp), intent(inout) :: dk1(nq), h(nq)
  integer(i4), intent(inout) :: cnt(nq)
  call rows_kth_smoothing(ndim, ntot, nloc, nq, k, rows, pos, offsets, indices, dk1, h, cnt)
end subroutine rows_kth_smoothing_api

!> Smallest v over each local row's entries within h_i, or with pair = 1 within max(h_i, h_j)
!> (gpm_tree rows_min_within).
subroutine rows_min_within_api(ndim, ntot, nloc, nnz, pos, h, v, offsets, indices, vmin, pair)
  use gpm_kinds, only: dp, i4, i8
  use gpm_tree, only: rows_min_within
  implicit none
  integer(i4), intent(in) :: ndim, ntot, nloc
  integer(i8), intent(in) :: nnz
  real(dp), intent(in) :: pos(ndim, ntot), h(ntot)
  integer(i8), intent(in) :: v(ntot)
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz)
  integer(i8), intent(inout) :: vmin(nloc)
  integer(i4), intent(in) :: pair
  !f2py integer(i4), optional, intent(in) :: pair = 0
  call rows_min_within(ndim, ntot, nloc, pos, h, v, offsets, indices, vmin, pair)
end subroutine rows_min_within_api

!> Node boxes of a built tree for moved particles, topology kept (gpm_tree tree_refit).
subroutine tree_refit_api(ndim, n, ncap, nnodes, pos, perm, spos, node_first, node_count, node_child, &
                          node_next, node_bmin, node_bmax)
  use gpm_kinds, only: dp, i4
  use gpm_tree, only: tree_refit
  implicit none
  integer(i4), intent(in) :: ndim, n, ncap, nnodes
  real(dp), intent(in) :: pos(ndim, n)
  integer(i4), intent(in) :: perm(n)
  real(dp), intent(inout) :: spos(n, ndim)
  integer(i4), intent(in) :: node_first(ncap), node_count(ncap), node_child(ncap), node_next(ncap)
  real(dp), intent(inout) :: node_bmin(ndim, ncap), node_bmax(ndim, ncap)
  call tree_refit(ndim, n, ncap, nnodes, pos, perm, spos, node_first, node_count, node_child, node_next, &
                  node_bmin, node_bmax)
end subroutine tree_refit_api

!> Signal speed of the listed rows from their neighbours within h (gpm_tree rows_signal_speed).
subroutine rows_signal_speed_api(ndim, ntot, nloc, nrow, nnz, rows, pos, vel, cs, h, offsets, indices, vsig)
  use gpm_kinds, only: dp, i4, i8
  use gpm_tree, only: rows_signal_speed
  implicit none
  integer(i4), intent(in) :: ndim, ntot, nloc, nrow
  integer(i8), intent(in) :: nnz
  integer(i4), intent(in) :: rows(nrow)
  real(dp), intent(in) :: pos(ndim, ntot), vel(ndim, ntot), cs(ntot), h(ntot)
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz)
  real(dp), intent(inout) :: vsig(nrow)
  call rows_signal_speed(ndim, ntot, nloc, nrow, rows, pos, vel, cs, h, offsets, indices, vsig)
end subroutine rows_signal_speed_api
