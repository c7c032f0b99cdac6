!> Setting a simulation up from a scene and particle data, the lattice start, and the tap cycle
!> used by the standalone executable.
module tapdem_protocol
  use tapdem_kinds, only: dp, ip, i8
  use tapdem_errors, only: TAPDEM_OK, TAPDEM_ERR_VALUE, TAPDEM_ERR_STATE, TAPDEM_ERR_ALLOC, set_error
  use tapdem_params
  use tapdem_state, only: scene_params, initialised, n, x, images, v, w, force, torque, radius, inv_mass, &
                          inv_inertia, mass, dt, time, nstep, k1_pair, k1_wall, unload_ratio_pair, &
                          unload_ratio_wall, kt0_pair, kt0_wall, friction, wall_friction, floor_mu, tangential_exponent, &
                          slope_pair, slope_wall, slope_mode, gravity, box, periodic, tangential_on, &
                          shortcuts, msd_on, fast_kernel, inner_list, floor_u, floor_v, wall_u, wall_v, &
                          motion, msd_sum, msd_steps, acc_disp, n_rebuilds, boundary_work, cyc_phase, &
                          cyc_steps, cyc_relax_steps, cyc_at_rest, slot_id, n_sorts, particle_label, &
                          grow_on, grow_f0, grow_rate, grow_t0, grow_final
  use tapdem_neighbours, only: build_tables, free_tables, allocate_wall_history, wall_active, first, partner, &
                               pair_overlap
  use tapdem_forces, only: compute_forces
  use tapdem_pair_kernel, only: free_scratch
  use tapdem_boundaries, only: wrap_periodic
  use tapdem_sleep, only: sleep_release
  use tapdem_container, only: CYLINDER_WALL, container_gap_at_rest, pour_area, FLOOR_SPHERE_WALL, floor_colours, &
                              floor_base, curved_wall_contact
  implicit none
  private
  public :: setup_simulation, release_simulation, place_on_lattice, particle_radii, pour_positions
  public :: allocate_particles, derive_constants, derive_masses, leading_zeros, start_growth

  !> Target solids fraction of the random column a pour starts from (random sequential addition
  !> jams near 0.38; 0.30 fills quickly and leaves room between the spheres).
  real(dp), parameter, public :: POUR_COLUMN_FRACTION = 0.30_dp
  !> Random initial velocity components are uniform in +-POUR_SPEED*sqrt(|g| d_max).
  real(dp), parameter, public :: POUR_SPEED = 0.1_dp
  !> The largest overlap (a fraction of the smaller radius) that a start state may have, between
  !> two spheres or with the floor: the default fault limit of a relaxation (docs/protocol.md), so
  !> a state that the first fault check would stop is refused at set-up.
  real(dp), parameter, public :: SETUP_OVERLAP_LIMIT = 0.2_dp
  !> The sphere count of the scene the state was set up under (its pour count; the state's own
  !> count is n): a checkpoint records it, and is refused by a scene of another count.
  integer(ip), save, public :: scene_count = 0

