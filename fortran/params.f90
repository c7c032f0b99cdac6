!> The rules that make a scene valid, the time step and the stability rule. The scene itself,
!> `params_t` (every parameter under the descriptive name of the Python `Scene`, with its unit and
!> default), is generated from the table of scene parameters (python/tapdem/_parameters.py) into
!> tapdem_param_table and re-exported here; so are the simple range checks of the table, included
!> below (param_checks.inc). docs/inputs.md has the table.
module tapdem_params
  use tapdem_kinds, only: dp, ip
  use tapdem_errors, only: TAPDEM_OK, TAPDEM_ERR_VALUE, set_error
  use tapdem_param_table, only: params_t, MAX_GROUPS, WALLS_PERIODIC, WALLS_SOLID, WALLS_SOLID_MOVING, &
                                TAP_VERTICAL, TAP_HORIZONTAL, TAP_ALTERNATING, walls_name, tapdir_name, &
                                WAVE_HALF_SINE, WAVE_FULL_SINE, CONTAINER_BOX, CONTAINER_CYLINDER, &
                                FLOOR_PLANE, FLOOR_TRIANGULAR, POUR_COLUMN, POUR_GROW
  implicit none
  private
  public :: params_t, MAX_GROUPS, PI
  public :: WALLS_PERIODIC, WALLS_SOLID, WALLS_SOLID_MOVING
  public :: TAP_VERTICAL, TAP_HORIZONTAL, TAP_ALTERNATING
  public :: WAVE_HALF_SINE, WAVE_FULL_SINE, CONTAINER_BOX, CONTAINER_CYLINDER, POUR_COLUMN, POUR_GROW
  public :: validate_params, check_fit, container_area, time_step, stiffest_omega_dt, n_free, max_radius, min_radius
  public :: walls_name, tapdir_name, STABILITY_LIMIT, GROW_PER_COLLISION, collision_time

  real(dp), parameter :: PI = 3.14159265358979323846_dp

  !> Leapfrog is stable for omega*dt < 2 on one contact; z = 12 contacts raise the highest
  !> frequency by up to sqrt(z/2) (docs/model.md sec. 6), so the accepted limit is 2/sqrt(6).
  real(dp), parameter :: STABILITY_LIMIT = 0.81649658092772603_dp

  !> The pour by growing radii: the radii may grow by at most this fraction of their final size
  !> within one collision time t_c (collision_time). Two spheres growing into each other then close
  !> at 2*R*g (g = draddt/100 per second), and overlap by about 2*R*g*t_c/(pi*e) ~ 0.7*0.03 R = 0.02 R at most, a
  !> tenth of the overlap fault limit (docs/protocol.md, "Pour").
  real(dp), parameter :: GROW_PER_COLLISION = 0.03_dp

