!> tapdem-sim: the standalone executable. `tapdem-sim INPUT [name=value ...]` reads a namelist file,
!> applies the overrides (each one a record `&var name=value /` after the file), starts the spheres
!> on a jittered lattice, lets them settle for t2move seconds and runs nrcg taps (tbump + tpour each),
!> stopping early at tmax. Progress goes to standard output; errors to standard error with exit 2.
program tapdem_sim
  use tapdem_kinds, only: dp, ip, i8
  use tapdem_errors, only: TAPDEM_OK, last_error
  use tapdem_params
  use tapdem_namelist_io, only: read_namelist_file
  use tapdem_state, only: dt, time, nstep, n
  use tapdem_protocol, only: setup_simulation, place_on_lattice, release_simulation
  use tapdem_integ2, only: integrate
  use tapdem_boundaries, only: start_tap_motion
  use tapdem_observables, only: kinetic_energy, contact_stats
  use iso_fortran_env, only: output_unit, error_unit
  implicit none

  type(params_t) :: p
  character(len=:), allocatable :: path, overrides, arg
  integer :: nargs, k, alen
  integer(ip) :: ierr, np, tap, dir, npc, nwc
  real(dp), allocatable :: x0(:,:), v0(:,:), r0(:)
  real(dp) :: mo
  integer(i8) :: nsettle, ncycle, ran
  integer(i8) :: c0, c1, crate

  nargs = command_argument_count()
  if (nargs < 1) then
    write(error_unit, '(a)') 'usage: tapdem-sim INPUT [name=value ...]'
    stop 2, quiet=.true.
  end if
  call get_command_argument(1, length=alen)
  allocate(character(len=alen) :: path)
  call get_command_argument(1, path)
  overrides = ''
  do k = 2, nargs
    call get_command_argument(k, length=alen)
    allocate(character(len=alen) :: arg)
    call get_command_argument(k, arg)
    if (index(arg, '=') == 0) then
      write(error_unit, '(a)') 'tapdem-sim: error: override "' // arg // '" is not of the form name=value'
      stop 2, quiet=.true.
    end if
    overrides = overrides // '&var ' // quoted_if_string(arg) // ' /command-line override' // new_line('a')
    deallocate(arg)
  end do

  call read_namelist_file(path, overrides, p, ierr)
  if (ierr /= TAPDEM_OK) call fail()

  np = n_free(p)
  allocate(x0(3, np), v0(3, np), r0(np))
  call place_on_lattice(p, np, x0, r0, p%seed, ierr)
  if (ierr /= TAPDEM_OK) call fail()
  v0 = 0.0_dp
  call setup_simulation(p, np, x0, v0, v0, r0, ierr)
  if (ierr /= TAPDEM_OK) call fail()

  write(output_unit, '(a,a)') 'tapdem-sim: ', path
  write(output_unit, '(a,i0,a,a,a,a,a,f6.3,a,es12.5,a)') '  particles ', n, ', walls ', &
       trim(walls_name(p%lateral_walls)), ', taps ', trim(tapdir_name(p%tap_direction)), ', gamma ', p%gamma, &
       ', dt ', dt, ' s'
  call system_clock(c0, crate)

  nsettle = nint(min(p%settle_time, p%max_time) / dt, i8)
  call integrate(nsettle, ierr)
  if (ierr /= TAPDEM_OK) call fail()
  call report('settled')

  ncycle = ceiling((p%tap_duration + p%relaxation_time) / dt, i8)
  do tap = 1, p%n_taps
    if (time + ncycle * dt > p%max_time * (1.0_dp + 1.0e-12_dp)) then
      write(output_unit, '(a,i0,a)') '  stopping before tap ', tap, ': tmax reached'
      exit
    end if
    dir = p%tap_direction
    if (dir == TAP_ALTERNATING) dir = merge(TAP_VERTICAL, TAP_HORIZONTAL, mod(tap, 2) == 1)
    call start_tap_motion(dir, p%gamma, ierr)
    if (ierr /= TAPDEM_OK) call fail()
    ran = ncycle
    call integrate(ran, ierr)
    if (ierr /= TAPDEM_OK) call fail()
    call report('tap')
  end do
  call release_simulation()

contains

  !> walls=solid and tapdir=horizontal need no quotes on the command line.
  function quoted_if_string(a) result(r)
    character(len=*), intent(in) :: a
    character(len=:), allocatable :: r, nm, val
    integer :: eq
    eq = index(a, '=')
    nm = adjustl(a(1:eq-1))
    val = trim(adjustl(a(eq+1:)))
    r = a
    if (len(val) == 0) return
    if ((trim(nm) == 'walls' .or. trim(nm) == 'tapdir') .and. val(1:1) /= "'" .and. val(1:1) /= '"') &
      r = trim(nm) // " = '" // val // "'"
  end function quoted_if_string

  subroutine report(what)
    character(len=*), intent(in) :: what
    character(len=24) :: label
    call system_clock(c1)
    call contact_stats(npc, nwc, mo)
    if (what == 'tap') then
      write(label, '(a,i0)') 'tap ', tap
    else
      label = what
    end if
    write(output_unit, '(2x,a12,a,f10.5,a,i10,a,es11.4,a,i7,a,es10.3,a,f9.2,a)') adjustl(label), ' t ', time, &
         ' s  steps ', nstep, '  KE ', kinetic_energy(), ' J  contacts ', npc + nwc, '  max overlap ', mo, &
         ' m  wall ', real(c1 - c0, dp) / real(crate, dp), ' s'
    flush(output_unit)
  end subroutine report

  subroutine fail()
    write(error_unit, '(a)') 'tapdem-sim: error: ' // trim(last_error())
    stop 2, quiet=.true.
  end subroutine fail
end program tapdem_sim
