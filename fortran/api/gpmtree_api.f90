!> f2py-visible entry points of the physics kernels (thin wrappers; the work is in the modules
!> gpm_gpm and gpm_sph).  Explicit-shape arrays only; CSR lists are 0-based (offsets int64,
!> indices int32).  Arrays are (ndim, n) Fortran-ordered: column i is particle i.

subroutine api_version(v)
  implicit none
  integer, intent(out) :: v
  v = 1
end subroutine api_version

subroutine gpm_nbasis_api(ndim, order, nb)
  use gpm_gpm, only: nbasis
  implicit none
  integer, intent(in) :: ndim, order
  integer, intent(out) :: nb
  nb = nbasis(ndim, order)
end subroutine gpm_nbasis_api

subroutine gpm_fit_api(ndim, ntot, nloc, order, pos, mass, h, wcut, nf, f, nnz, offsets, indices, &
                       rcond_min, value, grad, lap, nfall, nfail)
  use gpm_kinds, only: dp, i4, i8
  use gpm_gpm, only: gpm_fit_fields
  implicit none
  integer, intent(in) :: ndim, ntot, nloc, order, nf
  integer(i8), intent(in) :: nnz
  real(dp), intent(in) :: pos(ndim, ntot), mass(ntot), h(ntot), wcut, f(nf, ntot), rcond_min
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz)
  real(dp), intent(out) :: value(nf, nloc), grad(ndim, nf, nloc), lap(nf, nloc)
  integer, intent(out) :: nfall, nfail
  call gpm_fit_fields(ndim, ntot, nloc, order, pos, mass, h, wcut, nf, f, nnz, offsets, indices, &
                      rcond_min, value, grad, lap, nfall, nfail)
end subroutine gpm_fit_api

subroutine gpm_hydro_api(ndim, ntot, nloc, order, pos, vel, mass, rho, pres, cs, h, wcut, nbf, b, nnz, offsets, &
                         indices, alpha, beta, eps, rcond_min, nu, eta, vswitch, cdamp, acc, drho, de, divv, db, &
                         divb, snn, vrel, nneigh, nfall, nfail, lstab)
  use gpm_kinds, only: dp, i4, i8
  use gpm_gpm, only: gpm_hydro
  implicit none
  integer, intent(in) :: ndim, ntot, nloc, order, nbf, vswitch
  integer(i8), intent(in) :: nnz
  real(dp), intent(in) :: pos(ndim, ntot), vel(ndim, ntot), mass(ntot), rho(ntot), pres(ntot), cs(ntot), h(ntot)
  real(dp), intent(in) :: wcut, b(nbf, ntot)
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz)
  real(dp), intent(in) :: alpha, beta, eps, rcond_min, nu, eta, cdamp
  real(dp), intent(in) :: lstab   ! last and optional (default 0): older callers keep their arguments
  !f2py real(dp), optional, intent(in) :: lstab = 0.0
  real(dp), intent(out) :: acc(ndim, nloc), drho(nloc), de(nloc), divv(nloc), snn(nloc), vrel(nloc)
  real(dp), intent(out) :: db(nbf, nloc), divb(nloc)
  integer(i4), intent(out) :: nneigh(nloc)
  integer, intent(out) :: nfall, nfail
  integer(i4), allocatable :: rows(:)
  integer :: i
  allocate (rows(nloc))
  rows = [(i, i = 1, nloc)]
  call gpm_hydro(ndim, ntot, nloc, order, pos, vel, mass, rho, pres, cs, h, wcut, nbf, b, nnz, offsets, indices, &
                 nloc, rows, alpha, beta, eps, rcond_min, nu, eta, vswitch, cdamp, lstab, acc, drho, de, divv, db, &
                 divb, snn, vrel, nneigh, nfall, nfail)
end subroutine gpm_hydro_api

