!> Every input parameter of a tapdem scene, with its unit, and the rules that make a scene valid.
!> Components carry the descriptive names of the Python `Scene`; the legacy namelist names of the
!> thesis code are mapped onto them in tapdem_namelist_io (docs/inputs.md has the table).
module tapdem_params
  use tapdem_kinds, only: dp, ip
  use tapdem_errors, only: TAPDEM_OK, TAPDEM_ERR_VALUE, set_error
  implicit none
  private
  public :: params_t, MAX_GROUPS, PI
  public :: WALLS_PERIODIC, WALLS_SOLID, WALLS_SOLID_MOVING
  public :: TAP_VERTICAL, TAP_HORIZONTAL, TAP_ALTERNATING
  public :: validate_params, time_step, stiffest_omega_dt, n_free, max_radius, min_radius
  public :: walls_name, tapdir_name, STABILITY_LIMIT

  real(dp), parameter :: PI = 3.14159265358979323846_dp
  integer, parameter :: MAX_GROUPS = 8          !< particle groups number(k), radius(k)

  integer(ip), parameter :: WALLS_PERIODIC = 0      !< lateral walls periodic in x and z
  integer(ip), parameter :: WALLS_SOLID = 1         !< solid lateral walls that stay still in vertical taps
  integer(ip), parameter :: WALLS_SOLID_MOVING = 2  !< solid lateral walls that move with the floor
  integer(ip), parameter :: TAP_VERTICAL = 1
  integer(ip), parameter :: TAP_HORIZONTAL = 2
  integer(ip), parameter :: TAP_ALTERNATING = 3

  !> Leapfrog is stable for omega*dt < 2 on one contact; z = 12 contacts raise the highest
  !> frequency by up to sqrt(z/2) (PHYSICS.md 3.3), so the accepted limit is 2/sqrt(6).
  real(dp), parameter :: STABILITY_LIMIT = 0.81649658092772603_dp

  !> One scene. Defaults are the thesis values (Appendix B) with Gamma = 3 and periodic walls.
  type :: params_t
    integer(ip) :: n_groups = 1                        !< free-particle groups
    integer(ip) :: group_count(MAX_GROUPS) = [3456, 0, 0, 0, 0, 0, 0, 0]    !< spheres per group
    real(dp) :: group_radius(MAX_GROUPS) = [0.01_dp, 0.0_dp, 0.0_dp, 0.0_dp, 0.0_dp, 0.0_dp, 0.0_dp, 0.0_dp]  !< [m]
    real(dp) :: box(3) = [0.24_dp, 0.96_dp, 0.24_dp]   !< xcell, ycell, zcell [m]
    integer(ip) :: lateral_walls = WALLS_PERIODIC
    real(dp) :: gravity(3) = [0.0_dp, -9.81_dp, 0.0_dp]  !< [m/s^2]
    real(dp) :: density = 1200.0_dp                    !< [kg/m^3]
    real(dp) :: normal_stiffness = 2.8e5_dp            !< k1, particle-particle [N/m]
    real(dp) :: restitution = 0.9_dp                   !< e, particle-particle
    real(dp) :: unloading_slope = 1.0e5_dp             !< S of k2 = k1 + S*Fmax [1/m] (slope mode)
    logical :: slope_mode = .false.                    !< D2: off = constant k2 = k1/e^2
    real(dp) :: tangential_stiffness_ratio = 0.8_dp    !< k_t0 / k1
    real(dp) :: tangential_exponent = 1.0_dp/3.0_dp    !< gamma of Walton's law
    real(dp) :: friction = 0.1_dp                      !< mu, particle-particle
    real(dp) :: wall_normal_stiffness = 2.8e6_dp       !< k1 of walls and floor [N/m]
    real(dp) :: wall_restitution = 0.9_dp
    real(dp) :: wall_unloading_slope = 1.0e5_dp        !< [1/m]
    real(dp) :: wall_friction = 0.3_dp
    integer(ip) :: steps_per_collision = 40            !< p of thesis Eq. 2.10
    real(dp) :: time_step = 0.0_dp                     !< [s]; 0 = from Eq. 2.10
    real(dp) :: search_distance = 0.008_dp             !< Verlet skin [m]
    real(dp) :: gamma = 3.0_dp                         !< tap intensity Gamma = A (2 pi f)^2 / g
    real(dp) :: tap_frequency = 15.0_dp                !< f [Hz]
    real(dp) :: tap_duration = 1.0_dp/30.0_dp          !< tbump = 1/(2f) [s]
    real(dp) :: relaxation_time = 0.52_dp              !< tpour [s]
    integer(ip) :: tap_direction = TAP_VERTICAL
    integer(ip) :: n_taps = 100                        !< nrcg
    real(dp) :: max_time = 4800.0_dp                   !< tmax [s]
    real(dp) :: settle_time = 0.5_dp                   !< t2move [s]
    integer(ip) :: seed = 1
    logical :: msd = .false.                           !< accumulate the thesis MSD sums (only when asked)
  end type params_t

