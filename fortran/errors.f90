!> Status codes and the last error message. Library code never stops the process:
!> a routine that fails sets a status code and a message, and returns.
module tapdem_errors
  use tapdem_kinds, only: ip
  implicit none
  private
  public :: TAPDEM_OK, TAPDEM_ERR_PARSE, TAPDEM_ERR_VALUE, TAPDEM_ERR_STATE, &
            TAPDEM_ERR_NUMERIC, TAPDEM_ERR_IO, TAPDEM_ERR_ALLOC, MSG_LEN
  public :: set_error, clear_error, last_error

  integer(ip), parameter :: TAPDEM_OK = 0           !< success
  integer(ip), parameter :: TAPDEM_ERR_PARSE = 1    !< a namelist record could not be read (message names the line)
  integer(ip), parameter :: TAPDEM_ERR_VALUE = 2    !< a parameter is outside its allowed range (message names it)
  integer(ip), parameter :: TAPDEM_ERR_STATE = 3    !< call out of order (e.g. step before setup)
  integer(ip), parameter :: TAPDEM_ERR_NUMERIC = 4  !< numerical blow-up (NaN, runaway overlap, lost particle)
  integer(ip), parameter :: TAPDEM_ERR_IO = 5       !< file could not be opened or read
  integer(ip), parameter :: TAPDEM_ERR_ALLOC = 6    !< memory could not be allocated
  integer, parameter :: MSG_LEN = 1024

  character(len=MSG_LEN), save :: message = ''

contains

  !> Record an error: returns the code so callers can write `ierr = set_error(...)`.
  subroutine set_error(ierr, code, text)
    integer(ip), intent(out) :: ierr
    integer(ip), intent(in) :: code
    character(len=*), intent(in) :: text
    ierr = code
    message = text
  end subroutine set_error

  subroutine clear_error()
    message = ''
  end subroutine clear_error

  function last_error() result(text)
    character(len=MSG_LEN) :: text
    text = message
  end function last_error
end module tapdem_errors
