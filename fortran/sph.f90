!> Reference SPH (Maron & Howes 2003, appendix B; Monaghan 1992) on the same tree and lists.
!>
!> Kernel: cubic spline with support radius H (gpm_kernels).  Density by summation (B2) over
!> the gather sphere r < H_i (self included).  Forces and heating in the symmetrised forms B3
!> and B7 with the kernel average Wbar_ij = (W(r, H_i) + W(r, H_j))/2 (Hernquist & Katz 1989),
!> which makes every pair term antisymmetric, so momentum and total energy are conserved to
!> round-off; it needs the symmetric list r < max(H_i, H_j).  Artificial viscosity B4-B5 with
!> Monaghan's smoothing length hm = H/2, hm_ij = (hm_i + hm_j)/2, and, where the paper's B5
!> prints c_ab = (gamma P_a/rho_a + gamma P_b/rho_b)/2 (an average of c^2, a slip), the mean
!> sound speed c_ab = (c_a + c_b)/2.  The heating B7 includes Pi_ij so that the viscous
!> dissipation returns to the internal energy (B7 as printed omits it):
!>   dv_i/dt = -sum_j m_j (P_i/rho_i^2 + P_j/rho_j^2 + Pi_ij) grad_i Wbar_ij
!>   de_i/dt = 1/2 sum_j m_j (P_i/rho_i^2 + P_j/rho_j^2 + Pi_ij) (v_i - v_j).grad_i Wbar_ij
module gpm_sph
  use gpm_kinds, only: dp, i4, i8
  use gpm_kernels, only: cubic_w, cubic_dw, cubic_sigma
  implicit none
  private
  public :: sph_density, sph_forces

contains

  !> rho_i = sum_j m_j W(r_ij, H_i) over the gather list (B2); nneigh excludes self.
  subroutine sph_density(ndim, ntot, nloc, pos, mass, h, nnz, offsets, indices, rho, nneigh)
    integer, intent(in) :: ndim, ntot, nloc
    integer(i8), intent(in) :: nnz
    real(dp), intent(in) :: pos(ndim, ntot), mass(ntot), h(ntot)
    integer(i8), intent(in) :: offsets(nloc + 1)
    integer(i4), intent(in) :: indices(nnz)
    real(dp), intent(out) :: rho(nloc)
    integer(i4), intent(out) :: nneigh(nloc)
    integer(i8) :: k
    integer :: i, j
    real(dp) :: r2, hi, s, sig

    sig = cubic_sigma(ndim)
    do i = 1, nloc
      hi = h(i)
      s = 0.0_dp
      nneigh(i) = 0
      do k = offsets(i) + 1, offsets(i + 1)
        j = indices(k) + 1
        r2 = sum((pos(:, j) - pos(:, i))**2)
        if (r2 >= hi*hi) cycle
        s = s + mass(j)*cubic_w(sqrt(r2)/hi)
        if (j /= i) nneigh(i) = nneigh(i) + 1
      end do
      rho(i) = s*sig/hi**ndim
    end do
  end subroutine sph_density

  !> Accelerations and heating rates (B3-B5, B7) for the nloc local particles over the
  !> symmetric list; snn/vrel: nearest other particle and the speed relative to it.
  subroutine sph_forces(ndim, ntot, nloc, pos, vel, mass, rho, pres, cs, h, nnz, offsets, indices, &
                        alpha, beta, acc, de, snn, vrel)
    integer, intent(in) :: ndim, ntot, nloc
    integer(i8), intent(in) :: nnz
    real(dp), intent(in) :: pos(ndim, ntot), vel(ndim, ntot), mass(ntot), rho(ntot), pres(ntot), cs(ntot), h(ntot)
    integer(i8), intent(in) :: offsets(nloc + 1)
    integer(i4), intent(in) :: indices(nnz)
    real(dp), intent(in) :: alpha, beta
    real(dp), intent(out) :: acc(ndim, nloc), de(nloc), snn(nloc), vrel(nloc)
    integer(i8) :: k
    integer :: i, j
    real(dp) :: dx(3), dv(3), r2, r, hi, hj, sig, gi, gj, g, pterm, vdotr, hm, mu, pij, r2min, vr

    sig = cubic_sigma(ndim)
    do i = 1, nloc
      hi = h(i)
      acc(:, i) = 0.0_dp
      de(i) = 0.0_dp
      r2min = huge(1.0_dp)
      vr = 0.0_dp
      do k = offsets(i) + 1, offsets(i + 1)
        j = indices(k) + 1
        if (j == i) cycle
        dx(1:ndim) = pos(:, i) - pos(:, j)
        r2 = sum(dx(1:ndim)**2)
        hj = h(j)
        if (r2 >= max(hi, hj)**2 .or. r2 <= 0.0_dp) cycle
        r = sqrt(r2)
        dv(1:ndim) = vel(:, i) - vel(:, j)
        if (r2 < r2min) then
          r2min = r2
          vr = sqrt(sum(dv(1:ndim)**2))
        end if
        ! |grad W| / r for each smoothing length: dW/dr = sigma/H^(d+1) dw/dq
        gi = 0.0_dp
        gj = 0.0_dp
        if (r < hi) gi = sig*cubic_dw(r/hi)/hi**(ndim + 1)
        if (r < hj) gj = sig*cubic_dw(r/hj)/hj**(ndim + 1)
        g = 0.5_dp*(gi + gj)/r           ! grad_i Wbar = g * (x_i - x_j)
        vdotr = sum(dv(1:ndim)*dx(1:ndim))
        pij = 0.0_dp
        if (vdotr < 0.0_dp) then
          hm = 0.25_dp*(hi + hj)         ! Monaghan's h = H/2, averaged
          mu = hm*vdotr/(r2 + 0.01_dp*hm*hm)
          pij = (-alpha*0.5_dp*(cs(i) + cs(j))*mu + beta*mu*mu)/(0.5_dp*(rho(i) + rho(j)))
        end if
        pterm = mass(j)*(pres(i)/rho(i)**2 + pres(j)/rho(j)**2 + pij)*g
        acc(:, i) = acc(:, i) - pterm*dx(1:ndim)
        de(i) = de(i) + 0.5_dp*pterm*vdotr
      end do
      snn(i) = merge(sqrt(r2min), hi, r2min < huge(1.0_dp))
      vrel(i) = vr
    end do
  end subroutine sph_forces

end module gpm_sph