contains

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

  !> Time step: the input value, or thesis Eq. 2.10 (PHYSICS.md D6) with the smallest sphere.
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

  !> omega*dt of the stiffest single-contact mode (PHYSICS.md 3.3); `which` names it.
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
    if (p%wall_friction > 0.0_dp) then
      w = sqrt(3.5_dp * p%tangential_stiffness_ratio * p%wall_normal_stiffness / m) * dt
      if (w > wdt) then
        wdt = w; which = 'wall tangential'
      end if
    end if
  end subroutine stiffest_omega_dt

  function walls_name(code) result(s)
    integer(ip), intent(in) :: code
    character(len=16) :: s
    select case (code)
    case (WALLS_PERIODIC); s = 'periodic'
    case (WALLS_SOLID); s = 'solid'
    case (WALLS_SOLID_MOVING); s = 'solid-moving'
    case default; s = '?'
    end select
  end function walls_name

  function tapdir_name(code) result(s)
    integer(ip), intent(in) :: code
    character(len=16) :: s
    select case (code)
    case (TAP_VERTICAL); s = 'vertical'
    case (TAP_HORIZONTAL); s = 'horizontal'
    case (TAP_ALTERNATING); s = 'alternating'
    case default; s = '?'
    end select
  end function tapdir_name

  !> Check a scene; on failure the message names the parameter (Python name and legacy name),
  !> the allowed range and the value found.
  subroutine validate_params(p, ierr)
    type(params_t), intent(in) :: p
    integer(ip), intent(out) :: ierr
    character(len=400) :: buf
    character(len=40) :: which
    integer :: k
    real(dp) :: rmax, wdt, vol, pmin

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
    rmax = max_radius(p)
    call positive(p%box(2), 'box[1] (ycell)', 'm'); if (ierr /= 0) return
    call positive(p%box(1), 'box[0] (xcell = xyrat*ycell)', 'm'); if (ierr /= 0) return
    call positive(p%box(3), 'box[2] (zcell = zyrat*ycell)', 'm'); if (ierr /= 0) return
    call positive(p%search_distance, 'search_distance (search)', 'm'); if (ierr /= 0) return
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
    call positive(p%density, 'density (rho, or rmassz = mass of a unit sphere)', 'kg/m^3'); if (ierr /= 0) return
    call positive(p%normal_stiffness, 'normal_stiffness (skn1)', 'N/m'); if (ierr /= 0) return
    call positive(p%wall_normal_stiffness, 'wall_normal_stiffness (skn1b)', 'N/m'); if (ierr /= 0) return
    call unit_interval(p%restitution, 'restitution (elast)'); if (ierr /= 0) return
    call unit_interval(p%wall_restitution, 'wall_restitution (elastb)'); if (ierr /= 0) return
    if (p%slope_mode) then
      call positive(p%unloading_slope, 'unloading_slope (slope) in slope mode', '1/m'); if (ierr /= 0) return
      call positive(p%wall_unloading_slope, 'wall_unloading_slope (slopeb) in slope mode', '1/m'); if (ierr /= 0) return
    else
      call nonnegative(p%unloading_slope, 'unloading_slope (slope)', '1/m'); if (ierr /= 0) return
      call nonnegative(p%wall_unloading_slope, 'wall_unloading_slope (slopeb)', '1/m'); if (ierr /= 0) return
    end if
    call nonnegative(p%friction, 'friction (fmu)', ''); if (ierr /= 0) return
    call nonnegative(p%wall_friction, 'wall_friction (fmub)', ''); if (ierr /= 0) return
    if (p%friction > 0.0_dp .or. p%wall_friction > 0.0_dp) then
      call positive(p%tangential_stiffness_ratio, 'tangential_stiffness_ratio (ratk) with friction > 0', '')
      if (ierr /= 0) return
    else
      call nonnegative(p%tangential_stiffness_ratio, 'tangential_stiffness_ratio (ratk)', ''); if (ierr /= 0) return
    end if
    if (.not. (p%tangential_exponent >= 0.0_dp .and. p%tangential_exponent < 1.0_dp)) then
      write(buf, '(a,es12.5)') 'tangential_exponent (power): must be in [0, 1), got ', p%tangential_exponent
      call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
    end if
    if (p%steps_per_collision < 1) then
      write(buf, '(a,i0)') 'steps_per_collision (ntcol): must be >= 1, got ', p%steps_per_collision
      call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
    end if
    call nonnegative(p%time_step, 'time_step (dt; 0 = from thesis Eq. 2.10)', 's'); if (ierr /= 0) return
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
    call nonnegative(p%gamma, 'gamma (gamma, or vamp = Gamma*g/(2*pi*frq))', ''); if (ierr /= 0) return
    call positive(p%tap_frequency, 'tap_frequency (frq)', 'Hz'); if (ierr /= 0) return
    if (abs(p%tap_duration - 0.5_dp/p%tap_frequency) > 1.0e-3_dp * 0.5_dp/p%tap_frequency) then
      write(buf, '(a,es14.7,a,es14.7,a)') 'tap_duration (tbump): must equal 1/(2*frq) = ', 0.5_dp/p%tap_frequency, &
           ' s within 0.1% (the tap is one half-sine), got ', p%tap_duration, ' s'
      call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
    end if
    call nonnegative(p%relaxation_time, 'relaxation_time (tpour)', 's'); if (ierr /= 0) return
    if (p%n_taps < 0) then
      write(buf, '(a,i0)') 'n_taps (nrcg): must be >= 0, got ', p%n_taps
      call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
    end if
    call positive(p%max_time, 'max_time (tmax)', 's'); if (ierr /= 0) return
    call nonnegative(p%settle_time, 'settle_time (t2move)', 's'); if (ierr /= 0) return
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

  contains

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
