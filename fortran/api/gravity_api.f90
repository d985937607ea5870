!> f2py entry points of the gravity kernels (gpm_gravity, fortran/gravity.f90): thin wrappers,
!> explicit-shape arrays only.  Every array is preallocated by Python (gpmtree/gravity.py checks
!> dtype and Fortran contiguity first) and passed intent(inout), so f2py copies nothing; scalars
!> that come back are intent(out).  Tree arrays are those of gpmtree.tree (1-based indices).

!> Node multipoles (mass, |w|, centre of |w|, dipole, traceless quadrupole, extent, max spline
!> support, box size) and the tree-order weights sw and supports sh = 2.8 eps.
subroutine gravity_multipoles_api(ndim, n, ncap, nnodes, perm, spos, node_first, node_count, &
                                  node_child, node_next, node_bmin, node_bmax, w, eps, sw, sh, &
                                  node_mass, node_absw, node_cen, node_dip, node_quad, node_ext, &
                                  node_hmax, node_size, ierr)
  use gpm_kinds, only: dp, i4
  use gpm_gravity, only: gravity_multipoles
  implicit none
  integer(i4), intent(in) :: ndim, n, ncap, nnodes
  integer(i4), intent(in) :: perm(n)
  real(dp), intent(in) :: spos(n, ndim)
  integer(i4), intent(in) :: node_first(ncap), node_count(ncap), node_child(ncap), node_next(ncap)
  real(dp), intent(in) :: node_bmin(ndim, ncap), node_bmax(ndim, ncap), w(n), eps(n)
  real(dp), intent(inout) :: sw(n), sh(n)
  real(dp), intent(inout) :: node_mass(ncap), node_absw(ncap), node_cen(3, ncap), node_dip(3, ncap)
  real(dp), intent(inout) :: node_quad(6, ncap), node_ext(ncap), node_hmax(ncap), node_size(ncap)
  integer(i4), intent(out) :: ierr
  call gravity_multipoles(ndim, n, ncap, nnodes, perm, spos, node_first, node_count, node_child, &
                          node_next, node_bmin, node_bmax, w, eps, sw, sh, node_mass, node_absw, &
                          node_cen, node_dip, node_quad, node_ext, node_hmax, node_size, ierr)
end subroutine gravity_multipoles_api

!> Tree walk for the tree particles 1..nquery (self excluded): acc(3, nquery), pot(nquery),
!> interaction counts npn (particle-node), npp (particle-particle).  crit 0 geometric (theta),
!> 1 relative (alpha, aold); order 1 monopole+dipole, 2 quadrupole.  ierr = 2: bad arguments.
subroutine gravity_tree_api(ndim, n, ncap, nnodes, nquery, perm, spos, sw, sh, node_first, &
                            node_count, node_child, node_next, node_bmin, node_bmax, node_mass, &
                            node_absw, node_cen, node_dip, node_quad, node_ext, node_hmax, &
                            node_size, crit, order, theta, alpha, gconst, ngroup, qmask, aold, acc, &
                            pot, npn, npp, ierr)
  use gpm_kinds, only: dp, i4
  use gpm_gravity, only: gravity_tree
  implicit none
  integer(i4), intent(in) :: ndim, n, ncap, nnodes, nquery, crit, order, ngroup
  integer(i4), intent(in) :: perm(n), qmask(nquery)
  real(dp), intent(in) :: spos(n, ndim), sw(n), sh(n)
  integer(i4), intent(in) :: node_first(ncap), node_count(ncap), node_child(ncap), node_next(ncap)
  real(dp), intent(in) :: node_bmin(ndim, ncap), node_bmax(ndim, ncap)
  real(dp), intent(in) :: node_mass(ncap), node_absw(ncap), node_cen(3, ncap), node_dip(3, ncap)
  real(dp), intent(in) :: node_quad(6, ncap), node_ext(ncap), node_hmax(ncap), node_size(ncap)
  real(dp), intent(in) :: theta, alpha, gconst, aold(nquery)
  real(dp), intent(inout) :: acc(3, nquery), pot(nquery)
  integer(i4), intent(inout) :: npn(nquery), npp(nquery)
  integer(i4), intent(out) :: ierr
  call gravity_tree(ndim, n, ncap, nnodes, nquery, perm, spos, sw, sh, node_first, node_count, &
                    node_child, node_next, node_bmin, node_bmax, node_mass, node_absw, node_cen, &
                    node_dip, node_quad, node_ext, node_hmax, node_size, crit, order, theta, &
                    alpha, gconst, ngroup, qmask, aold, acc, pot, npn, npp, ierr)