!> gpm_hydro_api for the local particles rows(1:nrow) only (1-based; compact outputs)
subroutine gpm_hydro_rows_api(ndim, ntot, nloc, order, pos, vel, mass, rho, pres, cs, h, wcut, nbf, b, nnz, &
                              offsets, indices, nrow, rows, alpha, beta, eps, rcond_min, nu, eta, vswitch, cdamp, &
                              acc, drho, de, divv, db, divb, snn, vrel, nneigh, nfall, nfail, lstab)
  use gpm_kinds, only: dp, i4, i8
  use gpm_gpm, only: gpm_hydro
  implicit none
  integer, intent(in) :: ndim, ntot, nloc, order, nbf, vswitch, nrow
  integer(i4), intent(in) :: rows(nrow)
  integer(i8), intent(in) :: nnz
  real(dp), intent(in) :: pos(ndim, ntot), vel(ndim, ntot), mass(ntot), rho(ntot), pres(ntot), cs(ntot), h(ntot)
  real(dp), intent(in) :: wcut, b(nbf, ntot)
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz)
  real(dp), intent(in) :: alpha, beta, eps, rcond_min, nu, eta, cdamp
  real(dp), intent(in) :: lstab   ! last and optional (default 0): older callers keep their arguments
  !f2py real(dp), optional, intent(in) :: lstab = 0.0
  real(dp), intent(out) :: acc(ndim, nrow), drho(nrow), de(nrow), divv(nrow), snn(nrow), vrel(nrow)
  real(dp), intent(out) :: db(nbf, nrow), divb(nrow)
  integer(i4), intent(out) :: nneigh(nrow)
  integer, intent(out) :: nfall, nfail
  call gpm_hydro(ndim, ntot, nloc, order, pos, vel, mass, rho, pres, cs, h, wcut, nbf, b, nnz, offsets, indices, &
                 nrow, rows, alpha, beta, eps, rcond_min, nu, eta, vswitch, cdamp, lstab, acc, drho, de, divv, db, &
                 divb, snn, vrel, nneigh, nfall, nfail)
end subroutine gpm_hydro_rows_api

subroutine sph_density_api(ndim, ntot, nloc, pos, mass, h, nnz, offsets, indices, rho, nneigh)
  use gpm_kinds, only: dp, i4, i8
  use gpm_sph, only: sph_density
  implicit none
  integer, intent(in) :: ndim, ntot, nloc
  integer(i8), intent(in) :: nnz
  real(dp), intent(in) :: pos(ndim, ntot), mass(ntot), h(ntot)
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz)
  real(dp), intent(out) :: rho(nloc)
  integer(i4), intent(out) :: nneigh(nloc)
  call sph_density(ndim, ntot, nloc, pos, mass, h, nnz, offsets, indices, rho, nneigh)
end subroutine sph_density_api

subroutine sph_forces_api(ndim, ntot, nloc, pos, vel, mass, rho, pres, cs, h, nnz, offsets, indices, &
                          alpha, beta, acc, de, snn, vrel)
  use gpm_kinds, only: dp, i4, i8
  use gpm_sph, only: sph_forces
  implicit none
  integer, intent(in) :: ndim, ntot, nloc
  integer(i8), intent(in) :: nnz
  real(dp), intent(in) :: pos(ndim, ntot), vel(ndim, ntot), mass(ntot), rho(ntot), pres(ntot), cs(ntot), h(ntot)
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz)
  real(dp), intent(in) :: alpha, beta
  real(dp), intent(out) :: acc(ndim, nloc), de(nloc), snn(nloc), vrel(nloc)
  call sph_forces(ndim, ntot, nloc, pos, vel, mass, rho, pres, cs, h, nnz, offsets, indices, &
                  alpha, beta, acc, de, snn, vrel)
end subroutine sph_forces_api

