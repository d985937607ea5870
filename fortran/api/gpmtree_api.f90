subroutine api_version(v)
  implicit none
  integer, intent(out) :: v
  v = 1
end subroutine api_version