end subroutine gravity_tree_api

!> gravity_tree_api for every particle 1..nquery and, from the same walk, their neighbour lists
!> (store indices, rows ascending in roworder; gpm_gravity gravity_tree_lists).  ierr = 1: indices
!> too short (nneeded entries), 3: a neighbour outside the store.
subroutine gravity_tree_lists_api(ndim, n, ncap, nnodes, nquery, perm, spos, sw, sh, node_first, &
                                  node_count, node_child, node_next, node_bmin, node_bmax, node_mass, &
                                  node_absw, node_cen, node_dip, node_quad, node_ext, node_hmax, &
                                  node_size, crit, order, theta, alpha, gconst, ngroup, aold, rad, mode, &
                                  nstore, store, roworder, nidx, offsets, indices, nneeded, acc, pot, npn, &
                                  npp, ierr)
  use gpm_kinds, only: dp, i4, i8
  use gpm_gravity, only: gravity_tree_lists
  implicit none
  integer(i4), intent(in) :: ndim, n, ncap, nnodes, nquery, crit, order, ngroup, mode, nstore
  integer(i4), intent(in) :: perm(n), store(n), roworder(nstore)
  real(dp), intent(in) :: spos(n, ndim), sw(n), sh(n), rad(n)
  integer(i4), intent(in) :: node_first(ncap), node_count(ncap), node_child(ncap), node_next(ncap)
  real(dp), intent(in) :: node_bmin(ndim, ncap), node_bmax(ndim, ncap)
  real(dp), intent(in) :: node_mass(ncap), node_absw(ncap), node_cen(3, ncap), node_dip(3, ncap)
  real(dp), intent(in) :: node_quad(6, ncap), node_ext(ncap), node_hmax(ncap), node_size(ncap)
  real(dp), intent(in) :: theta, alpha, gconst, aold(nquery)
  integer(i8), intent(in) :: nidx
  integer(i8), intent(inout) :: offsets(nquery + 1)
  integer(i4), intent(inout) :: indices(nidx)
  integer(i8), intent(out) :: nneeded
  real(dp), intent(inout) :: acc(3, nquery), pot(nquery)
  integer(i4), intent(inout) :: npn(nquery), npp(nquery)
  integer(i4), intent(out) :: ierr
  call gravity_tree_lists(ndim, n, ncap, nnodes, nquery, perm, spos, sw, sh, node_first, node_count, &
                          node_child, node_next, node_bmin, node_bmax, node_mass, node_absw, node_cen, &
                          node_dip, node_quad, node_ext, node_hmax, node_size, crit, order, theta, &
                          alpha, gconst, ngroup, aold, rad, mode, nstore, store, roworder, nidx, offsets, &
                          indices, nneeded, acc, pot, npn, npp, ierr)
end subroutine gravity_tree_lists_api