!> gpm_operators (fortran/gpm.f90) of the local particles; with nf > 0 also the gradients
!> grad(d, e, k) = d f_e/d x_d of the fields f through the same operators (nf = 0: none)
subroutine gpm_operators_api(ndim, ntot, nloc, order, pos, mass, h, wcut, nnz, offsets, indices, rcond_min, &
                             nbo, nf, f, bop, nfall, nfail, grad)
  use gpm_kinds, only: dp, i4, i8
  use gpm_gpm, only: gpm_operators
  implicit none
  integer, intent(in) :: ndim, ntot, nloc, order, nbo, nf
  integer(i8), intent(in) :: nnz
  real(dp), intent(in) :: pos(ndim, ntot), mass(ntot), h(ntot), wcut, rcond_min, f(nf, ntot)
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz)
  real(dp), intent(out) :: bop(nbo, ndim, nloc), grad(ndim, nf, nloc)
  integer, intent(out) :: nfall, nfail
  integer(i4), allocatable :: rows(:)
  integer :: i
  allocate (rows(nloc))
  rows = [(i, i = 1, nloc)]
  call gpm_operators(ndim, ntot, nloc, order, pos, mass, h, wcut, nnz, offsets, indices, nloc, rows, rcond_min, &
                     nbo, bop, nfall, nfail, nf, f, grad)
end subroutine gpm_operators_api

!> gpm_operators_api for the local particles rows(1:nrow) only (1-based; compact outputs)
subroutine gpm_operators_rows_api(ndim, ntot, nloc, order, pos, mass, h, wcut, nnz, offsets, indices, nrow, rows, &
                                  rcond_min, nbo, nf, f, bop, nfall, nfail, grad)
  use gpm_kinds, only: dp, i4, i8
  use gpm_gpm, only: gpm_operators
  implicit none
  integer, intent(in) :: ndim, ntot, nloc, order, nbo, nrow, nf
  integer(i8), intent(in) :: nnz
  real(dp), intent(in) :: pos(ndim, ntot), mass(ntot), h(ntot), wcut, rcond_min, f(nf, ntot)
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz), rows(nrow)
  real(dp), intent(out) :: bop(nbo, ndim, nrow), grad(ndim, nf, nrow)
  integer, intent(out) :: nfall, nfail
  call gpm_operators(ndim, ntot, nloc, order, pos, mass, h, wcut, nnz, offsets, indices, nrow, rows, rcond_min, &
                     nbo, bop, nfall, nfail, nf, f, grad)
end subroutine gpm_operators_rows_api

subroutine gpm_hydro_conservative_api(ndim, ntot, nloc, order, pos, vel, mass, rho, pres, cs, h, wcut, nbo, bop, &
                                      nbf, b, nlam, lam, ngv, gv, nnz, offsets, indices, alpha, beta, eps, acc, &
                                      drho, de, divv, db, divb, snn, vrel, nneigh)
  use gpm_kinds, only: dp, i4, i8
  use gpm_gpm, only: gpm_hydro_conservative
  implicit none
  integer, intent(in) :: ndim, ntot, nloc, order, nbo, nbf, nlam, ngv
  integer(i8), intent(in) :: nnz
  real(dp), intent(in) :: pos(ndim, ntot), vel(ndim, ntot), mass(ntot), rho(ntot), pres(ntot), cs(ntot), h(ntot)
  real(dp), intent(in) :: wcut, bop(nbo, ndim, ntot), b(nbf, ntot), lam(nlam, ntot), gv(ngv, ntot)
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz)
  real(dp), intent(in) :: alpha, beta, eps
  real(dp), intent(out) :: acc(ndim, nloc), drho(nloc), de(nloc), divv(nloc), snn(nloc), vrel(nloc)
  real(dp), intent(out) :: db(nbf, nloc), divb(nloc)
  integer(i4), intent(out) :: nneigh(nloc)
  integer(i4), allocatable :: rows(:)
  integer :: i
  allocate (rows(nloc))
  rows = [(i, i = 1, nloc)]
  call gpm_hydro_conservative(ndim, ntot, nloc, order, pos, vel, mass, rho, pres, cs, h, wcut, nbo, bop, &
                              nbf, b, nlam, lam, ngv, gv, nnz, offsets, indices, nloc, rows, alpha, beta, eps, acc, &
                              drho, de, divv, db, divb, snn, vrel, nneigh)
end subroutine gpm_hydro_conservative_api

