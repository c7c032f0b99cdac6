!> Kind parameters used everywhere in tapdem.
!> They are the iso_c_binding kinds, so f2py maps them without guessing (docs/architecture.md, "Build and f2py facts" 1).
module tapdem_kinds
  use, intrinsic :: iso_c_binding, only: c_double, c_int, c_int64_t
  implicit none
  private
  public :: dp, ip, i8

  integer, parameter :: dp = c_double    !< reals: IEEE binary64
  integer, parameter :: ip = c_int       !< default integers
  integer, parameter :: i8 = c_int64_t   !< step counters
end module tapdem_kinds
