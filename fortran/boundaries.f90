!> Floor and wall kinematics of a tap (docs/model.md sec. 5, D7: the thesis's half-sine, or one full
!> cycle) and the periodic wrap with image counters (D11).
module tapdem_boundaries
  use tapdem_kinds, only: dp, ip
  use tapdem_errors, only: TAPDEM_OK, TAPDEM_ERR_VALUE, TAPDEM_ERR_STATE, set_error
  use tapdem_params, only: PI, WALLS_PERIODIC, WALLS_SOLID_MOVING, TAP_VERTICAL, TAP_HORIZONTAL, WAVE_FULL_SINE
  use tapdem_state, only: scene_params, n, x, images, dt, time, gravity, box, periodic, floor_u, floor_v, &
                          wall_u, wall_v, motion, motion_t0, motion_amp, motion_omega
  implicit none
  private
  public :: start_tap_motion, advance_boundaries, wrap_periodic, tap_displacement, tap_phase_end

contains

  !> Begin one tap of the scene's waveform at the current time: direction 1 vertical (floor in y,
  !> walls too if they are "solid-moving"), 2 horizontal (floor and solid walls together in x).
  !> A = Gamma*g/(2 pi f)^2, the peak acceleration over A being (2 pi f)^2 for either waveform:
  !> the half-sine A sin(2 pi f t) over 1/(2f), or the full cycle A (1 - cos(2 pi f t)) over 1/f.
  subroutine start_tap_motion(direction, gamma, ierr)
    integer(ip), intent(in) :: direction
    real(dp), intent(in) :: gamma
    integer(ip), intent(out) :: ierr
    ierr = TAPDEM_OK
    if (direction /= TAP_VERTICAL .and. direction /= TAP_HORIZONTAL) then
      call set_error(ierr, TAPDEM_ERR_VALUE, 'tap direction must be 1 (vertical) or 2 (horizontal)'); return
    end if
    if (motion /= 0) then
      call set_error(ierr, TAPDEM_ERR_STATE, 'a tap is already in progress'); return
    end if
    if (.not. (gamma >= 0.0_dp)) then
      call set_error(ierr, TAPDEM_ERR_VALUE, 'gamma must be >= 0'); return
    end if
    if (gamma > 0.0_dp .and. norm2(gravity) <= 0.0_dp) then
      call set_error(ierr, TAPDEM_ERR_VALUE, 'tap: gamma is in units of g, and gravity is zero'); return
    end if
    motion = direction
    motion_t0 = time
    motion_omega = 2.0_dp * PI * scene_params%tap_frequency
    motion_amp = gamma * norm2(gravity) / motion_omega**2
  end subroutine start_tap_motion

  !> The phase 2 pi f t at which a tap of the scene's waveform ends: pi (half-sine), 2 pi (full).
  pure real(dp) function tap_phase_end() result(ph)
    if (scene_params%tap_waveform == WAVE_FULL_SINE) then
      ph = 2.0_dp * PI
    else
      ph = PI
    end if
  end function tap_phase_end

  !> Floor and wall displacement at time t of the current tap program.
  pure subroutine tap_displacement(t, uf, uw)
    real(dp), intent(in) :: t
    real(dp), intent(out) :: uf(3), uw(3)
    real(dp) :: s, a
    uf = 0.0_dp; uw = 0.0_dp
    if (motion == 0) return
    s = t - motion_t0
    if (s < 0.0_dp .or. s * motion_omega >= tap_phase_end()) return
    if (scene_params%tap_waveform == WAVE_FULL_SINE) then
      a = motion_amp * (1.0_dp - cos(motion_omega * s))
    else
      a = motion_amp * sin(motion_omega * s)
    end if
    if (motion == TAP_VERTICAL) then
      uf(2) = a
      if (scene_params%lateral_walls == WALLS_SOLID_MOVING) uw(2) = a
    else
      uf(1) = a
      if (scene_params%lateral_walls /= WALLS_PERIODIC) uw(1) = a
    end if
  end subroutine tap_displacement

  !> Move the boundaries to the current time; their velocity over the step is the displacement
  !> difference over dt (the prescribed motion's mean velocity, used in the slip increment).
  !> Returns the largest boundary displacement of the step (it counts in the Verlet trigger).
  subroutine advance_boundaries(dmove)
    real(dp), intent(out) :: dmove
    real(dp) :: uf(3), uw(3)
    if (motion == 0) then
      floor_v = 0.0_dp; wall_v = 0.0_dp; dmove = 0.0_dp
      return
    end if
    call tap_displacement(time, uf, uw)
    floor_v = (uf - floor_u) / dt
    wall_v = (uw - wall_u) / dt
    dmove = max(norm2(uf - floor_u), norm2(uw - wall_u))
    floor_u = uf
    wall_u = uw
    if ((time - motion_t0) * motion_omega >= tap_phase_end()) then
      motion = 0                     ! the tap is over: the boundary is back at rest at 0
    end if
  end subroutine advance_boundaries

  !> Wrap positions into [0, L) in x and z and count the images: of every particle, or of the
  !> particles lo .. hi only (the threaded step wraps each thread's share as it drifts it).
  subroutine wrap_periodic(lo, hi)
    integer(ip), intent(in), optional :: lo, hi
    integer(ip) :: i, k, i0, i1
    if (.not. periodic) return
    i0 = 1; i1 = n
    if (present(lo)) i0 = lo
    if (present(hi)) i1 = hi
    do i = i0, i1
      do k = 1, 3, 2
        if (x(k, i) < 0.0_dp) then
          x(k, i) = x(k, i) + box(k)
          images(k, i) = images(k, i) - 1
        else if (x(k, i) >= box(k)) then
          x(k, i) = x(k, i) - box(k)
          images(k, i) = images(k, i) + 1
        end if
      end do
    end do
  end subroutine wrap_periodic
end module tapdem_boundaries