!> Tree walk at nt arbitrary points tpos(3, nt) with Plummer softenings teps (no exclusion).
subroutine gravity_points_api(ndim, n, ncap, nnodes, spos, sw, sh, node_first, node_count, &
                              node_child, node_next, node_bmin, node_bmax, node_mass, node_absw, &
                              node_cen, node_dip, node_quad, node_ext, node_hmax, node_size, crit, &
                              order, theta, alpha, gconst, ngroup, nt, tpos, teps, aold, acc, pot, &
                              npn, npp, ierr)
  use gpm_kinds, only: dp, i4
  use gpm_gravity, only: gravity_points
  implicit none
  integer(i4), intent(in) :: ndim, n, ncap, nnodes, crit, order, ngroup, nt
  real(dp), intent(in) :: spos(n, ndim), sw(n), sh(n)
  integer(i4), intent(in) :: node_first(ncap), node_count(ncap), node_child(ncap), node_next(ncap)
  real(dp), intent(in) :: node_bmin(ndim, ncap), node_bmax(ndim, ncap)
  real(dp), intent(in) :: node_mass(ncap), node_absw(ncap), node_cen(3, ncap), node_dip(3, ncap)
  real(dp), intent(in) :: node_quad(6, ncap), node_ext(ncap), node_hmax(ncap), node_size(ncap)
  real(dp), intent(in) :: theta, alpha, gconst, tpos(3, nt), teps(nt), aold(nt)
  real(dp), intent(inout) :: acc(3, nt), pot(nt)
  integer(i4), intent(inout) :: npn(nt), npp(nt)
  integer(i4), intent(out) :: ierr
  call gravity_points(ndim, n, ncap, nnodes, spos, sw, sh, node_first, node_count, node_child, &
                      node_next, node_bmin, node_bmax, node_mass, node_absw, node_cen, node_dip, &
                      node_quad, node_ext, node_hmax, node_size, crit, order, theta, alpha, &
                      gconst, ngroup, nt, tpos, teps, aold, acc, pot, npn, npp, ierr)
end subroutine gravity_points_api

!> Direct summation at targets tpos(3, nt) from sources pos(3, n); tself(t) = 1-based source
!> index excluded for target t (0: none).
subroutine gravity_direct_api(n, pos, w, eps, nt, tpos, teps, tself, gconst, acc, pot, ierr)
  use gpm_kinds, only: dp, i4
  use gpm_gravity, only: gravity_direct
  implicit none
  integer(i4), intent(in) :: n, nt
  real(dp), intent(in) :: pos(3, n), w(n), eps(n), tpos(3, nt), teps(nt), gconst
  integer(i4), intent(in) :: tself(nt)
  real(dp), intent(inout) :: acc(3, nt), pot(nt)
  integer(i4), intent(out) :: ierr
  call gravity_direct(n, pos, w, eps, nt, tpos, teps, tself, gconst, acc, pot, ierr)
end subroutine gravity_direct_api

!> Spline-softened pair kernel (fac, wp) for separations r2(m) and supports h(m) (G = 1).
subroutine gravity_spline_api(m, r2, h, fac, wp)
  use gpm_kinds, only: dp, i4
  use gpm_gravity, only: spline_pair
  implicit none
  integer(i4), intent(in) :: m
  real(dp), intent(in) :: r2(m), h(m)
  real(dp), intent(inout) :: fac(m), wp(m)
  call spline_pair(r2, h, fac, wp)
end subroutine gravity_spline_api

!> External potentials at pos(3, n): kind 1 smoothed point mass (p = c(3), GM, r0), 2 uniform
!> field (p = g(3)), 3 harmonic well (p = c(3), omega).  Overwrites acc, pot; ierr = 2: bad kind.
subroutine gravity_external_api(n, pos, kind, p, acc, pot, ierr)
  use gpm_kinds, only: dp, i4
  use gpm_gravity, only: ext_point_mass, ext_uniform, ext_harmonic
  implicit none
  integer(i4), intent(in) :: n, kind
  real(dp), intent(in) :: pos(3, n), p(5)
  real(dp), intent(inout) :: acc(3, n), pot(n)
  integer(i4), intent(out) :: ierr
  ierr = 0
  select case (kind)
  case (1)
    call ext_point_mass(n, pos, p(1:3), p(4), p(5), acc, pot)
  case (2)
    call ext_uniform(n, pos, p(1:3), acc, pot)
  case (3)
    call ext_harmonic(n, pos, p(1:3), p(4), acc, pot)
  case default
    ierr = 2
  end select
end subroutine gravity_external_api
