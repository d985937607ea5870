!> Kind parameters used by every gpmtree kernel.
module gpm_kinds
  use, intrinsic :: iso_fortran_env, only: real64, int32, int64
  implicit none
  private
  integer, parameter, public :: dp = real64   !< all floating point is double precision
  integer, parameter, public :: i4 = int32    !< particle indices
  integer, parameter, public :: i8 = int64    !< CSR offsets, space-filling-curve keys
end module gpm_kinds