!> gpm_hydro_conservative_api for the local particles rows(1:nrow) only (1-based; compact outputs)
subroutine gpm_hydro_conservative_rows_api(ndim, ntot, nloc, order, pos, vel, mass, rho, pres, cs, h, wcut, nbo, &
                                           bop, nbf, b, nlam, lam, ngv, gv, nnz, offsets, indices, nrow, rows, &
                                           alpha, beta, eps, acc, drho, de, divv, db, divb, snn, vrel, nneigh)
  use gpm_kinds, only: dp, i4, i8
  use gpm_gpm, only: gpm_hydro_conservative
  implicit none
  integer, intent(in) :: ndim, ntot, nloc, order, nbo, nbf, nlam, ngv, nrow
  integer(i4), intent(in) :: rows(nrow)
  integer(i8), intent(in) :: nnz
  real(dp), intent(in) :: pos(ndim, ntot), vel(ndim, ntot), mass(ntot), rho(ntot), pres(ntot), cs(ntot), h(ntot)
  real(dp), intent(in) :: wcut, bop(nbo, ndim, ntot), b(nbf, ntot), lam(nlam, ntot), gv(ngv, ntot)
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz)
  real(dp), intent(in) :: alpha, beta, eps
  real(dp), intent(out) :: acc(ndim, nrow), drho(nrow), de(nrow), divv(nrow), snn(nrow), vrel(nrow)
  real(dp), intent(out) :: db(nbf, nrow), divb(nrow)
  integer(i4), intent(out) :: nneigh(nrow)
  call gpm_hydro_conservative(ndim, ntot, nloc, order, pos, vel, mass, rho, pres, cs, h, wcut, nbo, bop, &
                              nbf, b, nlam, lam, ngv, gv, nnz, offsets, indices, nrow, rows, alpha, beta, eps, acc, &
                              drho, de, divv, db, divb, snn, vrel, nneigh)
end subroutine gpm_hydro_conservative_rows_api

subroutine gpm_balance_residual_api(ndim, ntot, nloc, order, pos, mass, rho, h, wcut, nbo, bop, nnz, offsets, &
                                    indices, res)
  use gpm_kinds, only: dp, i4, i8
  use gpm_gpm, only: gpm_balance_residual
  implicit none
  integer, intent(in) :: ndim, ntot, nloc, order, nbo
  integer(i8), intent(in) :: nnz
  real(dp), intent(in) :: pos(ndim, ntot), mass(ntot), rho(ntot), h(ntot), wcut, bop(nbo, ndim, ntot)
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz)
  real(dp), intent(out) :: res(ndim, nloc)
  call gpm_balance_residual(ndim, ntot, nloc, order, pos, mass, rho, h, wcut, nbo, bop, nnz, offsets, indices, res)
end subroutine gpm_balance_residual_api

subroutine gpm_balance_weights_api(ndim, ntot, nloc, pos, mass, rho, h, nnz, offsets, indices, s, diag)
  use gpm_kinds, only: dp, i4, i8
  use gpm_gpm, only: gpm_balance_weights
  implicit none
  integer, intent(in) :: ndim, ntot, nloc
  integer(i8), intent(in) :: nnz
  real(dp), intent(in) :: pos(ndim, ntot), mass(ntot), rho(ntot), h(ntot)
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz)
  real(dp), intent(out) :: s(nnz), diag(nloc)
  call gpm_balance_weights(ndim, ntot, nloc, pos, mass, rho, h, nnz, offsets, indices, s, diag)
end subroutine gpm_balance_weights_api

subroutine gpm_balance_apply_api(ntot, nloc, nc, x, nnz, s, offsets, indices, y)
  use gpm_kinds, only: dp, i4, i8
  use gpm_gpm, only: gpm_balance_apply
  implicit none
  integer, intent(in) :: ntot, nloc, nc
  integer(i8), intent(in) :: nnz
  real(dp), intent(in) :: x(nc, ntot), s(nnz)
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz)
  real(dp), intent(out) :: y(nc, nloc)
  call gpm_balance_apply(ntot, nloc, nc, x, nnz, s, offsets, indices, y)
end subroutine gpm_balance_apply_api

