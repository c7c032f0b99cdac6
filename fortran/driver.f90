!> The tap protocol's one driver: the decisions around each cycle (tapdem_cycle) that tapdem-sim
!> (main.f90) and Python's tapdem.Simulation both take from here, so that the two cannot drift:
!> which way tap N goes (the alternating rule), whether it may begin (the tmax rule), the thesis
!> MSD sums restarted at its start, the pour's settling bound, and the region of the bulk solids
!> fraction reported after it (D9). The cycle itself (motion, relaxation, rest, faults) is
!> tapdem_cycle's.
module tapdem_driver
  use tapdem_kinds, only: dp, ip, i8
  use tapdem_errors, only: TAPDEM_OK, TAPDEM_ERR_VALUE, TAPDEM_ERR_STATE, set_error
  use tapdem_params, only: TAP_VERTICAL, TAP_HORIZONTAL, TAP_ALTERNATING, WAVE_FULL_SINE, POUR_GROW
  use tapdem_state, only: scene_params, dt, time, msd_sum, msd_steps
  use tapdem_cycle, only: cycle_begin
  use tapdem_protocol, only: start_growth
  implicit none
  private
  public :: tap_direction_of, tap_end_bound, tap_fits, begin_tap, begin_pour, BULK_REGION

  !> the bulk solids fraction is measured over the lowest 0.8 of the fill height (D9, thesis §2.5)
  real(dp), parameter :: BULK_REGION = 0.8_dp

contains

  !> The direction of tap `number` for the choice `choice`: vertical or horizontal as chosen;
  !> alternating: vertical on odd, horizontal on even tap numbers (the first tap vertical). 0 for a
  !> choice that is none of the three.
  pure integer(ip) function tap_direction_of(choice, number) result(dir)
    integer(ip), intent(in) :: choice, number
    select case (choice)
    case (TAP_VERTICAL, TAP_HORIZONTAL)
      dir = choice
    case (TAP_ALTERNATING)
      dir = merge(TAP_VERTICAL, TAP_HORIZONTAL, mod(number, 2_ip) == 1)
    case default
      dir = 0
    end select
  end function tap_direction_of

  !> The latest simulated time at which a tap begun now ends: its boundary motion (a half period of
  !> tap_frequency for the half-sine, a whole one for the full sine, in whole steps) and a
  !> relaxation of t_relax (its bound when it ends at rest).
  real(dp) function tap_end_bound(t_relax) result(t_end)
    real(dp), intent(in) :: t_relax
    integer(i8) :: nmotion
    nmotion = ceiling(merge(2.0_dp, 1.0_dp, scene_params%tap_waveform == WAVE_FULL_SINE) / &
                      (2.0_dp * scene_params%tap_frequency) / dt, i8)
    t_end = time + (nmotion + nint(t_relax / dt, i8)) * dt
  end function tap_end_bound

  !> The tmax rule: a tap may begin only if it ends, at the latest, by max_time (tmax).
  logical function tap_fits(t_relax)
    real(dp), intent(in) :: t_relax
    tap_fits = tap_end_bound(t_relax) <= scene_params%max_time * (1.0_dp + 1.0e-12_dp)
  end function tap_fits

  !> Begin tap `number` (1-based) of the choice `choice` (vertical, horizontal or alternating) at
  !> intensity gamma: refused (TAPDEM_ERR_STATE, naming tmax) if it could pass max_time; the MSD sums
  !> restarted; then the cycle (tapdem_cycle's cycle_begin, whose arguments follow).
  subroutine begin_tap(number, choice, gamma, mode, t_relax, t_check, rest_ke, rest_speed, rest_needed, &
                       rest_region, overlap_limit, ierr)
    integer(ip), intent(in) :: number, choice, mode, rest_needed
    real(dp), intent(in) :: gamma, t_relax, t_check, rest_ke, rest_speed, rest_region, overlap_limit
    integer(ip), intent(out) :: ierr
    character(len=200) :: buf
    integer(ip) :: dir
    ierr = TAPDEM_OK
    dir = tap_direction_of(choice, number)
    if (dir == 0) then
      write(buf, '(a,i0)') 'tap direction: must be 1 (vertical), 2 (horizontal) or 3 (alternating), got ', choice
      call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
    end if
    if (number < 1) then
      write(buf, '(a,i0)') 'tap number: must be >= 1, got ', number
      call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
    end if
    if (t_relax >= 0.0_dp .and. t_relax < 1.0e6_dp) then    ! else cycle_begin names the relaxation time
      if (.not. tap_fits(t_relax)) then
        write(buf, '(a,i0,a,f0.4,a,g0.6,a)') 'tap ', number, ' would end at t = ', tap_end_bound(t_relax), &
             ' s, past max_time (tmax) = ', scene_params%max_time, ' s'
        call set_error(ierr, TAPDEM_ERR_STATE, trim(buf)); return
      end if
    end if
    msd_sum = 0.0_dp; msd_steps = 0
    call cycle_begin(number, dir, gamma, mode, t_relax, t_check, rest_ke, rest_speed, rest_needed, &
                     rest_region, overlap_limit, ierr)
  end subroutine begin_tap

  !> Begin the settling of a pour: no boundary motion, a relaxation bounded by t_settle and by
  !> max_time (tmax), whichever is less (arguments as begin_tap's). In a pour by growing radii
  !> (pour_method 'grow') the radii begin to grow now (tapdem_protocol's start_growth), and the
  !> bound must leave them the time to reach their final size.
  subroutine begin_pour(mode, t_settle, t_check, rest_ke, rest_speed, rest_needed, rest_region, overlap_limit, ierr)
    integer(ip), intent(in) :: mode, rest_needed
    real(dp), intent(in) :: t_settle, t_check, rest_ke, rest_speed, rest_region, overlap_limit
    integer(ip), intent(out) :: ierr
    real(dp) :: t_grow, t_bound
    character(len=300) :: buf
    ierr = TAPDEM_OK
    t_bound = min(t_settle, scene_params%max_time)
    if (scene_params%pour_method == POUR_GROW) then
      t_grow = (1.0_dp - scene_params%growth_start) / (0.01_dp * scene_params%growth_rate)
      if (t_grow >= t_bound) then
        write(buf, '(a,es10.3,a,es10.3,a)') 'pour: the radii grow for ', t_grow, ' s (growth_start (grow0) to 1 at ' // &
             'growth_rate (draddt)), but the settling may last only ', t_bound, ' s (settle_time (t2move), or ' // &
             'max_time (tmax)); raise t2move or draddt'
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
      end if
    end if
    call cycle_begin(0_ip, 0_ip, 0.0_dp, mode, t_bound, t_check, rest_ke, rest_speed, &
                     rest_needed, rest_region, overlap_limit, ierr)
    if (ierr /= TAPDEM_OK) return
    if (scene_params%pour_method == POUR_GROW) call start_growth(ierr)
  end subroutine begin_pour
end module tapdem_driver
