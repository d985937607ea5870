!> f2py entry point of the Ewald periodic Green's function (gpm_ewald, fortran/ewald.f90): a thin
!> wrapper, explicit-shape arrays preallocated by Python (gpmtree/cleaning.py checks dtype and
!> Fortran contiguity) and passed intent(inout), so f2py copies nothing.

!> phi(m), grad(3, m): G_p (nsub = -1) or G_p minus the images |n_d| <= nsub(d), and its gradient,
!> at separations r(3, m) in the box box(3); a, nr(3), nk(3) the Ewald parameters.
subroutine ewald_green_api(m, r, box, a, nr, nk, nsub, phi, grad, ierr)
  use gpm_kinds, only: dp, i4
  use gpm_ewald, only: ewald_green
  implicit none
  integer(i4), intent(in) :: m, nr(3), nk(3), nsub(3)
  real(dp), intent(in) :: r(3, m), box(3), a
  real(dp), intent(inout) :: phi(m), grad(3, m)
  integer(i4), intent(out) :: ierr
  call ewald_green(m, r, box, a, nr, nk, nsub, phi, grad, ierr)
end subroutine ewald_green_api
