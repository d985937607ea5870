!> f2py entry point of the reference SPMHD kernel (sph_mhd_forces in fortran/sph.f90, module
!> gpm_sph): a thin wrapper, explicit-shape arrays only.  CSR lists are 0-based (offsets int64,
!> indices int32); arrays are (ndim, n) Fortran-ordered, column i particle i; b like vel.
!> borve is 0/1 (a logical does not cross f2py cleanly).  gpmtree/kernels.py checks dtypes and
!> Fortran contiguity, so f2py copies no input; the outputs are allocated by f2py.

subroutine sph_mhd_forces_api(ndim, ntot, nloc, pos, vel, mass, rho, pres, cs, h, b, nnz, offsets, &
                              indices, alpha, beta, borve, acc, de, db, divb, snn, vrel)
  use gpm_kinds, only: dp, i4, i8
  use gpm_sph, only: sph_mhd_forces
  implicit none
  integer, intent(in) :: ndim, ntot, nloc
  integer(i8), intent(in) :: nnz
  real(dp), intent(in) :: pos(ndim, ntot), vel(ndim, ntot), mass(ntot), rho(ntot), pres(ntot), cs(ntot), h(ntot)
  real(dp), intent(in) :: b(ndim, ntot)
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz)
  real(dp), intent(in) :: alpha, beta
  integer, intent(in) :: borve
  real(dp), intent(out) :: acc(ndim, nloc), de(nloc), db(ndim, nloc), divb(nloc), snn(nloc), vrel(nloc)
  call sph_mhd_forces(ndim, ntot, nloc, pos, vel, mass, rho, pres, cs, h, b, nnz, offsets, indices, &
                      alpha, beta, borve, acc, de, db, divb, snn, vrel)
end subroutine sph_mhd_forces_api