contains

  !> The horizontal cross-section of the container [m^2]: xcell*zcell, or pi R^2 for the cylinder.
  pure real(dp) function container_area(p) result(a)
    type(params_t), intent(in) :: p
    if (p%container == CONTAINER_CYLINDER) then
      a = PI * p%container_radius**2
    else
      a = p%box(1) * p%box(3)
    end if
  end function container_area

  pure function n_free(p) result(n)
    type(params_t), intent(in) :: p
    integer(ip) :: n
    n = sum(p%group_count(1:p%n_groups))
  end function n_free

  pure function max_radius(p) result(r)
    type(params_t), intent(in) :: p
    real(dp) :: r
    r = maxval(p%group_radius(1:p%n_groups))
  end function max_radius

  pure function min_radius(p) result(r)
    type(params_t), intent(in) :: p
    real(dp) :: r
    r = minval(p%group_radius(1:p%n_groups))
  end function min_radius

  !> Time step: the input value, or thesis Eq. 2.10 (docs/model.md sec. 6, D6) with the smallest sphere.
  pure function time_step(p) result(dt)
    type(params_t), intent(in) :: p
    real(dp) :: dt, m
    if (p%time_step > 0.0_dp) then
      dt = p%time_step
    else
      m = p%density * 4.0_dp/3.0_dp * PI * min_radius(p)**3
      dt = PI * p%restitution * sqrt(m / (2.0_dp * p%normal_stiffness)) / real(p%steps_per_collision, dp)
    end if
  end function time_step

  !> Duration of a particle-particle collision of the smallest spheres, pi*e*sqrt(m/(2*k1)) (thesis
  !> Eq. 2.10 without its 1/p) [s].
  pure function collision_time(p) result(tc)
    type(params_t), intent(in) :: p
    real(dp) :: tc, m
    m = p%density * 4.0_dp/3.0_dp * PI * min_radius(p)**3
    tc = PI * p%restitution * sqrt(m / (2.0_dp * p%normal_stiffness))
  end function collision_time

  !> omega*dt of the stiffest single-contact mode (docs/model.md sec. 6); `which` names it.
  subroutine stiffest_omega_dt(p, wdt, which)
    type(params_t), intent(in) :: p
    real(dp), intent(out) :: wdt
    character(len=*), intent(out) :: which
    real(dp) :: m, mstar, dt, w
    m = p%density * 4.0_dp/3.0_dp * PI * min_radius(p)**3
    mstar = 0.5_dp * m
    dt = time_step(p)
    wdt = sqrt(p%normal_stiffness / p%restitution**2 / mstar) * dt
    which = 'particle-particle normal'
    w = sqrt(p%wall_normal_stiffness / p%wall_restitution**2 / m) * dt
    if (w > wdt) then
      wdt = w; which = 'wall normal'
    end if
    if (p%friction > 0.0_dp) then
      w = sqrt(3.5_dp * p%tangential_stiffness_ratio * p%normal_stiffness / mstar) * dt
      if (w > wdt) then
        wdt = w; which = 'particle-particle tangential'
      end if
    end if
    if (p%wall_friction > 0.0_dp .or. p%floor_friction > 0.0_dp) then
      w = sqrt(3.5_dp * p%tangential_stiffness_ratio * p%wall_normal_stiffness / m) * dt
      if (w > wdt) then
        wdt = w; which = 'wall tangential'
      end if
    end if
  end subroutine stiffest_omega_dt

  !> The scene's spheres (its group counts: the count a pour places) fit in its box: their volume
  !> is at most that of the densest packing of the box.
  subroutine check_fit(p, ierr)
    type(params_t), intent(in) :: p
    integer(ip), intent(out) :: ierr
    character(len=400) :: buf
    integer :: k
    real(dp) :: vol
    ierr = TAPDEM_OK
    vol = 0.0_dp
    do k = 1, p%n_groups
      vol = vol + p%group_count(k) * 4.0_dp/3.0_dp * PI * p%group_radius(k)**3
    end do
    if (vol > PI/sqrt(18.0_dp) * product(p%box)) then
      write(buf, '(a,i0,a,es12.5,a,es12.5,a)') 'n_particles (number(k)): ', n_free(p), ' spheres of total volume ', &
           vol, ' m^3 do not fit in the box: the densest packing (0.7405) of its volume holds ', &
           PI/sqrt(18.0_dp) * product(p%box), ' m^3'
      call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
    end if
    if (p%container == CONTAINER_CYLINDER) then
      if (vol > PI/sqrt(18.0_dp) * container_area(p) * p%box(2)) then
        write(buf, '(a,i0,a,es12.5,a,es12.5,a)') 'n_particles (number(k)): ', n_free(p), ' spheres of total volume ', &
             vol, ' m^3 do not fit in the cylinder: the densest packing (0.7405) of its volume holds ', &
             PI/sqrt(18.0_dp) * container_area(p) * p%box(2), ' m^3'
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
      end if
    end if
  end subroutine check_fit

  !> Check a scene; on failure the message names the parameter (Python name and legacy name),
  !> the allowed range and the value found.
  subroutine validate_params(p, ierr)
    type(params_t), intent(in) :: p
    integer(ip), intent(out) :: ierr
    character(len=400) :: buf
    character(len=40) :: which
    integer :: k
    real(dp) :: rmax, wdt, pmin

    ierr = TAPDEM_OK
    if (p%n_groups < 1) then
      call set_error(ierr, TAPDEM_ERR_VALUE, 'n_particles (number(1)): there must be at least one group of free particles')
      return
    end if
    ! group 1 is Scene.n_particles/radius, group k > 1 is Scene.extra_groups[k-2]
    do k = 1, p%n_groups
      if (p%group_count(k) < 1) then
        if (k == 1) then
          write(buf, '(a,i0)') 'n_particles (number(1)): must be >= 1, got ', p%group_count(k)
        else
          write(buf, '(a,i0,a,i0,a,i0)') 'extra_groups[', k-2, '] count (number(', k, ')): must be >= 1, got ', &
               p%group_count(k)
        end if
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
      end if
      if (.not. (p%group_radius(k) > 0.0_dp)) then
        if (k == 1) then
          write(buf, '(a,es12.5)') 'radius (radius(1)): must be > 0 m, got ', p%group_radius(k)
        else
          write(buf, '(a,i0,a,i0,a,es12.5)') 'extra_groups[', k-2, '] radius (radius(', k, ')): must be > 0 m, got ', &
               p%group_radius(k)
        end if
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
      end if
    end do
    ! the simple rules of the table (> 0, >= 0, in (0, 1], ...), in table order
    include 'param_checks.inc'
    rmax = max_radius(p)
    do k = 1, 3, 2
      if (p%box(k) < 4.0_dp * rmax) then
        write(buf, '(a,i0,a,a,a,es12.5,a,es12.5,a)') 'box[', k-1, '] (', merge('xcell = xyrat*ycell', &
             'zcell = zyrat*ycell', k == 1), ') must be at least two sphere diameters, ', &
             4.0_dp*rmax, ' m, got ', p%box(k), ' m'
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
      end if
      if (p%lateral_walls == WALLS_PERIODIC .and. p%box(k) < 2.0_dp*(2.0_dp*rmax + p%search_distance)) then
        write(buf, '(a,i0,a,a,a,es12.5,a,es12.5,a)') 'box[', k-1, '] (', merge('xcell = xyrat*ycell', &
             'zcell = zyrat*ycell', k == 1), ') with periodic walls must be at least 2*(2*R_max + search_distance) = ', &
             2.0_dp*(2.0_dp*rmax + p%search_distance), ' m (minimum-image convention), got ', p%box(k), ' m'
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
      end if
    end do
    if (p%box(2) < 4.0_dp * rmax) then
      write(buf, '(a,es12.5,a,es12.5,a)') 'box[1] (ycell) must be at least two sphere diameters, ', &
           4.0_dp*rmax, ' m, got ', p%box(2), ' m'
      call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
    end if
    if (p%slope_mode) then
      call positive(p%unloading_slope, 'unloading_slope (slope) in slope mode', '1/m'); if (ierr /= 0) return
      call positive(p%wall_unloading_slope, 'wall_unloading_slope (slopeb) in slope mode', '1/m'); if (ierr /= 0) return
    else
      call nonnegative(p%unloading_slope, 'unloading_slope (slope)', '1/m'); if (ierr /= 0) return
      call nonnegative(p%wall_unloading_slope, 'wall_unloading_slope (slopeb)', '1/m'); if (ierr /= 0) return
    end if
    if (p%floor_friction < 0.0_dp .and. p%floor_friction /= -1.0_dp) then
      write(buf, '(a,es12.5)') 'floor_friction (fmuf) must be >= 0, or -1 for the wall friction, got ', p%floor_friction
      call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
    end if
    if (p%friction > 0.0_dp .or. p%wall_friction > 0.0_dp .or. p%floor_friction > 0.0_dp) then
      call positive(p%tangential_stiffness_ratio, 'tangential_stiffness_ratio (ratk) with friction > 0', '')
      if (ierr /= 0) return
    else
      call nonnegative(p%tangential_stiffness_ratio, 'tangential_stiffness_ratio (ratk)', ''); if (ierr /= 0) return
    end if
    call stiffest_omega_dt(p, wdt, which)
    if (wdt > STABILITY_LIMIT) then
      pmin = real(p%steps_per_collision, dp) * wdt / STABILITY_LIMIT
      if (p%time_step > 0.0_dp) then
        write(buf, '(a,es12.5,a,a,a,f6.3,a,f6.3,a)') 'time_step (dt): ', p%time_step, ' s is too large to be stable: ', &
             trim(which), ' mode has omega*dt = ', wdt, ' > ', STABILITY_LIMIT, ' (see docs/model.md)'
      else
        write(buf, '(a,i0,a,a,a,f6.3,a,f6.3,a,i0)') 'steps_per_collision (ntcol) = ', p%steps_per_collision, &
             ' is too small to be stable: the ', trim(which), ' mode has omega*dt = ', wdt, ' > ', &
             STABILITY_LIMIT, '; use ntcol >= ', ceiling(pmin)
      end if
      call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
    end if
    if (abs(p%tap_duration - 0.5_dp/p%tap_frequency) > 1.0e-3_dp * 0.5_dp/p%tap_frequency) then
      write(buf, '(a,es14.7,a,es14.7,a)') 'tap_duration (tbump): must equal 1/(2*frq) = ', 0.5_dp/p%tap_frequency, &
           ' s within 0.1% (the tap is one half-sine), got ', p%tap_duration, ' s'
      call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
    end if
    ! the pour (docs/protocol.md, "Pour"): the growth rate is used only by the pour by growing radii
    if (.not. (p%growth_rate >= 0.0_dp .and. p%growth_rate < huge(1.0_dp))) then
      write(buf, '(a,es12.5)') 'growth_rate (draddt): must be >= 0 %/s (percent of the final radius per second) and finite, got ', &
           p%growth_rate
      call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
    end if
    if (p%pour_method == POUR_GROW) then
      if (.not. (p%growth_rate > 0.0_dp)) then
        call set_error(ierr, TAPDEM_ERR_VALUE, "growth_rate (draddt) with pour_method (pour) = 'grow': must be > 0 " // &
             "%/s (percent of the final radius per second; the thesis file has draddt = 50.), got 0"); return
      end if
      if (0.01_dp * p%growth_rate * collision_time(p) > GROW_PER_COLLISION) then
        write(buf, '(a,es12.5,a,es10.3,a,es10.3,a,f4.2,a,es10.3,a)') 'growth_rate (draddt) = ', p%growth_rate, &
             ' %/s is too fast for the contact law: the radii would grow by ', 0.01_dp * p%growth_rate * collision_time(p), &
             ' of their size within one collision time (', collision_time(p), ' s); at most ', GROW_PER_COLLISION, &
             ', so draddt <= ', 100.0_dp * GROW_PER_COLLISION / collision_time(p), ' %/s'
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
      end if
      if (p%sleep_speed > 0.0_dp) then
        call set_error(ierr, TAPDEM_ERR_VALUE, "pour_method (pour) = 'grow' needs sleep_speed (sleepv) = 0: a " // &
             "sleeping sphere does not see the radii grow"); return
      end if
    end if
    ! the cylindrical container (docs/model.md sec. 4.1): solid walls, inside the box, wider than a sphere
    if (p%container == CONTAINER_CYLINDER) then
      if (p%lateral_walls == WALLS_PERIODIC) then
        call set_error(ierr, TAPDEM_ERR_VALUE, "container (contain) = 'cylinder' needs solid lateral walls: " // &
             "lateral_walls (walls) must be 'solid' (the tube still in vertical taps) or 'solid-moving' " // &
             "(moving with the floor), got 'periodic'"); return
      end if
      if (.not. (p%container_radius > rmax) .or. p%container_radius > huge(1.0_dp)) then
        write(buf, '(a,es12.5,a,es12.5,a)') "container_radius (cylrad) with container 'cylinder': must be > " // &
             "the largest sphere radius (the tube wider than a sphere), ", rmax, ' m, got ', p%container_radius, ' m'
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
      end if
      if (2.0_dp * p%container_radius > min(p%box(1), p%box(3))) then
        write(buf, '(a,es12.5,a,es12.5,a)') 'container_radius (cylrad): the cylinder must fit in the box: ' // &
             '2*cylrad <= min(xcell, zcell) = ', min(p%box(1), p%box(3)), ' m, got 2*cylrad = ', &
             2.0_dp * p%container_radius, ' m'
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
      end if
    else if (p%container_radius /= 0.0_dp) then
      write(buf, '(a,es12.5,a)') "container_radius (cylrad): is used only with container (contain) = " // &
           "'cylinder'; must be 0 with 'box', got ", p%container_radius, ' m'
      call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
    end if
    call check_floor_lattice()
  contains

    !> The rough floor (docs/model.md sec. 4.2): fixed spheres of radius r_f > 0 at pitch a >= 2 r_f
    !> (they do not overlap) and a >= r_f + r_max (sites of one colour, 2a apart, are never touched
    !> together); with periodic walls the colours repeat with the box (xcell a multiple of 2a, zcell
    !> of 2h (square) or 4h (triangular), h the row spacing); with solid walls at least one site fits.
    subroutine check_floor_lattice()
      real(dp) :: rf, a, h, q
      integer :: jm
      rf = p%floor_sphere_radius
      if (p%floor_lattice == FLOOR_PLANE) then
        if (rf /= 0.0_dp .or. p%floor_sphere_pitch /= 0.0_dp) then
          write(buf, '(a,es12.5,a,es12.5,a)') "floor_sphere_radius (rfloor) and floor_sphere_pitch (pfloor): are " // &
               "used only with a floor lattice (floorlat = 'square' or 'triangular'); must be 0 with 'none', got ", &
               rf, ' m and ', p%floor_sphere_pitch, ' m'
          call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf))
        end if
        return
      end if
      if (.not. (rf > 0.0_dp) .or. rf > huge(rf)) then
        write(buf, '(a,es12.5,a)') 'floor_sphere_radius (rfloor) with a floor lattice: must be > 0 m, got ', rf, ' m'
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
      end if
      a = merge(p%floor_sphere_pitch, 2.0_dp * rf, p%floor_sphere_pitch > 0.0_dp)
      if (p%floor_sphere_pitch < 0.0_dp .or. p%floor_sphere_pitch /= p%floor_sphere_pitch .or. &
          a < 2.0_dp * rf * (1.0_dp - 1.0e-12_dp) .or. a > huge(a)) then
        write(buf, '(a,es12.5,a,es12.5,a)') 'floor_sphere_pitch (pfloor): must be >= 2*floor_sphere_radius = ', &
             2.0_dp * rf, ' m (the fixed spheres may not overlap), or 0 for touching spheres, got ', &
             p%floor_sphere_pitch, ' m'
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
      end if
      if (a < (rf + rmax) * (1.0_dp - 1.0e-12_dp)) then
        write(buf, '(a,es12.5,a,es12.5,a)') 'floor_sphere_pitch (pfloor): must be >= floor_sphere_radius + the ' // &
             'largest sphere radius = ', rf + rmax, ' m (a sphere may touch only one site of a colour), got a pitch of ', &
             a, ' m'
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
      end if
      h = a; jm = 2
      if (p%floor_lattice == FLOOR_TRIANGULAR) then
        h = 0.5_dp * sqrt(3.0_dp) * a; jm = 4
      end if
      if (p%lateral_walls == WALLS_PERIODIC) then
        q = p%box(1) / (2.0_dp * a)
        if (abs(q - nint(q)) > 1.0e-9_dp * q .or. nint(q) < 1) then
          write(buf, '(a,es12.5,a,es12.5,a)') 'floor_sphere_pitch (pfloor) with periodic walls: xcell must be a ' // &
               'whole multiple of 2*pitch = ', 2.0_dp * a, ' m (the lattice''s colours repeat with the box), got xcell = ', &
               p%box(1), ' m'
          call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
        end if
        q = p%box(3) / (jm * h)
        if (abs(q - nint(q)) > 1.0e-9_dp * q .or. nint(q) < 1) then
          write(buf, '(a,i0,a,es12.5,a,es12.5,a)') 'floor_sphere_pitch (pfloor) with periodic walls: zcell must be a ' // &
               'whole multiple of ', jm, ' rows = ', jm * h, ' m (the lattice''s colours repeat with the box), got zcell = ', &
               p%box(3), ' m'
          call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
        end if
      else if (min(p%box(1), p%box(3)) < 2.0_dp * rf + merge(0.5_dp * a, 0.0_dp, jm == 4)) then
        write(buf, '(a,es12.5,a)') 'floor_sphere_radius (rfloor): no fixed sphere fits between the walls, got ', rf, ' m'
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
      end if
    end subroutine check_floor_lattice

    subroutine positive(x, what, unit)
      real(dp), intent(in) :: x
      character(len=*), intent(in) :: what, unit
      if (.not. (x > 0.0_dp) .or. x /= x .or. x > huge(x)) then
        write(buf, '(a,a,a,a,a,es12.5)') what, ': must be > 0 ', unit, '', ', got ', x
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf))
      end if
    end subroutine positive

    subroutine nonnegative(x, what, unit)
      real(dp), intent(in) :: x
      character(len=*), intent(in) :: what, unit
      if (.not. (x >= 0.0_dp) .or. x > huge(x)) then
        write(buf, '(a,a,a,a,es12.5)') what, ': must be >= 0 ', unit, ', got ', x
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf))
      end if
    end subroutine nonnegative

    subroutine below_one(x, what)
      real(dp), intent(in) :: x
      character(len=*), intent(in) :: what
      if (.not. (x >= 0.0_dp .and. x < 1.0_dp)) then
        write(buf, '(a,a,es12.5)') what, ': must be in [0, 1), got ', x
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf))
      end if
    end subroutine below_one

    subroutine at_least(iv, lo, what)
      integer(ip), intent(in) :: iv
      integer, intent(in) :: lo
      character(len=*), intent(in) :: what
      if (iv < lo) then
        write(buf, '(a,a,i0,a,i0)') what, ': must be >= ', lo, ', got ', iv
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf))
      end if
    end subroutine at_least

    subroutine unit_interval(x, what)
      real(dp), intent(in) :: x
      character(len=*), intent(in) :: what
      if (.not. (x > 0.0_dp .and. x <= 1.0_dp)) then
        write(buf, '(a,a,es12.5)') what, ': must be in (0, 1], got ', x
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf))
      end if
    end subroutine unit_interval
  end subroutine validate_params
end module tapdem_params
