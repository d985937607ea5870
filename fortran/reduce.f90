!> The integer chunks of gpmtree.parallel.reduce's reproducible sums (see its docstring): each
!> value, scaled by 2**-e of its column, is cut into `levels` integers of `bits` bits, and each
!> level's integers are summed exactly in 64-bit integers.  The rounding is to nearest, ties to
!> even (the default mode's (r + 1.5 2**52) - 1.5 2**52, valid for |r| < 2**51; `bits` <= 32
!> keeps |r| < 2**32), the same as numpy's rint, so the chunks and hence every sum are those of
!> the numpy reference bit for bit.  The build must not reassociate floating-point sums (no
!> -ffast-math).
module gpm_reduce
  use gpm_kinds, only: dp, i8
  implicit none
  private
  public :: exact_chunks

contains

  !> out(l, c) = sum_i q_l(x(i, c)), q_l the l-th chunk of x(i, c) 2**-e(c); needs |x| < 2**e(c).
  !> A value whose scaled form would be subnormal has chunks 0 at every level either way (it lies
  !> below the last level's grid), so one multiplication by 2**(bits - e) replaces the two
  !> power-of-two scalings whenever that factor is a normal number.
  pure subroutine exact_chunks(n, k, levels, bits, x, e, out)
    integer, intent(in) :: n, k, levels, bits
    real(dp), intent(in) :: x(n, k)
    integer(i8), intent(in) :: e(k)
    integer(i8), intent(out) :: out(levels, k)
    real(dp), parameter :: magic = 1.5_dp*2.0_dp**52
    integer :: i, c, l, p
    real(dp) :: r, q, f, step
    integer(i8) :: acc(levels)

    step = scale(1.0_dp, bits)
    do c = 1, k
      acc = 0_i8
      p = bits - int(e(c))
      f = 0.0_dp
      if (p < maxexponent(1.0_dp) .and. p >= minexponent(1.0_dp)) f = scale(1.0_dp, p)
      do i = 1, n
        if (f > 0.0_dp) then
          r = x(i, c)*f
        else
          r = scale(scale(x(i, c), -int(e(c))), bits)
        end if
        do l = 1, levels
          q = (r + magic) - magic
          acc(l) = acc(l) + int(q, i8)
          r = (r - q)*step
        end do
      end do
      out(:, c) = acc
    end do
  end subroutine exact_chunks

end module gpm_reduce