! The pre-issue-13 fits (module gpm_gpm_ref), callable only so that benchmarks/bench_fits.py and
! the tests compare the fast kernels with them in one process; same arguments as above.
subroutine gpm_fit_ref_api(ndim, ntot, nloc, order, pos, mass, h, wcut, nf, f, nnz, offsets, indices, &
                           rcond_min, value, grad, lap, nfall, nfail)
  use gpm_kinds, only: dp, i4, i8
  use gpm_gpm_ref, only: gpm_fit_fields_ref
  implicit none
  integer, intent(in) :: ndim, ntot, nloc, order, nf
  integer(i8), intent(in) :: nnz
  real(dp), intent(in) :: pos(ndim, ntot), mass(ntot), h(ntot), wcut, f(nf, ntot), rcond_min
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz)
  real(dp), intent(out) :: value(nf, nloc), grad(ndim, nf, nloc), lap(nf, nloc)
  integer, intent(out) :: nfall, nfail
  call gpm_fit_fields_ref(ndim, ntot, nloc, order, pos, mass, h, wcut, nf, f, nnz, offsets, indices, &
                          rcond_min, value, grad, lap, nfall, nfail)
end subroutine gpm_fit_ref_api

subroutine gpm_hydro_ref_api(ndim, ntot, nloc, order, pos, vel, mass, rho, pres, cs, h, wcut, nnz, offsets, &
                             indices, alpha, beta, eps, rcond_min, acc, drho, de, divv, snn, vrel, nneigh, nfall, nfail)
  use gpm_kinds, only: dp, i4, i8
  use gpm_gpm_ref, only: gpm_hydro_ref
  implicit none
  integer, intent(in) :: ndim, ntot, nloc, order
  integer(i8), intent(in) :: nnz
  real(dp), intent(in) :: pos(ndim, ntot), vel(ndim, ntot), mass(ntot), rho(ntot), pres(ntot), cs(ntot), h(ntot)
  real(dp), intent(in) :: wcut
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz)
  real(dp), intent(in) :: alpha, beta, eps, rcond_min
  real(dp), intent(out) :: acc(ndim, nloc), drho(nloc), de(nloc), divv(nloc), snn(nloc), vrel(nloc)
  integer(i4), intent(out) :: nneigh(nloc)
  integer, intent(out) :: nfall, nfail
  call gpm_hydro_ref(ndim, ntot, nloc, order, pos, vel, mass, rho, pres, cs, h, wcut, nnz, offsets, indices, &
                     alpha, beta, eps, rcond_min, acc, drho, de, divv, snn, vrel, nneigh, nfall, nfail)
end subroutine gpm_hydro_ref_api

subroutine gpm_operators_ref_api(ndim, ntot, nloc, order, pos, mass, h, wcut, nnz, offsets, indices, rcond_min, &
                                 nbo, bop, nfall, nfail)
  use gpm_kinds, only: dp, i4, i8
  use gpm_gpm_ref, only: gpm_operators_ref
  implicit none
  integer, intent(in) :: ndim, ntot, nloc, order, nbo
  integer(i8), intent(in) :: nnz
  real(dp), intent(in) :: pos(ndim, ntot), mass(ntot), h(ntot), wcut, rcond_min
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz)
  real(dp), intent(out) :: bop(nbo, ndim, nloc)
  integer, intent(out) :: nfall, nfail
  call gpm_operators_ref(ndim, ntot, nloc, order, pos, mass, h, wcut, nnz, offsets, indices, rcond_min, &
                         nbo, bop, nfall, nfail)
end subroutine gpm_operators_ref_api

