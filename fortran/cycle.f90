!> One tap cycle (or the settling of a pour) as a small state machine that the caller advances in
!> chunks of steps: the boundary motion, then the relaxation, either of fixed length or until the
!> bed is at rest (with the fixed length as the upper bound). Every `cyc_check_steps` steps, counted
!> from the start of the cycle, the bed is checked for faults (NaN, a sphere through the floor or out
!> of the box, an overlap beyond the limit) and, while relaxing until rest, for rest.
!> The cycle's variables live in tapdem_state, so a checkpoint taken mid-cycle resumes it exactly;
!> the result never depends on how the caller chunks the steps.
!>
!> Rest (docs/model.md sec. 2: a latching-spring bed keeps a small undamped vibration, so zero kinetic
!> energy is never reached): the translational kinetic energy divided by sum(m |g| d), and the
!> largest speed divided by sqrt(|g| d_max), are both below their tolerances at `cyc_rest_needed`
!> consecutive checks. Both are taken over the spheres whose centres lie in the lowest
!> `cyc_rest_region` of the fill height above the floor: 1 (the default) takes every sphere, 0.8
!> the region where the bulk solids fraction is measured (D9), which leaves out the few spheres
!> that roll on the free surface long after the packing below has stopped changing.
module tapdem_cycle
  use tapdem_kinds, only: dp, ip, i8
  use tapdem_errors, only: TAPDEM_OK, TAPDEM_ERR_VALUE, TAPDEM_ERR_STATE, TAPDEM_ERR_NUMERIC, set_error
  use tapdem_params, only: WALLS_PERIODIC, TAP_VERTICAL, TAP_HORIZONTAL
  use tapdem_state, only: n, x, v, force, radius, inv_mass, mass, dt, time, nstep, gravity, box, periodic, &
                          floor_u, wall_u, motion, cyc_phase, cyc_mode, cyc_label, cyc_steps, &
                          cyc_relax_steps, cyc_relax_max, cyc_check_steps, cyc_rest_count, cyc_rest_needed, &
                          cyc_at_rest, cyc_rest_ke, cyc_rest_speed, cyc_rest_region, cyc_overlap_limit, &
                          cyc_max_overlap, cyc_last_ke, cyc_last_speed, particle_label, grow_on
  use tapdem_neighbours, only: first, partner, pair_overlap
  use tapdem_container, only: curved_wall, curved_wall_contact, CYLINDER_WALL
  use tapdem_boundaries, only: start_tap_motion
  use tapdem_integ2, only: integrate
  use tapdem_sleep, only: is_asleep
  use tapdem_protocol, only: leading_zeros
  implicit none
  private
  public :: cycle_begin, cycle_advance, cycle_check, PHASE_IDLE, PHASE_MOVING, PHASE_RELAXING, PHASE_DONE
  public :: REST_KE_DEFAULT, REST_SPEED_DEFAULT, CHECK_INTERVAL_DEFAULT, REST_CHECKS_DEFAULT, OVERLAP_LIMIT_DEFAULT
  public :: RELAX_MODE_DEFAULT, REST_REGION_DEFAULT

  integer(ip), parameter :: PHASE_IDLE = 0, PHASE_MOVING = 1, PHASE_RELAXING = 2, PHASE_DONE = 3
  !> The rest criterion and fault limit by default (docs/protocol.md): tapdem-sim uses them, and
  !> Python's RelaxPolicy takes its defaults from them (tapdem._backend.codes('relax')).
  real(dp), parameter :: REST_KE_DEFAULT = 1.0e-6_dp, REST_SPEED_DEFAULT = 0.05_dp, CHECK_INTERVAL_DEFAULT = 0.01_dp, &
                         OVERLAP_LIMIT_DEFAULT = 0.2_dp
  integer(ip), parameter :: REST_CHECKS_DEFAULT = 3
  !> How a tap's relaxation ends by default, in tapdem-sim and in RelaxPolicy(): mode 0, the
  !> thesis's fixed tpour, or 1, until at rest (tpour the bound); and, in mode 1, the lowest
  !> fraction of the fill height whose spheres must be at rest (1: every sphere). Only a speed
  !> knob priced on the thesis bed may change them (docs/accuracy.md, "Validation on the thesis bed"):
  !> relaxation until the bulk (the lowest 0.8) is at rest is one, with periodic and solid walls.
  integer(ip), parameter :: RELAX_MODE_DEFAULT = 1
  real(dp), parameter :: REST_REGION_DEFAULT = 0.8_dp