contains

  !> Radii of the free particles in group order.
  subroutine particle_radii(p, r)
    type(params_t), intent(in) :: p
    real(dp), intent(out) :: r(:)
    integer :: k, m
    m = 0
    do k = 1, p%n_groups
      r(m + 1:m + p%group_count(k)) = p%group_radius(k)
      m = m + p%group_count(k)
    end do
  end subroutine particle_radii

  !> Allocate and initialise the state: positions x0, full-step velocities v0 and w0 at t = 0,
  !> radii r0. Computes the first forces and sets the half-step velocities v(-1/2) = v0 - a0 dt/2.
  subroutine setup_simulation(p, np, x0, v0, w0, r0, ierr)
    type(params_t), intent(in) :: p
    integer(ip), intent(in) :: np
    real(dp), intent(in) :: x0(3, np), v0(3, np), w0(3, np), r0(np)
    integer(ip), intent(out) :: ierr
    integer(ip) :: i, k
    real(dp) :: rc
    character(len=300) :: buf

    ierr = TAPDEM_OK      ! p was validated when it was parsed
    if (np < 1) then
      call set_error(ierr, TAPDEM_ERR_VALUE, 'positions: at least one particle is needed'); return
    end if
    do i = 1, np
      if (.not. (r0(i) > 0.0_dp .and. r0(i) < huge(1.0_dp))) then
        write(buf, '(a,i0,a,es12.5)') 'radii: particle ', i - 1, ' has radius ', r0(i)
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf) // '; radii must be > 0 m'); return
      end if
      call finite_row(x0(:, i), 'positions', i); if (ierr /= TAPDEM_OK) return
      call finite_row(v0(:, i), 'velocities', i); if (ierr /= TAPDEM_OK) return
      call finite_row(w0(:, i), 'angular_velocities', i); if (ierr /= TAPDEM_OK) return
      if (x0(2, i) < 0.0_dp) then
        write(buf, '(a,i0,a,es12.5,a)') 'positions: particle ', i - 1, ' is below the floor (y = ', x0(2, i), &
             ' m < 0)'
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
      end if
      if (x0(2, i) > p%box(2)) then
        write(buf, '(a,i0,a,es12.5,a,es12.5,a)') 'positions: particle ', i - 1, ' is above the box (y = ', x0(2, i), &
             ' m > box[1] = ', p%box(2), ' m)'
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
      end if
      if (x0(2, i) < (1.0_dp - SETUP_OVERLAP_LIMIT) * r0(i)) then
        write(buf, '(a,i0,a,es12.5,a,f4.2,a)') 'positions: particle ', i - 1, ' overlaps the floor by ', &
             (r0(i) - x0(2, i)) / r0(i), ' of its radius (at most ', SETUP_OVERLAP_LIMIT, ' at set-up)'
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
      end if
      if (p%container == CONTAINER_CYLINDER) then
        rc = container_gap_at_rest(p, x0(:, i), r0(i))
        if (-rc > SETUP_OVERLAP_LIMIT * r0(i)) then
          write(buf, '(a,i0,a,es12.5,a,es12.5,a,f4.2,a)') 'positions: particle ', i - 1, ' is outside the ' // &
               'cylinder or overlaps it by more than its limit (centre ', p%container_radius - r0(i) - rc, &
               ' m from the axis, container_radius (cylrad) ', p%container_radius, ' m; overlap at most ', &
               SETUP_OVERLAP_LIMIT, ' of the sphere radius at set-up)'
          call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
        end if
      end if
      do k = 1, 3, 2
        if (p%lateral_walls /= WALLS_PERIODIC .and. (x0(k, i) < 0.0_dp .or. x0(k, i) > p%box(k))) then
          write(buf, '(a,i0,a,i0,a,es12.5,a,es12.5,a)') 'positions: particle ', i - 1, ' is outside the solid ' // &
               'walls (coordinate ', k - 1, ' = ', x0(k, i), ' m, walls at 0 and ', p%box(k), ' m)'
          call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
        end if
      end do
    end do

    call release_simulation()
    call allocate_particles(np, ierr)
    if (ierr /= TAPDEM_OK) return
    call derive_constants(p)
    scene_count = n_free(p)
    x = x0; images = 0; v = v0; w = w0; force = 0.0_dp; torque = 0.0_dp; radius = r0
    call derive_masses()
    time = 0.0_dp
    nstep = 0
    shortcuts = .true.               ! a new simulation never inherits a testing switch
    fast_kernel = .true.
    inner_list = .true.
    msd_on = p%msd
    msd_sum = 0.0_dp; msd_steps = 0
    floor_u = 0.0_dp; floor_v = 0.0_dp; wall_u = 0.0_dp; wall_v = 0.0_dp; motion = 0
    acc_disp = 0.0_dp; n_rebuilds = 0; boundary_work = 0.0_dp
    cyc_phase = 0; cyc_steps = 0; cyc_relax_steps = 0; cyc_at_rest = .false.

    call wrap_periodic()
    call allocate_wall_history(ierr)
    if (ierr /= TAPDEM_OK) return
    wall_active = .false.
    wall_active(1) = .true.
    if (p%container == CONTAINER_CYLINDER) then
      wall_active(CYLINDER_WALL) = .true.   ! the tube; the box's planes are not walls (tapdem_container)
    else if (.not. periodic) then
      wall_active(2:5) = .true.
    end if
    ! a rough floor: one curved wall per colour of its lattice (tapdem_container)
    wall_active(FLOOR_SPHERE_WALL:FLOOR_SPHERE_WALL + floor_colours(p) - 1) = .true.
    call build_tables(ierr)
    if (ierr /= TAPDEM_OK) return
    call check_overlaps(ierr)
    if (ierr /= TAPDEM_OK) then
      call release_simulation(); return
    end if
    call compute_forces(0.0_dp)
    do i = 1, n
      v(:, i) = v(:, i) - (force(:, i) * inv_mass(i) + gravity) * (0.5_dp * dt)
      w(:, i) = w(:, i) - torque(:, i) * (inv_inertia(i) * 0.5_dp * dt)
    end do
    initialised = .true.

  contains

    !> A row of an input array must be finite: the message names the array and the particle.
    subroutine finite_row(a, what, i)
      real(dp), intent(in) :: a(3)
      character(len=*), intent(in) :: what
      integer(ip), intent(in) :: i
      if (all(abs(a) < huge(1.0_dp))) return
      write(buf, '(a,a,i0,a,3(1x,es12.5),a)') what, ': particle ', i - 1, ' has a NaN or infinite value (', a, &
           ' ); every value must be finite'
      call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf))
    end subroutine finite_row
  end subroutine setup_simulation

  !> No two spheres of the new state overlap by more than SETUP_OVERLAP_LIMIT of the smaller radius
  !> (the Verlet table, just built, lists every pair close enough to touch).
  subroutine check_overlaps(ierr)
    integer(ip), intent(out) :: ierr
    integer(ip) :: i, k, j
    real(dp) :: ov, gw, nw(3), pw(3), vw(3)
    character(len=300) :: buf
    ierr = TAPDEM_OK
    do i = 1, n
      do k = first(i), first(i + 1) - 1
        j = partner(k)
        ov = pair_overlap(i, j) / min(radius(i), radius(j))
        if (ov > SETUP_OVERLAP_LIMIT) then
          write(buf, '(a,i0,a,i0,a,es12.5,a,f4.2,a)') 'positions: particles ', &
               min(particle_label(i), particle_label(j)), ' and ', max(particle_label(i), particle_label(j)), ' overlap by ', &
               ov, ' of the smaller radius (at most ', SETUP_OVERLAP_LIMIT, ' at set-up)'
          call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
        end if
      end do
      do k = FLOOR_SPHERE_WALL, FLOOR_SPHERE_WALL + floor_colours(scene_params) - 1   ! a rough floor's spheres
        call curved_wall_contact(int(k), x(:, i), radius(i), gw, nw, pw, vw)
        if (-gw / radius(i) > SETUP_OVERLAP_LIMIT) then
          write(buf, '(a,i0,a,es12.5,a,f4.2,a)') 'positions: particle ', particle_label(i), &
               ' overlaps a fixed sphere of the rough floor by ', -gw / radius(i), ' of its radius (at most ', &
               SETUP_OVERLAP_LIMIT, ' at set-up)'
          call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
        end if
      end do
    end do
  end subroutine check_overlaps

  !> The radii of a start configuration, after checking that the arrays hold the scene's spheres.
  subroutine start_radii(p, np, what, ro, ierr)
    type(params_t), intent(in) :: p
    integer(ip), intent(in) :: np
    character(len=*), intent(in) :: what
    real(dp), intent(out) :: ro(np)
    integer(ip), intent(out) :: ierr
    character(len=200) :: buf
    ierr = TAPDEM_OK
    if (np /= n_free(p)) then
      write(buf, '(a,a,i0,a,i0)') what, ': the scene has ', n_free(p), ' particles, the arrays ', np
      call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
    end if
    call particle_radii(p, ro)
  end subroutine start_radii

  !> Allocate the particle arrays for np particles (n = np).
  subroutine allocate_particles(np, ierr)
    integer(ip), intent(in) :: np
    integer(ip), intent(out) :: ierr
    integer :: st
    integer(ip) :: i
    ierr = TAPDEM_OK
    n = np
    allocate(x(3, n), images(3, n), v(3, n), w(3, n), force(3, n), torque(3, n), radius(n), inv_mass(n), inv_inertia(n), &
             mass(n), slot_id(n), stat=st)
    if (st /= 0) then
      n = 0
      call set_error(ierr, TAPDEM_ERR_ALLOC, 'cannot allocate the particle arrays'); return
    end if
    slot_id = [(i, i = 1, n)]
    n_sorts = 0
  end subroutine allocate_particles

  !> The scene and the contact constants derived from it (docs/model.md sec. 2-4, D5, D6).
  subroutine derive_constants(p)
    type(params_t), intent(in) :: p
    scene_params = p
    dt = time_step(p)
    k1_pair = p%normal_stiffness; k1_wall = p%wall_normal_stiffness
    unload_ratio_pair = 1.0_dp - p%restitution**2; unload_ratio_wall = 1.0_dp - p%wall_restitution**2
    kt0_pair = p%tangential_stiffness_ratio * k1_pair; kt0_wall = p%tangential_stiffness_ratio * k1_wall
    friction = p%friction; wall_friction = p%wall_friction
    floor_mu = merge(p%wall_friction, p%floor_friction, p%floor_friction < 0.0_dp)
    tangential_exponent = p%tangential_exponent
    slope_mode = p%slope_mode; slope_pair = p%unloading_slope; slope_wall = p%wall_unloading_slope
    gravity = p%gravity
    box = p%box
    periodic = p%lateral_walls == WALLS_PERIODIC
    tangential_on = friction > 0.0_dp .or. wall_friction > 0.0_dp .or. floor_mu > 0.0_dp
  end subroutine derive_constants

  !> Masses and inverse inertias from the radii and the density.
  subroutine derive_masses()
    mass = scene_params%density * 4.0_dp/3.0_dp * PI * radius**3
    inv_mass = 1.0_dp / mass
    inv_inertia = 1.0_dp / (0.4_dp * mass * radius**2)
  end subroutine derive_masses

  subroutine release_simulation()
    if (allocated(x)) deallocate(x, images, v, w, force, torque, radius, inv_mass, inv_inertia, mass, slot_id)
    call free_tables()
    call free_scratch()
    call sleep_release()
    grow_on = .false.
    if (allocated(grow_final)) deallocate(grow_final)
    n = 0
    initialised = .false.
  end subroutine release_simulation

  !> Begin the growth of the radii of a pour by growing radii (pour_method 'grow', docs/protocol.md,
  !> "Pour"), on a state just set up from pour_positions: the masses and inertias become those of
  !> the final spheres, kept through the growth (so the time step of thesis Eq. 2.10, set by the
  !> full spheres' mass, holds while they grow), and the radii start at growth_start of their final
  !> values; from here each step grows them at growth_rate percent of the final radii per second
  !> (tapdem_integ2).
  subroutine start_growth(ierr)
    integer(ip), intent(out) :: ierr
    integer :: st
    integer(ip) :: i
    ierr = TAPDEM_OK
    if (n /= n_free(scene_params)) then
      call set_error(ierr, TAPDEM_ERR_STATE, 'pour: the radii can grow only in a state of the scene''s spheres'); return
    end if
    if (allocated(grow_final)) deallocate(grow_final)
    allocate(grow_final(n), stat=st)
    if (st /= 0) then
      call set_error(ierr, TAPDEM_ERR_ALLOC, 'pour: cannot allocate the final radii'); return
    end if
    call particle_radii(scene_params, grow_final)
    do i = 1, n
      radius(i) = grow_final(slot_id(i))
    end do
    call derive_masses()
    grow_f0 = scene_params%growth_start
    grow_rate = 0.01_dp * scene_params%growth_rate   ! percent of the final radius per second
    grow_t0 = time
    do i = 1, n
      radius(i) = grow_final(slot_id(i)) * grow_f0
    end do
    grow_on = grow_f0 < 1.0_dp
    if (.not. grow_on) deallocate(grow_final)
  end subroutine start_growth

  !> Place the free particles of scene p on a simple cubic lattice of spacing 2.04*R_max from the
  !> floor up, each coordinate jittered by up to 0.4% of the spacing (reproducible, no initial overlap).
  subroutine place_on_lattice(p, np, xo, ro, seed, ierr)
    type(params_t), intent(in) :: p
    integer(ip), intent(in) :: np
    real(dp), intent(out) :: xo(3, np), ro(np)
    integer(ip), intent(in) :: seed
    integer(ip), intent(out) :: ierr
    real(dp) :: a, rmax, jit
    integer(ip) :: nx, nz, ny, i, ix, iy, iz
    integer(i8) :: state
    character(len=300) :: buf
    ierr = TAPDEM_OK
    call check_fit(p, ierr)
    if (ierr /= TAPDEM_OK) return
    call start_radii(p, np, 'lattice', ro, ierr)
    if (ierr /= TAPDEM_OK) return
    rmax = max_radius(p)
    a = 2.04_dp * rmax
    if (p%container == CONTAINER_CYLINDER) then
      call cylinder_lattice(); return
    end if
    nx = int(p%box(1) / a); nz = int(p%box(3) / a)
    if (nx < 1 .or. nz < 1) then
      call set_error(ierr, TAPDEM_ERR_VALUE, 'lattice: the box is narrower than one lattice spacing'); return
    end if
    call layers(nx * nz)
    if (ierr /= TAPDEM_OK) return
    do i = 1, np
      ix = mod(i - 1, nx); iz = mod((i - 1) / nx, nz); iy = (i - 1) / (nx * nz)
      xo(1, i) = (ix + 0.5_dp) * (p%box(1) / nx) + jit * (2.0_dp * uniform(state) - 1.0_dp)
      xo(2, i) = floor_base(p) + (iy + 0.5_dp) * a + jit * (2.0_dp * uniform(state) - 1.0_dp)
      xo(3, i) = (iz + 0.5_dp) * (p%box(3) / nz) + jit * (2.0_dp * uniform(state) - 1.0_dp)
    end do
  contains

    !> ny layers of per_layer sites each: refused if they do not fit under ycell; then the
    !> jitter's generator seeded and its size set.
    subroutine layers(per_layer)
      integer(ip), intent(in) :: per_layer
      ny = (np + per_layer - 1) / per_layer
      if (floor_base(p) + a * ny > p%box(2)) then
        write(buf, '(a,i0,a,i0,a,es12.5,a,es12.5,a)') 'n_particles: ', np, ' spheres need ', ny, &
             ' lattice layers, up to ', floor_base(p) + a*ny, ' m (from the floor''s top), but box[1] (ycell) is ', &
             p%box(2), ' m'
        call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
      end if
      state = seed_state(seed)
      jit = 0.004_dp * a
    end subroutine layers

    !> In the cylinder: the sites of a square lattice of spacing a centred on the axis whose
    !> spheres lie inside the tube (with the jitter), layer after layer.
    subroutine cylinder_lattice()
      real(dp) :: sx((2 * int(p%container_radius / a) + 3)**2), sz(size(sx)), cx, cz
      integer(ip) :: m, jx, jz, half
      m = 0
      half = int(p%container_radius / a) + 1
      do jz = -half, half
        do jx = -half, half
          if (container_gap_at_rest(p, [0.5_dp * p%box(1) + jx * a, 0.0_dp, 0.5_dp * p%box(3) + jz * a], &
                                    1.02_dp * rmax) < 0.0_dp) cycle
          m = m + 1
          sx(m) = jx * a; sz(m) = jz * a
        end do
      end do
      if (m < 1) then
        call set_error(ierr, TAPDEM_ERR_VALUE, 'lattice: the cylinder holds no lattice site'); return
      end if
      call layers(m)
      if (ierr /= TAPDEM_OK) return
      cx = 0.5_dp * p%box(1); cz = 0.5_dp * p%box(3)
      do i = 1, np
        ix = mod(i - 1, m) + 1; iy = (i - 1) / m
        xo(1, i) = cx + sx(ix) + jit * (2.0_dp * uniform(state) - 1.0_dp)
        xo(2, i) = floor_base(p) + (iy + 0.5_dp) * a + jit * (2.0_dp * uniform(state) - 1.0_dp)
        xo(3, i) = cz + sz(ix) + jit * (2.0_dp * uniform(state) - 1.0_dp)
      end do
    end subroutine cylinder_lattice
  end subroutine place_on_lattice

  !> " .1596" -> " 0.1596": gfortran's f0.d leaves out the zero before the decimal point.
  subroutine leading_zeros(buf)
    character(len=*), intent(inout) :: buf
    integer :: k
    k = 1
    do while (k < len_trim(buf))
      if (buf(k:k) == '.' .and. (k == 1 .or. scan(buf(max(k-1,1):max(k-1,1)), '0123456789') == 0)) then
        if (k < len(buf) .and. scan(buf(k+1:k+1), '0123456789') > 0) then
          buf = buf(1:k-1) // '0' // buf(k:)
          k = k + 1
        end if
      end if
      k = k + 1
    end do
  end subroutine leading_zeros

  !> MINSTD (Park-Miller) generator, mapped to (0, 1): reproducible on every platform.
  real(dp) function uniform(st) result(u)
    integer(i8), intent(inout) :: st
    st = mod(st * 48271_i8, 2147483647_i8)
    u = real(st, dp) / 2147483647.0_dp
  end function uniform

  !> Generator state from a seed (any integer; never the fixed point 0).
  integer(i8) function seed_state(seed) result(st)
    integer(ip), intent(in) :: seed
    st = mod(abs(int(seed, i8)) * 7919_i8 + 12345_i8, 2147483646_i8) + 1_i8
  end function seed_state

  !> The start of a seeded random pour: the scene's spheres at random non-overlapping positions
  !> (random sequential addition) in a column over the whole cross-section (the box's, or the
  !> cylinder's: centres drawn in its bounding square and drawn again outside it), from the floor up to
  !> the height that holds them at solids fraction POUR_COLUMN_FRACTION (in the cylinder, of the
  !> disc open to the centres, tapdem_container's pour_area), with random velocities
  !> (components uniform in +-POUR_SPEED*sqrt(|g| d_max)). Spheres are placed in group order.
  !> Same seed, same scene -> the same column, bit for bit. With pour_method 'grow' the spheres are
  !> placed, and returned, at growth_start of their radii (the column's height is still reckoned with
  !> the final radii), and start_growth grows them when the settling begins (tapdem_driver).
  subroutine pour_positions(p, np, xo, vo, ro, seed, ierr)
    type(params_t), intent(in) :: p
    integer(ip), intent(in) :: np
    real(dp), intent(out) :: xo(3, np), vo(3, np), ro(np)
    integer(ip), intent(in) :: seed
    integer(ip), intent(out) :: ierr
    integer(i8), parameter :: MAX_TRIES = 20000_i8
    real(dp) :: lo(3), hi(3), height, vol, rmax, csize(3), d(3), vscale
    integer(ip) :: nc(3), i, j, k, c(3), cc, o1, o2, o3, nb(3), st
    integer(ip), allocatable :: head(:), next(:)
    integer(i8) :: state, tries
    logical :: per, ok
    character(len=300) :: buf

    ierr = TAPDEM_OK
    call check_fit(p, ierr)
    if (ierr /= TAPDEM_OK) return
    call start_radii(p, np, 'pour', ro, ierr)
    if (ierr /= TAPDEM_OK) return
    rmax = max_radius(p)
    per = p%lateral_walls == WALLS_PERIODIC
    vol = sum(4.0_dp / 3.0_dp * PI * ro**3)
    if (p%container == CONTAINER_CYLINDER) then
      height = vol / (POUR_COLUMN_FRACTION * pour_area(p, rmax)) + 2.0_dp * rmax
    else
      height = vol / (POUR_COLUMN_FRACTION * p%box(1) * p%box(3)) + 2.0_dp * rmax   ! (as before, bit for bit)
    end if
    if (height + floor_base(p) > p%box(2)) then
      write(buf, '(a,i0,a,f0.4,a,f5.3,a,f0.4,a)') 'pour: ', np, ' spheres need a column ', height, &
           ' m high at solids fraction ', POUR_COLUMN_FRACTION, ', but box[1] (ycell) is ', p%box(2), ' m'
      call leading_zeros(buf)
      call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
    end if
    ! the pour by growing radii places the spheres at growth_start of their radii in the same column
    if (p%pour_method == POUR_GROW) ro = p%growth_start * ro
    ! admissible centres: x and z over the whole period, or between the solid walls; y above the floor
    do k = 1, 3
      lo(k) = 0.0_dp; hi(k) = p%box(k)
    end do
    lo(2) = floor_base(p)                         ! above a rough floor's spheres (0 on the plane)
    hi(2) = height + lo(2)
    if (p%container == CONTAINER_CYLINDER) then   ! the tube's bounding square (centres outside it drawn again below)
      do k = 1, 3, 2
        lo(k) = 0.5_dp * p%box(k) - p%container_radius; hi(k) = 0.5_dp * p%box(k) + p%container_radius
      end do
    end if
    ! chain cells of side >= 2*rmax over the column, for the overlap test
    do k = 1, 3
      nc(k) = max(1, int((hi(k) - lo(k)) / (2.0_dp * rmax)))
      csize(k) = (hi(k) - lo(k)) / nc(k)
    end do
    allocate(head(nc(1) * nc(2) * nc(3)), next(np), stat=st)
    if (st /= 0) then
      call set_error(ierr, TAPDEM_ERR_ALLOC, 'pour: cannot allocate the cell grid'); return
    end if
    head = 0; next = 0
    state = seed_state(seed)
    vscale = POUR_SPEED * sqrt(norm2(p%gravity) * 2.0_dp * rmax)
    do i = 1, np
      tries = 0
      do
        tries = tries + 1
        if (tries > MAX_TRIES) then
          write(buf, '(a,i0,a,i0,a)') 'pour: no free place found for sphere ', i - 1, ' after ', MAX_TRIES, &
               ' random tries; the box is too small for the spheres (raise ycell)'
          call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
        end if
        do k = 1, 3
          if (per .and. k /= 2) then
            xo(k, i) = lo(k) + (hi(k) - lo(k)) * uniform(state)
          else
            xo(k, i) = lo(k) + ro(i) + (hi(k) - lo(k) - 2.0_dp * ro(i)) * uniform(state)
          end if
        end do
        if (container_gap_at_rest(p, xo(:, i), ro(i)) < 0.0_dp) cycle   ! outside the tube: draw again
        do k = 1, 3
          c(k) = min(max(int((xo(k, i) - lo(k)) / csize(k)), 0), nc(k) - 1)
        end do
        ok = .true.
        scan: do o3 = -1, 1
          do o2 = -1, 1
            do o1 = -1, 1
              nb = c + [o1, o2, o3]
              if (nb(2) < 0 .or. nb(2) >= nc(2)) cycle
              do k = 1, 3, 2
                if (per) then
                  nb(k) = modulo(nb(k), nc(k))
                else if (nb(k) < 0 .or. nb(k) >= nc(k)) then
                  nb(k) = -1
                end if
              end do
              if (nb(1) < 0 .or. nb(3) < 0) cycle
              j = head(1 + nb(1) + nc(1) * (nb(2) + nc(2) * nb(3)))
              do while (j > 0)
                d = xo(:, j) - xo(:, i)
                if (per) then
                  d(1) = d(1) - p%box(1) * anint(d(1) / p%box(1))
                  d(3) = d(3) - p%box(3) * anint(d(3) / p%box(3))
                end if
                if (sum(d**2) < (ro(i) + ro(j))**2) then
                  ok = .false.
                  exit scan
                end if
                j = next(j)
              end do
            end do
          end do
        end do scan
        if (ok) exit
      end do
      cc = 1 + c(1) + nc(1) * (c(2) + nc(2) * c(3))
      next(i) = head(cc)
      head(cc) = i
      do k = 1, 3
        vo(k, i) = vscale * (2.0_dp * uniform(state) - 1.0_dp)
      end do
    end do
  end subroutine pour_positions
end module tapdem_protocol
