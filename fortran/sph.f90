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
!> sph_mhd_forces adds ideal SPMHD (Price & Monaghan 2005) on the same pairs and Wbar.
module gpm_sph
  use gpm_kinds, only: dp, i4, i8
  use gpm_kernels, only: cubic_w, cubic_dw, cubic_sigma
  implicit none
  private
  public :: sph_density, sph_forces, sph_mhd_forces

  real(dp), parameter :: fourpi = 4.0_dp*3.14159265358979323846_dp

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

  ! ------------------------------------------------------------------------------------------
  ! SPMHD: the standard conservative smoothed particle MHD on the same pairs and kernel average
  ! ------------------------------------------------------------------------------------------

  !> Ideal SPMHD (Price & Monaghan 2005, MNRAS 364, 384, "PM05"; Price 2012, JCP 231, 759, its
  !> SPMHD part, "P12"; as in Phantom's src/main/force.F90) over the symmetric list, Gaussian units.
  !> b(ndim, ntot) is the magnetic field (as vel); grad_i Wbar_ij = g_ij (x_i - x_j), the same
  !> kernel average and pair set as sph_forces (r < max(H_i, H_j), coincident pairs skipped).
  !> Magnetic stress M = (b b^T - |b|^2/2 I)/(4 pi), total stress S = -P I + M.
  !>   dv_i/dt = sum_j m_j (S_i/rho_i^2 + S_j/rho_j^2) . grad_i Wbar_ij - viscosity (as sph_forces)
  !>           [- b_i/(4 pi) sum_j m_j (b_i/rho_i^2 + b_j/rho_j^2) . grad_i Wbar_ij   if borve = 1]
  !>   db_i/dt = -(1/rho_i) sum_j m_j [ v_ij (b_i . grad_i Wbar_ij) - b_i (v_ij . grad_i Wbar_ij) ]
  !>   divb_i  = -(1/rho_i) sum_j m_j (b_i - b_j) . grad_i Wbar_ij        (difference form)
  !>   de_i/dt: exactly sph_forces' (B7 with Pi_ij; the magnetic energy lives in b)
  !> with v_ij = v_i - v_j.  The momentum sum is PM05's (and P12's) conservative stress form
  !> with the kernel average in place of the two kernels W(h_i), W(h_j) (no grad-h terms:
  !> fixed H).  The induction equation is their "B" form; it equals Phantom's B/rho form
  !> d(b/rho)/dt = -(1/rho^2) sum_j m_j v_ij (b_i . grad W) combined with the continuity sum
  !> d rho_i/dt = sum_j m_j v_ij . grad_i Wbar_ij.  The optional source-term subtraction is Borve,
  !> Omang & Trulsen (2001, ApJ 561, 82), in Phantom's form (fsum -= B_i divBsymm, there blended in
  !> by plasma beta; here a switch): it removes the b (div b)/rho part of the magnetic force, so the
  !> force of a uniform b is that of the isotropic pressure |b|^2/(8 pi) alone (no tension along b,
  !> hence no tensile clumping), at the price of exact momentum and energy conservation.
  !> Conservation (borve = 0): every pair term of m_i dv_i/dt is antisymmetric, so sum_i m_i dv_i/dt
  !> = 0 to round-off; sum_i m_i [v_i . dv_i/dt + de_i/dt + d/dt(|b_i|^2/(8 pi rho_i))] = 0 to
  !> round-off when d rho_i/dt is the Wbar continuity sum above (the density summed with W(H_i)
  !> has a different rate unless H_i = H_j; tests/unit/test_spmhd.py).
  !> With b = 0 acc, de, snn, vrel equal sph_forces' bit for bit: the hydrodynamic sums are
  !> formed in the same order and the magnetic ones are accumulated apart and added at the end.
  subroutine sph_mhd_forces(ndim, ntot, nloc, pos, vel, mass, rho, pres, cs, h, b, nnz, offsets, indices, &
                            alpha, beta, borve, acc, de, db, divb, snn, vrel)
    integer, intent(in) :: ndim, ntot, nloc
    integer(i8), intent(in) :: nnz
    real(dp), intent(in) :: pos(ndim, ntot), vel(ndim, ntot), mass(ntot), rho(ntot), pres(ntot), cs(ntot), h(ntot)
    real(dp), intent(in) :: b(ndim, ntot)
    integer(i8), intent(in) :: offsets(nloc + 1)
    integer(i4), intent(in) :: indices(nnz)
    real(dp), intent(in) :: alpha, beta
    integer, intent(in) :: borve                 !< 1: subtract b_i (div b)_i/rho_i (Borve et al. 2001)
    real(dp), intent(out) :: acc(ndim, nloc), de(nloc), db(ndim, nloc), divb(nloc), snn(nloc), vrel(nloc)
    integer(i8) :: k
    integer :: i, j
    real(dp) :: dx(3), dv(3), r2, r, hi, hj, sig, gi, gj, g, pterm, vdotr, hm, mu, pij, r2min, vr
    real(dp) :: amag(3), dbi(3), bi(3), bj(3), ri2, rj2, b2i, b2j, bidx, bjdx, mg, dsum, bsym

    sig = cubic_sigma(ndim)
    do i = 1, nloc
      hi = h(i)
      acc(:, i) = 0.0_dp
      de(i) = 0.0_dp
      r2min = huge(1.0_dp)
      vr = 0.0_dp
      amag = 0.0_dp
      dbi = 0.0_dp
      dsum = 0.0_dp
      bsym = 0.0_dp
      bi(1:ndim) = b(:, i)
      b2i = sum(bi(1:ndim)**2)
      ri2 = 1.0_dp/rho(i)**2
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
        ! hydrodynamics: the statements of sph_forces, in its order
        gi = 0.0_dp
        gj = 0.0_dp
        if (r < hi) gi = sig*cubic_dw(r/hi)/hi**(ndim + 1)
        if (r < hj) gj = sig*cubic_dw(r/hj)/hj**(ndim + 1)
        g = 0.5_dp*(gi + gj)/r           ! grad_i Wbar = g * (x_i - x_j)
        vdotr = sum(dv(1:ndim)*dx(1:ndim))
        pij = 0.0_dp
        if (vdotr < 0.0_dp) then
          hm = 0.25_dp*(hi + hj)
          mu = hm*vdotr/(r2 + 0.01_dp*hm*hm)
          pij = (-alpha*0.5_dp*(cs(i) + cs(j))*mu + beta*mu*mu)/(0.5_dp*(rho(i) + rho(j)))
        end if
        pterm = mass(j)*(pres(i)/rho(i)**2 + pres(j)/rho(j)**2 + pij)*g
        acc(:, i) = acc(:, i) - pterm*dx(1:ndim)
        de(i) = de(i) + 0.5_dp*pterm*vdotr
        ! magnetism: 4 pi M . grad Wbar = g [b (b . dx) - |b|^2/2 dx], summed without 1/(4 pi)
        bj(1:ndim) = b(:, j)
        b2j = sum(bj(1:ndim)**2)
        rj2 = 1.0_dp/rho(j)**2
        bidx = sum(bi(1:ndim)*dx(1:ndim))
        bjdx = sum(bj(1:ndim)*dx(1:ndim))
        mg = mass(j)*g
        amag(1:ndim) = amag(1:ndim) + mg*(ri2*(bi(1:ndim)*bidx - 0.5_dp*b2i*dx(1:ndim)) &
                                          + rj2*(bj(1:ndim)*bjdx - 0.5_dp*b2j*dx(1:ndim)))
        bsym = bsym + mg*(ri2*bidx + rj2*bjdx)
        dbi(1:ndim) = dbi(1:ndim) + mg*(dv(1:ndim)*bidx - bi(1:ndim)*vdotr)
        dsum = dsum + mg*(bidx - bjdx)
      end do
      if (borve == 1) amag(1:ndim) = amag(1:ndim) - bi(1:ndim)*bsym
      acc(:, i) = acc(:, i) + amag(1:ndim)/fourpi
      db(:, i) = -dbi(1:ndim)/rho(i)
      divb(i) = -dsum/rho(i)
      snn(i) = merge(sqrt(r2min), hi, r2min < huge(1.0_dp))
      vrel(i) = vr
    end do
  end subroutine sph_mhd_forces

end module gpm_sph
