!> tapdem-sim: the standalone executable, for batch use without Python.
!>
!>   tapdem-sim INPUT [-o PREFIX] [--restart FILE] [--relax fixed|rest] [--rest-region F]
!>              [--thesis-protocol] [--threads N] [--sort] [name=value ...]
!>
!> Reads a namelist file and applies the overrides (each one a record `&var name=value /` after the
!> file). Then, the whole protocol: a seeded random pour (seed) settled until at rest, at most t2move
!> seconds -- or the state of a restart file written by an earlier run -- followed by taps up to
!> number nrcg (each a half-sine of the floor and a relaxation of tpour, fixed or, with
!> --relax rest, until at rest; by default as tapdem.RelaxPolicy(), RELAX_MODE_DEFAULT of
!> tapdem_cycle), stopping before a tap that would pass tmax. --rest-region F takes the rest
!> measures over the spheres in the lowest fraction F of the fill height (default with --relax rest
!> REST_REGION_DEFAULT, 1: all; 0.8: the bulk measuring region, docs/protocol.md; with --relax fixed
!> it decides only the at-rest column, default 1). --thesis-protocol is the thesis protocol as it
!> was, whatever the defaults: a fixed tpour and every speed knob at its thesis value over the
!> file's (ntcol = 40, no sleeping spheres: THESIS_KNOB_RECORDS, generated from the table's column
!> thesis, as tapdem.THESIS_KNOBS and tapdem.thesis_protocol); not with --relax, --rest-region or an override of one of those
!> knobs. --threads N runs the core's step on N OpenMP threads (default 1; docs/performance.md,
!> "Threads"). --sort sorts
!> the spheres in space at every Verlet-table rebuild (off by default; a memory layout that changes
!> the last bits only, docs/performance.md, "Spatial sorting"); a restart file keeps the order of the core's slots, so a
!> run restarted with the same choice continues bit for bit.
!> Writes, next to PREFIX (default: the input's name without its extension, in the current
!> directory):
!>   PREFIX.taps     one line per tap: tap, t, bulk solids fraction, fill height, kinetic energy, ...
!>   PREFIX.zmsd     with imsd = 1: the thesis's zmsd columns "t msdx msdy msdz" (format e14.8), one
!>                   line per tap with the sums since the start of that tap (the thesis code wrote the
!>                   running value at every step; its last line of a tap is this line)
!>   PREFIX.restart  the complete state after the last finished tap (replaced atomically)
!> Progress goes to standard output; errors to standard error with exit status 2 (3 for a
!> numerical blow-up; the restart file of the last finished tap is left in place).
program tapdem_sim
  use tapdem_kinds, only: dp, ip, i8
  use tapdem_errors, only: TAPDEM_OK, last_error
  use tapdem_params
  use tapdem_param_table, only: lower, THESIS_KNOB_RECORDS, THESIS_KNOB_NAMES, THESIS_KNOB_TEXT
  use tapdem_namelist_io, only: read_namelist_file
  use tapdem_state, only: n, dt, time, nstep, msd_on, msd_sum, cyc_label, cyc_steps, &
                          cyc_relax_steps, cyc_at_rest, cyc_max_overlap, sort_on
  use tapdem_protocol, only: setup_simulation, pour_positions, release_simulation
  use tapdem_cycle, only: cycle_advance, REST_KE => REST_KE_DEFAULT, REST_SPEED => REST_SPEED_DEFAULT, &
                          CHECK_EVERY => CHECK_INTERVAL_DEFAULT, OVERLAP_LIMIT => OVERLAP_LIMIT_DEFAULT, &
                          REST_CHECKS => REST_CHECKS_DEFAULT, RELAX_MODE_DEFAULT, REST_REGION_DEFAULT
  use tapdem_checkpoint, only: write_checkpoint_file, read_checkpoint_file
  use tapdem_observables, only: kinetic_energy, contact_stats, bulk_solids_fraction
  use tapdem_driver, only: begin_tap, begin_pour, tap_fits, BULK_REGION
  use tapdem_threads, only: set_threads, MAX_THREADS
  use iso_fortran_env, only: output_unit, error_unit
  implicit none

  ! the rest criterion and fault limits: those of tapdem.RelaxPolicy's defaults (tapdem_cycle)
  real(dp), parameter :: REST_REGION_ALL = 1.0_dp   !< the pour's settling: every sphere at rest
  ! the speed knobs at their thesis values: THESIS_KNOB_RECORDS, _NAMES and _TEXT of the generated
  ! tapdem_param_table, from the table's column thesis (as tapdem.THESIS_KNOBS)

  type(params_t) :: p
  character(len=:), allocatable :: path, overrides, arg, prefix, restart, val
  integer :: nargs, k, utap, umsd, relax_mode, nover, ios, nthreads
  logical :: threads_ok, thesis_protocol, relax_given
  character(len=:), allocatable :: knob_given
  real(dp) :: rest_region
  integer(ip) :: ierr, np, tap, done, first_tap
  real(dp), allocatable :: x0(:,:), v0(:,:), r0(:)
  integer(i8) :: c0, c1, crate
  ! the state measured once after the pour and after each tap (measure), for the table and the report
  real(dp) :: m_nu, m_h, m_ke, m_mo
  integer(ip) :: m_npc, m_nwc
  logical :: have_restart

  nargs = command_argument_count()
  if (nargs < 1) call usage()
  ! relax_mode, rest_region: tapdem.RelaxPolicy's defaults (tapdem_cycle); rest_region < 0 until given
  path = ''; prefix = ''; restart = ''; overrides = ''; relax_mode = int(RELAX_MODE_DEFAULT); nover = 0
  rest_region = -1.0_dp
  nthreads = 1
  thesis_protocol = .false.; relax_given = .false.; knob_given = ''
  k = 1
  do while (k <= nargs)
    arg = argument(k)
    select case (arg)
    case ('-o', '--output')
      if (k == nargs) call fail_msg('option ' // arg // ' needs a value (the output prefix)')
      k = k + 1; prefix = argument(k)
    case ('--restart')
      if (k == nargs) call fail_msg('option --restart needs a value (a .restart file)')
      k = k + 1; restart = argument(k)
    case ('--relax')
      if (k == nargs) call fail_msg('option --relax needs a value: fixed or rest')
      k = k + 1
      relax_given = .true.
      select case (argument(k))
      case ('fixed'); relax_mode = 0
      case ('rest'); relax_mode = 1
      case default; call fail_msg('option --relax: must be fixed or rest, got "' // argument(k) // '"')
      end select
    case ('--rest-region')
      if (k == nargs) call fail_msg('option --rest-region needs a value: a fraction of the fill height in (0, 1]')
      k = k + 1
      relax_given = .true.
      val = argument(k)
      read(val, *, iostat=ios) rest_region
      if (ios /= 0 .or. .not. (rest_region > 0.0_dp .and. rest_region <= 1.0_dp)) &
        call fail_msg('option --rest-region: must be a number in (0, 1] (a fraction of the fill height), got "' // &
                      argument(k) // '"')
    case ('--threads')
      if (k == nargs) call fail_msg('option --threads needs a value: threads, an integer from 1')
      k = k + 1
      val = argument(k)
      read(val, *, iostat=ios) nthreads
      if (ios /= 0 .or. verify(trim(val), '0123456789') /= 0) nthreads = -1
      call set_threads(int(nthreads, ip), threads_ok)
      if (.not. threads_ok) then
        if (nthreads >= 1 .and. nthreads <= MAX_THREADS) then
          call fail_msg('option --threads: threads = ' // argument(k) // ' needs OpenMP, which this build of ' // &
                        'tapdem-sim lacks; only 1 runs')
        end if
        call fail_msg('option --threads: threads must be an integer from 1 to ' // itoa(MAX_THREADS) // &
                      ', got "' // argument(k) // '"')
      end if
    case ('--sort')
      sort_on = .true.
    case ('--thesis-protocol')
      thesis_protocol = .true.
    case ('-h', '--help')
      call usage()
    case default
      if (len(arg) > 0 .and. arg(1:1) == '-') call fail_msg('unknown option "' // arg // '"')
      if (len(path) == 0) then
        path = arg
      else
        if (index(arg, '=') == 0) call fail_msg('override "' // arg // '" is not of the form name=value')
        val = lower(trim(adjustl(arg(1:index(arg, '=') - 1))))
        if (index(THESIS_KNOB_NAMES, ' ' // val // ' ') > 0) knob_given = val
        overrides = overrides // '&var ' // quoted_if_string(arg) // ' /command-line override' // new_line('a')
        nover = nover + 1
      end if
    end select
    k = k + 1
  end do
  if (thesis_protocol) then
    if (relax_given) call fail_msg('option --thesis-protocol sets the relaxation (a fixed tpour); ' // &
                                   'not allowed with --relax or --rest-region')
    if (len(knob_given) > 0) call fail_msg('option --thesis-protocol sets ' // THESIS_KNOB_TEXT // &
                                           '; not allowed with an override of ' // knob_given)
    relax_mode = 0
    overrides = overrides // THESIS_KNOB_RECORDS
  end if
  ! not given: the default region until rest; every sphere with a fixed tpour (the at-rest column only)
  if (rest_region < 0.0_dp) rest_region = merge(REST_REGION_DEFAULT, REST_REGION_ALL, relax_mode == 1)
  if (len(path) == 0) call usage()
  if (len(prefix) == 0) prefix = default_prefix(path)
  have_restart = len(restart) > 0

  call read_namelist_file(path, overrides, p, ierr)
  if (ierr /= TAPDEM_OK) call fail()

  call system_clock(c0, crate)
  write(output_unit, '(a,a)') 'tapdem-sim: ', path
  if (have_restart) then
    call read_checkpoint_file(p, restart, ierr)
    if (ierr /= TAPDEM_OK) call fail()
    first_tap = cyc_label + 1
    call header()
    call measure()
    call report('restarted')
  else
    np = n_free(p)
    allocate(x0(3, np), v0(3, np), r0(np))
    call pour_positions(p, np, x0, v0, r0, p%seed, ierr)
    if (ierr /= TAPDEM_OK) call fail()
    call setup_simulation(p, np, x0, v0, 0.0_dp * v0, r0, ierr)
    if (ierr /= TAPDEM_OK) call fail()
    call header()
    call begin_pour(1_ip, p%settle_time, CHECK_EVERY, REST_KE, REST_SPEED, REST_CHECKS, REST_REGION_ALL, &
                    OVERLAP_LIMIT, ierr)
    if (ierr /= TAPDEM_OK) call fail()
    call cycle_advance(huge(1_i8), done, ierr)
    if (ierr /= TAPDEM_OK) call fail()
    call write_checkpoint_file(prefix // '.restart', ierr)
    if (ierr /= TAPDEM_OK) call fail()
    call measure()
    call report('settled')
    first_tap = 1
  end if

  call open_series(prefix // '.taps', utap, have_restart)
  if (.not. have_restart) write(utap, '(a)') '# tap  t[s]  nu  fill_height[m]  KE[J]  steps  relax_time[s]  ' // &
       'at_rest  max_overlap/R  coordination'
  if (msd_on) call open_series(prefix // '.zmsd', umsd, have_restart)

  do tap = first_tap, p%n_taps
    if (.not. tap_fits(p%relaxation_time)) then      ! the driver's tmax rule, as Python's run loop
      write(output_unit, '(a,i0,a)') '  stopping before tap ', tap, ': tmax reached'
      exit
    end if
    call begin_tap(tap, int(p%tap_direction, ip), p%gamma, int(relax_mode, ip), p%relaxation_time, CHECK_EVERY, &
                   REST_KE, REST_SPEED, REST_CHECKS, rest_region, OVERLAP_LIMIT, ierr)
    if (ierr /= TAPDEM_OK) call fail()
    call cycle_advance(huge(1_i8), done, ierr)
    if (ierr /= TAPDEM_OK) call fail()
    call measure()
    call write_tap_line()
    call write_checkpoint_file(prefix // '.restart', ierr)
    if (ierr /= TAPDEM_OK) call fail()
    call report('tap')
  end do
  close(utap)
  if (msd_on) close(umsd)
  call release_simulation()

contains

  function argument(i) result(a)
    integer, intent(in) :: i
    character(len=:), allocatable :: a
    integer :: l
    call get_command_argument(i, length=l)
    allocate(character(len=l) :: a)
    call get_command_argument(i, a)
  end function argument

  !> the input's file name without directory and extension
  function default_prefix(pth) result(r)
    character(len=*), intent(in) :: pth
    character(len=:), allocatable :: r
    integer :: s, d
    s = index(pth, '/', back=.true.)
    r = pth(s + 1:)
    d = index(r, '.', back=.true.)
    if (d > 1) r = r(1:d - 1)
  end function default_prefix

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

  !> open a series file: new (replace) or, after a restart, appended to
  subroutine open_series(name, u, append)
    character(len=*), intent(in) :: name
    integer, intent(out) :: u
    logical, intent(in) :: append
    integer :: ios
    if (append) then
      open(newunit=u, file=name, status='unknown', position='append', action='write', iostat=ios)
    else
      open(newunit=u, file=name, status='replace', action='write', iostat=ios)
    end if
    if (ios /= 0) call fail_msg('cannot write ' // name)
  end subroutine open_series

  !> bulk nu and fill height, kinetic energy and contact counts of the current state
  subroutine measure()
    call bulk_solids_fraction(BULK_REGION, m_nu, m_h)
    call contact_stats(m_npc, m_nwc, m_mo)
    m_ke = kinetic_energy()
  end subroutine measure

  subroutine write_tap_line()
    write(utap, '(i7,1x,f12.6,1x,f9.6,1x,es13.6,1x,es13.6,1x,i8,1x,f9.6,1x,i1,1x,es11.4,1x,f7.4)') tap, time, &
         m_nu, m_h, m_ke, cyc_steps, cyc_relax_steps * dt, merge(1, 0, cyc_at_rest), cyc_max_overlap, &
         real(2 * m_npc + m_nwc, dp) / real(n, dp)
    flush(utap)
    if (msd_on) then
      write(umsd, '(e14.8,3(1x,e14.8))') time, msd_sum(1), msd_sum(2), msd_sum(3)
      flush(umsd)
    end if
  end subroutine write_tap_line

  subroutine header()
    write(output_unit, '(a,i0,a,a,a,a,a,f6.3,a,es12.5,a,i0)') '  particles ', n, ', walls ', &
         trim(walls_name(p%lateral_walls)), ', taps ', trim(tapdir_name(p%tap_direction)), ', gamma ', p%gamma, &
         ', dt ', dt, ' s, threads ', nthreads
    if (sort_on) write(output_unit, '(a)') '  spheres sorted in space at every table rebuild (--sort)'
    if (relax_mode == 1 .and. rest_region < 1.0_dp) then
      write(output_unit, '(a,f5.3,a)') '  relaxation until rest of the lowest ', rest_region, &
           ' of the fill height (tpour = bound), output ' // prefix // '.*'
    else if (relax_mode == 1) then
      write(output_unit, '(a)') '  relaxation until rest (tpour = bound), output ' // prefix // '.*'
    else
      write(output_unit, '(a)') '  relaxation fixed tpour, output ' // prefix // '.*'
    end if
  end subroutine header

  !> one progress line of the state last measured
  subroutine report(what)
    character(len=*), intent(in) :: what
    character(len=24) :: label
    call system_clock(c1)
    if (what == 'tap') then
      write(label, '(a,i0)') 'tap ', tap
    else
      label = what
    end if
    write(output_unit, '(2x,a12,a,f10.5,a,i10,a,f8.5,a,es11.4,a,i7,a,es10.3,a,f9.2,a)') adjustl(label), ' t ', time, &
         ' s  steps ', nstep, '  nu ', m_nu, '  KE ', m_ke, ' J  contacts ', m_npc + m_nwc, &
         '  max overlap ', m_mo, ' m  wall ', real(c1 - c0, dp) / real(crate, dp), ' s'
    flush(output_unit)
  end subroutine report

  subroutine usage()
    write(error_unit, '(a)') 'usage: tapdem-sim INPUT [-o PREFIX] [--restart FILE] [--relax fixed|rest] ' // &
         '[--rest-region F] [--thesis-protocol] [name=value ...] [--threads N] [--sort]'
    stop 2, quiet=.true.
  end subroutine usage

  function itoa(i) result(s)
    integer, intent(in) :: i
    character(len=:), allocatable :: s
    character(len=24) :: buf
    write(buf, '(i0)') i
    s = trim(buf)
  end function itoa

  subroutine fail()
    write(error_unit, '(a)') 'tapdem-sim: error: ' // trim(last_error())
    if (index(last_error(), 'numerical blow-up') > 0) stop 3, quiet=.true.
    stop 2, quiet=.true.
  end subroutine fail

  subroutine fail_msg(msg)
    character(len=*), intent(in) :: msg
    write(error_unit, '(a)') 'tapdem-sim: error: ' // msg
    stop 2, quiet=.true.
  end subroutine fail_msg
end program tapdem_sim
