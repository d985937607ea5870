!> Smoothing kernels.
!>
!> * GPM weight (Maron & Howes 2003, eqs. 11-13): a Gaussian exp(-4 r^2/h^2) truncated at r = h,
!>   h being the kernel's support radius (GADGET's SmoothingLength convention).  Its
!>   normalisation cancels in the least-squares fits (it scales both sides of the normal
!>   equations); gauss_norm gives the exact one for the ball truncation in d = 1, 2, 3.
!>   Paper slip: eq. (13) prints N = h^3 pi^(3/2) erf(2)^3 = 5.49 h^3; a Gaussian with exponent
!>   4 r^2/h^2 has the 1-D integral h sqrt(pi)/2 erf(2), so the cube truncation would give
!>   (h sqrt(pi)/2 erf 2)^3 = 0.686 h^3 (the paper lost 1/2^3), and the ball truncation the
!>   code uses is 0.664 h^3.  The fits in gpm.f90 compute the weight inline, optionally minus
!>   e^-4 (scheme.weight = "gaussian_c0") so that it is continuous at r = h.
!> * SPH cubic spline (Monaghan & Lattanzio 1985) in GADGET's support-radius form, q = r/H:
!>   W = sigma_d/H^d * (1 - 6q^2 + 6q^3) for q < 1/2, 2(1-q)^3 for 1/2 <= q < 1, 0 beyond,
!>   sigma_1 = 4/3, sigma_2 = 40/(7 pi), sigma_3 = 8/pi.
module gpm_kernels
  use gpm_kinds, only: dp
  implicit none
  private
  public :: gauss_w, gauss_norm, cubic_w, cubic_dw, cubic_sigma

  real(dp), parameter :: pi = 3.14159265358979323846_dp

contains

  !> Un-normalised GPM weight exp(-4 r^2/h^2) for r^2 < h^2, else 0.
  pure elemental real(dp) function gauss_w(r2, h) result(w)
    real(dp), intent(in) :: r2   !< squared distance
    real(dp), intent(in) :: h    !< support radius
    if (r2 < h*h) then
      w = exp(-4.0_dp*r2/(h*h))
    else
      w = 0.0_dp
    end if
  end function gauss_w

  !> Normalisation N_d of the Gaussian truncated on the ball r < h in d dimensions, so that
  !> the integral of exp(-4 r^2/h^2)/N_d over the ball is 1 (the exact form of eq. 13).
  pure real(dp) function gauss_norm(ndim, h) result(nrm)
    integer, intent(in) :: ndim
    real(dp), intent(in) :: h
    ! radial integrals with a = 4/h^2:  1-D: 2 int_0^h e^{-a r^2} dr = h sqrt(pi)/2 erf(2)
    !  2-D: 2 pi int_0^h r e^{-a r^2} dr = pi h^2/4 (1 - e^{-4})
    !  3-D: 4 pi int_0^h r^2 e^{-a r^2} dr = pi h^3/8 (sqrt(pi)/2 erf(2) ... ) (closed form below)
    select case (ndim)
    case (1)
      nrm = h*sqrt(pi)/2.0_dp*erf(2.0_dp)
    case (2)
      nrm = pi*h*h/4.0_dp*(1.0_dp - exp(-4.0_dp))
    case default
      ! 4 pi/a^{3/2} [ sqrt(pi)/4 erf(2) - 2/2 e^{-4} ] with a^{3/2} = 8/h^3
      nrm = 4.0_dp*pi*h**3/8.0_dp*(sqrt(pi)/4.0_dp*erf(2.0_dp) - exp(-4.0_dp))
    end select
  end function gauss_norm

  pure real(dp) function cubic_sigma(ndim) result(s)
    integer, intent(in) :: ndim
    select case (ndim)
    case (1)
      s = 4.0_dp/3.0_dp
    case (2)
      s = 40.0_dp/(7.0_dp*pi)
    case default
      s = 8.0_dp/pi
    end select
  end function cubic_sigma

  !> Cubic spline W(r, H) without sigma_d/H^d (multiply by cubic_sigma(ndim)/H**ndim).
  pure elemental real(dp) function cubic_w(q) result(w)
    real(dp), intent(in) :: q   !< r/H
    if (q < 0.5_dp) then
      w = 1.0_dp - 6.0_dp*q*q + 6.0_dp*q*q*q
    else if (q < 1.0_dp) then
      w = 2.0_dp*(1.0_dp - q)**3
    else
      w = 0.0_dp
    end if
  end function cubic_w

  !> dW/dq of the cubic spline (same normalisation as cubic_w); dW/dr = cubic_dw/H.
  pure elemental real(dp) function cubic_dw(q) result(dw)
    real(dp), intent(in) :: q
    if (q < 0.5_dp) then
      dw = -12.0_dp*q + 18.0_dp*q*q
    else if (q < 1.0_dp) then
      dw = -6.0_dp*(1.0_dp - q)**2
    else
      dw = 0.0_dp
    end if
  end function cubic_dw

end module gpm_kernels
