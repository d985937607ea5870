module gpm_kernels
  use gpm_kinds, only: dp
  implicit none
  private
  public :: gauss_w
contains
  pure real(dp) function gauss_w(r2, h) result(w)
    real(dp), intent(in) :: r2, h
    w = exp(-4.0_dp*r2/(h*h))
  end function gauss_w
end module gpm_kernels