subroutine gpm_hydro_conservative_ref_api(ndim, ntot, nloc, order, pos, vel, mass, rho, pres, cs, h, wcut, nbo, bop, &
                                      nnz, offsets, indices, alpha, beta, eps, acc, drho, de, divv, snn, &
                                      vrel, nneigh)
  use gpm_kinds, only: dp, i4, i8
  use gpm_gpm_ref, only: gpm_hydro_conservative_ref
  implicit none
  integer, intent(in) :: ndim, ntot, nloc, order, nbo
  integer(i8), intent(in) :: nnz
  real(dp), intent(in) :: pos(ndim, ntot), vel(ndim, ntot), mass(ntot), rho(ntot), pres(ntot), cs(ntot), h(ntot)
  real(dp), intent(in) :: wcut, bop(nbo, ndim, ntot)
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz)
  real(dp), intent(in) :: alpha, beta, eps
  real(dp), intent(out) :: acc(ndim, nloc), drho(nloc), de(nloc), divv(nloc), snn(nloc), vrel(nloc)
  integer(i4), intent(out) :: nneigh(nloc)
  call gpm_hydro_conservative_ref(ndim, ntot, nloc, order, pos, vel, mass, rho, pres, cs, h, wcut, nbo, bop, &
                              nnz, offsets, indices, alpha, beta, eps, acc, drho, de, divv, snn, vrel, nneigh)
end subroutine gpm_hydro_conservative_ref_api

!> Integer chunk sums of the reproducible global sums (gpmtree.parallel.reduce, fortran/reduce.f90).
subroutine exact_chunks_api(n, k, levels, bits, x, e, out)
  use gpm_kinds, only: dp, i8
  use gpm_reduce, only: exact_chunks
  implicit none
  integer, intent(in) :: n, k, levels, bits
  real(dp), intent(in) :: x(n, k)
  integer(i8), intent(in) :: e(k)
  integer(i8), intent(out) :: out(levels, k)
  call exact_chunks(n, k, levels, bits, x, e, out)
end subroutine exact_chunks_api

subroutine gpm_pair_vectors_api(ndim, ntot, nloc, order, pos, mass, rho, h, wcut, nbo, bop, nnz, offsets, &
                                indices, gkj, ajk, gsum)
  use gpm_kinds, only: dp, i4, i8
  use gpm_gpm, only: gpm_pair_vectors
  implicit none
  integer, intent(in) :: ndim, ntot, nloc, order, nbo
  integer(i8), intent(in) :: nnz
  real(dp), intent(in) :: pos(ndim, ntot), mass(ntot), rho(ntot), h(ntot), wcut, bop(nbo, ndim, ntot)
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz)
  real(dp), intent(out) :: gkj(ndim, nnz), ajk(ndim, nnz), gsum(ndim, nloc)
  call gpm_pair_vectors(ndim, ntot, nloc, order, pos, mass, rho, h, wcut, nbo, bop, nnz, offsets, indices, &
                        gkj, ajk, gsum)
end subroutine gpm_pair_vectors_api

subroutine gpm_pair_divergence_api(ndim, ntot, nloc, nnz, gkj, offsets, indices, u, div)
  use gpm_kinds, only: dp, i4, i8
  use gpm_gpm, only: gpm_pair_divergence
  implicit none
  integer, intent(in) :: ndim, ntot, nloc
  integer(i8), intent(in) :: nnz
  real(dp), intent(in) :: gkj(ndim, nnz), u(ndim, ntot)
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz)
  real(dp), intent(out) :: div(nloc)
  call gpm_pair_divergence(ndim, ntot, nloc, nnz, gkj, offsets, indices, u, div)
end subroutine gpm_pair_divergence_api

subroutine gpm_pair_adjoint_api(ndim, ntot, nloc, nnz, ajk, gsum, offsets, indices, psi, w)
  use gpm_kinds, only: dp, i4, i8
  use gpm_gpm, only: gpm_pair_adjoint
  implicit none
  integer, intent(in) :: ndim, ntot, nloc
  integer(i8), intent(in) :: nnz
  real(dp), intent(in) :: ajk(ndim, nnz), gsum(ndim, nloc), psi(ntot)
  integer(i8), intent(in) :: offsets(nloc + 1)
  integer(i4), intent(in) :: indices(nnz)
  real(dp), intent(out) :: w(ndim, nloc)
  call gpm_pair_adjoint(ndim, ntot, nloc, nnz, ajk, gsum, offsets, indices, psi, w)
end subroutine gpm_pair_adjoint_api