contains

  !> Begin a cycle now. direction 1 vertical / 2 horizontal tap of intensity gamma, or 0 for no
  !> boundary motion (settling). mode 0: relax for t_relax; 1: until rest, at most t_relax.
  !> t_check: time between checks [s]; rest_ke, rest_speed: the rest tolerances; rest_needed:
  !> consecutive checks at rest; rest_region: the rest measures cover the spheres in this lowest
  !> fraction of the fill height (1: all); overlap_limit: the fault limit on overlap / smaller radius.
  subroutine cycle_begin(label, direction, gamma, mode, t_relax, t_check, rest_ke, rest_speed, rest_needed, &
                         rest_region, overlap_limit, ierr)
    integer(ip), intent(in) :: label, direction, mode, rest_needed
    real(dp), intent(in) :: gamma, t_relax, t_check, rest_ke, rest_speed, rest_region, overlap_limit
    integer(ip), intent(out) :: ierr
    ierr = TAPDEM_OK
    if (cyc_phase == PHASE_MOVING .or. cyc_phase == PHASE_RELAXING) then
      call set_error(ierr, TAPDEM_ERR_STATE, 'cycle: a tap cycle is already in progress; advance it to its end first')
      return
    end if
    if (mode /= 0 .and. mode /= 1) then
      call set_error(ierr, TAPDEM_ERR_VALUE, 'relax: must be 0 (fixed) or 1 (until rest)'); return
    end if
    if (.not. (t_relax >= 0.0_dp .and. t_relax < 1.0e6_dp)) then
      call set_error(ierr, TAPDEM_ERR_VALUE, 'relaxation time: must be >= 0 s and finite'); return
    end if
    if (.not. (t_check > 0.0_dp .and. t_check < 1.0e6_dp)) then
      call set_error(ierr, TAPDEM_ERR_VALUE, 'check interval: must be > 0 s and finite'); return
    end if
    if (.not. (rest_ke > 0.0_dp) .or. .not. (rest_speed > 0.0_dp) .or. rest_needed < 1) then
      call set_error(ierr, TAPDEM_ERR_VALUE, 'rest criterion: rest_ke and rest_speed must be > 0 and ' // &
                     'rest_checks >= 1'); return
    end if
    if (.not. (rest_region > 0.0_dp .and. rest_region <= 1.0_dp)) then
      call set_error(ierr, TAPDEM_ERR_VALUE, 'rest_region: must be in (0, 1] (a fraction of the fill height; ' // &
                     '1 = every sphere)'); return
    end if
    if (.not. (overlap_limit > 0.0_dp .and. overlap_limit <= 1.0_dp)) then
      call set_error(ierr, TAPDEM_ERR_VALUE, 'overlap_limit: must be in (0, 1] (a fraction of the smaller radius)')
      return
    end if
    if (direction /= 0) then
      call start_tap_motion(direction, gamma, ierr)
      if (ierr /= TAPDEM_OK) return
      cyc_phase = PHASE_MOVING
    else
      cyc_phase = PHASE_RELAXING
    end if
    cyc_label = label
    cyc_mode = mode
    cyc_steps = 0
    cyc_relax_steps = 0
    cyc_relax_max = nint(t_relax / dt, i8)
    cyc_check_steps = max(1_i8, nint(t_check / dt, i8))
    cyc_rest_count = 0
    cyc_rest_needed = rest_needed
    cyc_at_rest = .false.
    cyc_rest_ke = rest_ke
    cyc_rest_speed = rest_speed
    cyc_rest_region = rest_region
    cyc_overlap_limit = overlap_limit
    cyc_max_overlap = 0.0_dp
    cyc_last_ke = 0.0_dp
    cyc_last_speed = 0.0_dp
  end subroutine cycle_begin

  !> Advance the cycle by at most max_steps steps; done is 1 when the cycle has finished.
  subroutine cycle_advance(max_steps, done, ierr)
    integer(i8), intent(in) :: max_steps
    integer(ip), intent(out) :: done, ierr
    integer(i8) :: s
    ierr = TAPDEM_OK
    done = 0
    if (cyc_phase == PHASE_IDLE) then
      call set_error(ierr, TAPDEM_ERR_STATE, 'cycle: no tap cycle has been begun'); return
    end if
    do s = 1, max_steps
      if (cyc_phase == PHASE_DONE) exit
      if (cyc_phase == PHASE_RELAXING .and. cyc_relax_steps >= cyc_relax_max) then
        cyc_phase = PHASE_DONE
        exit
      end if
      call integrate(1_i8, ierr)
      if (ierr /= TAPDEM_OK) then
        call add_where(ierr)
        return
      end if
      cyc_steps = cyc_steps + 1
      if (cyc_phase == PHASE_RELAXING) then
        cyc_relax_steps = cyc_relax_steps + 1
      else if (motion == 0) then
        cyc_phase = PHASE_RELAXING          ! the half-sine ended with this step
      end if
      if (mod(cyc_steps, cyc_check_steps) == 0) then
        call cycle_check(ierr)
        if (ierr /= TAPDEM_OK) return
        if (cyc_phase == PHASE_RELAXING .and. cyc_mode == 1 .and. .not. grow_on) then   ! no rest while radii grow
          if (cyc_last_ke < cyc_rest_ke .and. cyc_last_speed < cyc_rest_speed) then
            cyc_rest_count = cyc_rest_count + 1
          else
            cyc_rest_count = 0
          end if
          if (cyc_rest_count >= cyc_rest_needed) then
            cyc_at_rest = .true.
            cyc_phase = PHASE_DONE
          end if
        end if
      end if
    end do
    if (cyc_phase == PHASE_RELAXING .and. cyc_relax_steps >= cyc_relax_max) cyc_phase = PHASE_DONE
    if (cyc_phase == PHASE_DONE) then
      call cycle_check(ierr)             ! the end state is always checked and measured
      if (ierr /= TAPDEM_OK) return
      done = 1
    end if
  end subroutine cycle_advance

  !> Fault and rest measurements of the current state (no side effect but the cycle's records).
  subroutine cycle_check(ierr)
    integer(ip), intent(out) :: ierr
    integer(ip) :: i, a, j, k
    real(dp) :: vf(3), ke, scale_e, vmax2, dmax, ov, y_top, gw, nw(3), pw(3), vww(3)
    integer(ip) :: i_top
    character(len=400) :: buf
    ierr = TAPDEM_OK
    ke = 0.0_dp; scale_e = 0.0_dp; vmax2 = 0.0_dp; dmax = 2.0_dp * maxval(radius)
    ! the rest measures cover the centres up to y_top above the floor (rest_region of the fill
    ! height), and the sphere whose top sets the fill height, since it sets where nu is measured
    i_top = maxloc(x(2, :) + radius, 1)
    y_top = cyc_rest_region * (x(2, i_top) + radius(i_top) - floor_u(2))
    do i = 1, n
      vf = v(:, i) + (force(:, i) * inv_mass(i) + gravity) * (0.5_dp * dt)
      if (is_asleep(i)) vf = 0.0_dp        ! a sleeping sphere is at rest (tapdem_sleep)
      if (any(.not. (abs(x(:, i)) < huge(1.0_dp))) .or. any(.not. (abs(vf) < huge(1.0_dp)))) then
        write(buf, '(a,i0,a)') 'particle ', particle_label(i), ' has a NaN or infinite position or velocity'
        call fault(trim(buf)); return
      end if
      if (x(2, i) < floor_u(2)) then
        write(buf, '(a,i0,a,es11.4,a,es11.4,a)') 'particle ', particle_label(i), ' fell through the floor (centre at y = ', &
             x(2, i), ' m, floor at ', floor_u(2), ' m)'
        call fault(trim(buf)); return
      end if
      if (x(2, i) > box(2)) then
        write(buf, '(a,i0,a,es11.4,a,es11.4,a)') 'particle ', particle_label(i), ' left the box through the top (y = ', &
             x(2, i), ' m > ycell = ', box(2), ' m)'
        call fault(trim(buf)); return
      end if
      if (.not. periodic) then
        do k = 1, 3, 2
          if (x(k, i) < wall_u(k) .or. x(k, i) > box(k) + wall_u(k)) then
            write(buf, '(a,i0,a,i0,a,es11.4,a)') 'particle ', particle_label(i), ' went through a solid wall (coordinate ', &
                 k - 1, ' = ', x(k, i), ' m)'
            call fault(trim(buf)); return
          end if
        end do
        if (curved_wall(CYLINDER_WALL)) then   ! a centre beyond the tube (tapdem_container)
          call curved_wall_contact(CYLINDER_WALL, x(:, i), 0.0_dp, gw, nw, pw, vww)
          if (gw < 0.0_dp) then
            write(buf, '(a,i0,a,es11.4,a)') 'particle ', particle_label(i), ' went through the cylinder''s wall ' // &
                 '(centre ', -gw, ' m beyond it)'
            call fault(trim(buf)); return
          end if
        end if
      end if
      if (cyc_rest_region >= 1.0_dp .or. x(2, i) - floor_u(2) <= y_top .or. i == i_top) then
        ke = ke + 0.5_dp * mass(i) * sum(vf**2)
        scale_e = scale_e + mass(i) * norm2(gravity) * 2.0_dp * radius(i)
        vmax2 = max(vmax2, sum(vf**2))
      end if
    end do
    ov = 0.0_dp
    do i = 1, n
      do a = first(i), first(i + 1) - 1
        j = partner(a)
        ov = max(ov, pair_overlap(i, j) / min(radius(i), radius(j)))
        if (ov > cyc_overlap_limit) then
          write(buf, '(a,i0,a,i0,a,f0.3,a,f0.3,a)') 'particles ', min(particle_label(i), particle_label(j)), &
               ' and ', max(particle_label(i), particle_label(j)), &
               ' overlap by ', ov, ' of the smaller radius (limit ', cyc_overlap_limit, ')'
          call leading_zeros(buf)
          call fault(trim(buf)); return
        end if
      end do
      ov = max(ov, (floor_u(2) + radius(i) - x(2, i)) / radius(i))
      if (ov > cyc_overlap_limit) then
        write(buf, '(a,i0,a,f0.3,a,f0.3,a)') 'particle ', particle_label(i), ' overlaps the floor by ', ov, &
             ' of its radius (limit ', cyc_overlap_limit, ')'
        call leading_zeros(buf)
        call fault(trim(buf)); return
      end if
    end do
    cyc_max_overlap = max(cyc_max_overlap, ov)
    if (scale_e > 0.0_dp) then
      cyc_last_ke = ke / scale_e
      cyc_last_speed = sqrt(vmax2) / sqrt(norm2(gravity) * dmax)
    else                                  ! no gravity: compare with the tap-free scale of 1 m/s
      cyc_last_ke = ke
      cyc_last_speed = sqrt(vmax2)
    end if
  contains
    subroutine fault(what)
      character(len=*), intent(in) :: what
      call set_error(ierr, TAPDEM_ERR_NUMERIC, trim(where_prefix(0_i8)) // ' (step ' // trim(itoa(nstep)) // &
                     ', t = ' // trim(rtoa(time)) // ' s): ' // what)
    end subroutine fault
  end subroutine cycle_check

  !> "tap 12, step 345 of the tap" or "settling, step 345": step cyc_steps + ahead of the cycle
  !> (a check follows its step, ahead = 0; the integrator fails inside the next one, ahead = 1)
  function where_prefix(ahead) result(s)
    integer(i8), intent(in) :: ahead
    character(len=120) :: s
    if (cyc_label > 0) then
      write(s, '(a,i0,a,i0,a)') 'numerical blow-up in tap ', cyc_label, ', step ', cyc_steps + ahead, ' of the tap'
    else
      write(s, '(a,i0)') 'numerical blow-up while settling, step ', cyc_steps + ahead
    end if
  end function where_prefix

  !> Prefix the integrator's message with where in the protocol it happened.
  subroutine add_where(ierr)
    use tapdem_errors, only: last_error
    integer(ip), intent(inout) :: ierr
    character(len=1024) :: old
    integer(ip) :: code
    old = last_error()
    if (index(old, 'numerical blow-up: ') == 1) old = old(20:)
    code = ierr
    call set_error(ierr, code, trim(where_prefix(1_i8)) // ' (step ' // trim(itoa(nstep)) // '): ' // trim(old))
  end subroutine add_where

  function itoa(k) result(s)
    integer(i8), intent(in) :: k
    character(len=24) :: s
    write(s, '(i0)') k
  end function itoa

  function rtoa(r) result(s)
    real(dp), intent(in) :: r
    character(len=24) :: s
    write(s, '(es12.5)') r
    s = adjustl(s)
  end function rtoa
end module tapdem_cycle
