!> THE f2py surface of tapdem: intrinsic arguments only, a status code `ierr` last (0 = success);
!> the message of the last failure comes from api_error_message. Nothing here stops the process.
!> Arrays are Fortran-ordered (3, n): numpy passes an (n, 3) C-ordered array as `arr.T`.
module tapdem_api
  use tapdem_kinds, only: dp, ip, i8
  use tapdem_errors
  use tapdem_params
  use tapdem_namelist_io
  use tapdem_scene_store, only: store_scene, fetch_scene, fetch_ignored, free_scene
  use tapdem_state, only: scene_params, initialised, n, x, images, v, w, force, torque, radius, dt, time, nstep, box, &
                          shortcuts, msd_on, fast_kernel, fast_walls, inner_list, floor_u, wall_u, motion, msd_sum, &
                          msd_steps, n_rebuilds, boundary_work, cyc_phase, cyc_label, cyc_steps, &
                          cyc_relax_steps, cyc_relax_max, cyc_at_rest, cyc_max_overlap, cyc_last_ke, &
                          cyc_last_speed, slot_id, sort_on, n_sorts, grow_on
  use tapdem_neighbours, only: npairs, build_tables, table_serial, N_BOX_WALLS, N_FLOOR_WALLS
  use tapdem_forces, only: compute_forces, audit_tables
  use tapdem_integ2, only: integrate
  use tapdem_boundaries, only: start_tap_motion
  use tapdem_contact_law, only: tangential_force, cube_root
  use tapdem_pair_kernel, only: inner_stats, last_team
  use tapdem_threads, only: set_threads, MAX_THREADS, omp_threads
  use tapdem_observables
  use tapdem_protocol
  use tapdem_cycle
  use tapdem_driver
  use tapdem_checkpoint
  use tapdem_sleep, only: n_asleep, asleep_steps
  implicit none
  private
  public :: api_scene_parse, api_scene_free, api_scene_ignored, api_error_message, api_get_real, api_get_int, &
            api_get_str, api_names, api_time_step, api_geometry, &
            api_stability, api_lattice, api_setup, api_step, api_get_state, api_get_forces, api_scalars, &
            api_start_tap, api_msd, api_set_shortcuts, api_set_kernel, api_set_wall_kernel, api_set_inner_list, &
            api_inner_list_stats, &
            api_cbrt, api_check_table, &
            api_tangential_path, api_contact_path, api_release, &
            api_clocks, api_pour, api_begin_tap, api_begin_pour, api_tap_rules, api_cycle_advance, api_cycle_state, &
            api_checkpoint_size, api_checkpoint_get, api_checkpoint_set, api_bulk_solids_fraction, api_codes, &
            api_set_threads, api_threads, api_set_sort, api_sort_state


  !> The arrays of api_checkpoint_get and api_checkpoint_set, in their argument order, each with
  !> its kind (r: real(dp), i: integer(ip), l: integer(i8)): Python takes the names, the order and
  !> the dtypes from here (api_codes('checkpoint'), tapdem._backend.CHECKPOINT_ARRAYS), so the one
  !> list beside the two signatures is the only one.
  character(len=*), parameter :: CHECKPOINT_ARRAYS = &
    'positions=r images=i half_step_velocities=r half_step_spins=r forces=r torques=r radii=r ' // &
    'table_first=i table_partner=i pair_history=r pair_direction=i wall_list=i wall_history=r ' // &
    'wall_direction=i slot_particle=i real_scalars=r int_scalars=l sleep_state=i floor_wall_list=i ' // &
    'floor_wall_history=r floor_wall_direction=i floor_wall_scalars=l'

contains

  !> Parse and validate a whole namelist text (two title lines, then records) and keep the scene:
  !> (slot, serial) is its handle, which every call that acts on a scene takes. fit = 1 also checks
  !> that the scene's spheres fit in its box (a namelist file: its count is poured); a Scene built
  !> in Python is checked for that when it is poured. ierr: 1 a record could not be read, 2 a value
  !> is not allowed.
  subroutine api_scene_parse(text, fit, slot, serial, ierr)
    character(len=*), intent(in) :: text
    integer(ip), intent(in) :: fit
    integer(ip), intent(out) :: slot, serial, ierr
    type(params_t) :: p
    call clear_error()
    slot = 0; serial = 0
    call parse_namelist_text(text, p, ierr, fit=fit /= 0)
    if (ierr == TAPDEM_OK) call store_scene(p, ignored_present(), slot, serial, ierr)
  end subroutine api_scene_parse

  !> Forget a scene (its handle is refused afterwards).
  subroutine api_scene_free(slot, serial)
    integer(ip), intent(in) :: slot, serial
    call free_scene(slot, serial)
  end subroutine api_scene_free

  !> Ignored legacy names (roles g and z) that the text of a scene assigned, space-separated.
  subroutine api_scene_ignored(slot, serial, names, ierr)
    integer(ip), intent(in) :: slot, serial
    character(len=1024), intent(out) :: names
    integer(ip), intent(out) :: ierr
    call fetch_ignored(slot, serial, names, ierr)
  end subroutine api_scene_ignored

  subroutine api_error_message(msg)
    character(len=1024), intent(out) :: msg
    msg = last_error()
  end subroutine api_error_message

  !> A resolved real parameter of a scene by namelist name; k is the group for radius.
  subroutine api_get_real(slot, serial, name, k, value, ierr)
    integer(ip), intent(in) :: slot, serial
    character(len=*), intent(in) :: name
    integer(ip), intent(in) :: k
    real(dp), intent(out) :: value
    integer(ip), intent(out) :: ierr
    type(params_t) :: p
    logical :: ok
    value = 0.0_dp
    call fetch_scene(slot, serial, p, ierr)
    if (ierr /= TAPDEM_OK) return
    call param_real(p, name, k, value, ok)
    if (.not. ok) call set_error(ierr, TAPDEM_ERR_VALUE, 'no real parameter named ' // trim(name))
  end subroutine api_get_real

  subroutine api_get_int(slot, serial, name, k, value, ierr)
    integer(ip), intent(in) :: slot, serial
    character(len=*), intent(in) :: name
    integer(ip), intent(in) :: k
    integer(ip), intent(out) :: value
    integer(ip), intent(out) :: ierr
    type(params_t) :: p
    logical :: ok
    value = 0
    call fetch_scene(slot, serial, p, ierr)
    if (ierr /= TAPDEM_OK) return
    call param_int(p, name, k, value, ok)
    if (.not. ok) call set_error(ierr, TAPDEM_ERR_VALUE, 'no integer parameter named ' // trim(name))
  end subroutine api_get_int

  subroutine api_get_str(slot, serial, name, value, ierr)
    integer(ip), intent(in) :: slot, serial
    character(len=*), intent(in) :: name
    character(len=64), intent(out) :: value
    integer(ip), intent(out) :: ierr
    type(params_t) :: p
    logical :: ok
    value = ''
    call fetch_scene(slot, serial, p, ierr)
    if (ierr /= TAPDEM_OK) return
    call param_str(p, name, value, ok)
    if (.not. ok) call set_error(ierr, TAPDEM_ERR_VALUE, 'no string parameter named ' // trim(name))
  end subroutine api_get_str

  !> Known namelist names of a role ('u' used, 'g' ignored, 'z' ignored but must be 0,
  !> 'x' tapdem extensions), as "name:kind ...".
  subroutine api_names(role, names)
    character(len=1), intent(in) :: role
    character(len=1024), intent(out) :: names
    names = known_names(role)
  end subroutine api_names

  !> Time step of a scene [s] (thesis Eq. 2.10 when dt = 0).
  subroutine api_time_step(slot, serial, value, ierr)
    integer(ip), intent(in) :: slot, serial
    real(dp), intent(out) :: value
    integer(ip), intent(out) :: ierr
    type(params_t) :: p
    value = 0.0_dp
    call fetch_scene(slot, serial, p, ierr)
    if (ierr == TAPDEM_OK) value = time_step(p)
  end subroutine api_time_step

  !> The container's measures of a scene, as the core reckons them (tapdem_container): the top of
  !> a rough floor's fixed layer above the floor plane (floor_base: 2 r_f, 0 on the plane; docs/model.md
  !> sec. 4.2), where the bulk region and the fill height start, and the horizontal cross-section
  !> [m^2] (container_area: Lx Lz, or pi R^2 for the tube; sec. 4.1). Python's analysis of stored
  !> positions takes them from here (tapdem.Scene.floor_base, cross_section), so each is defined once.
  subroutine api_geometry(slot, serial, base, area, ierr)
    use tapdem_container, only: floor_base, container_area
    integer(ip), intent(in) :: slot, serial
    real(dp), intent(out) :: base, area
    integer(ip), intent(out) :: ierr
    type(params_t) :: p
    base = 0.0_dp
    area = 0.0_dp
    call fetch_scene(slot, serial, p, ierr)
    if (ierr /= TAPDEM_OK) return
    base = floor_base(p)
    area = container_area(p)
  end subroutine api_geometry

  !> omega*dt of the stiffest contact mode of a scene, its name, and the accepted limit.
  subroutine api_stability(slot, serial, wdt, which, limit, ierr)
    integer(ip), intent(in) :: slot, serial
    real(dp), intent(out) :: wdt, limit
    character(len=64), intent(out) :: which
    integer(ip), intent(out) :: ierr
    type(params_t) :: p
    wdt = 0.0_dp; which = ''; limit = STABILITY_LIMIT
    call fetch_scene(slot, serial, p, ierr)
    if (ierr == TAPDEM_OK) call stiffest_omega_dt(p, wdt, which)
  end subroutine api_stability

  !> Lattice start for a scene's count (positions (3,np) and radii).
  subroutine api_lattice(slot, serial, np, xo, ro, seed, ierr)
    integer(ip), intent(in) :: slot, serial, np
    real(dp), intent(out) :: xo(3, np), ro(np)
    integer(ip), intent(in) :: seed
    integer(ip), intent(out) :: ierr
    type(params_t) :: p
    call clear_error()
    xo = 0.0_dp; ro = 0.0_dp
    call fetch_scene(slot, serial, p, ierr)
    if (ierr == TAPDEM_OK) call place_on_lattice(p, np, xo, ro, seed, ierr)
  end subroutine api_lattice

  !> Start a simulation of a scene from positions, full-step velocities and spins at t = 0; the
  !> number of spheres is that of the arrays.
  subroutine api_setup(slot, serial, np, x0, v0, w0, r0, ierr)
    integer(ip), intent(in) :: slot, serial, np
    real(dp), intent(in) :: x0(3, np), v0(3, np), w0(3, np), r0(np)
    integer(ip), intent(out) :: ierr
    type(params_t) :: p
    call clear_error()
    call fetch_scene(slot, serial, p, ierr)
    if (ierr == TAPDEM_OK) call setup_simulation(p, np, x0, v0, w0, r0, ierr)
  end subroutine api_setup

  !> Advance nsteps velocity-Verlet steps.
  subroutine api_step(nsteps, ierr)
    integer(i8), intent(in) :: nsteps
    integer(ip), intent(out) :: ierr
    call clear_error()
    if (.not. initialised) then
      call set_error(ierr, TAPDEM_ERR_STATE, 'step: no simulation is set up'); return
    end if
    if (nsteps < 0) then
      call set_error(ierr, TAPDEM_ERR_VALUE, 'step: the number of steps must be >= 0'); return
    end if
    call integrate(nsteps, ierr)
  end subroutine api_step

  !> Copies of the state: wrapped positions, unwrapped positions, full-step velocities and spins,
  !> periodic images, radii. Every array that crosses the API is in the particles' original order
  !> (the slot s holds particle slot_id(s), tapdem_state).
  subroutine api_get_state(np, xo, xu, vo, wo, io, ro, ierr)
    integer(ip), intent(in) :: np
    real(dp), intent(out) :: xo(3, np), xu(3, np), vo(3, np), wo(3, np), ro(np)
    integer(ip), intent(out) :: io(3, np)
    integer(ip), intent(out) :: ierr
    integer(ip) :: i
    real(dp), allocatable :: vs(:,:), ws(:,:)
    if (.not. initialised .or. np /= n) then
      call set_error(ierr, TAPDEM_ERR_STATE, 'get_state: no simulation of this size is set up'); return
    end if
    ierr = TAPDEM_OK
    xo(:, slot_id) = x
    io(:, slot_id) = images
    do i = 1, n
      xu(:, slot_id(i)) = x(:, i) + images(:, i) * box
    end do
    allocate(vs(3, n), ws(3, n))
    call full_step_velocities(vs, ws)
    vo(:, slot_id) = vs
    wo(:, slot_id) = ws
    ro(slot_id) = radius
  end subroutine api_get_state

  subroutine api_get_forces(np, fo, to, ierr)
    integer(ip), intent(in) :: np
    real(dp), intent(out) :: fo(3, np), to(3, np)
    integer(ip), intent(out) :: ierr
    if (.not. initialised .or. np /= n) then
      call set_error(ierr, TAPDEM_ERR_STATE, 'get_forces: no simulation of this size is set up'); return
    end if
    ierr = TAPDEM_OK
    fo(:, slot_id) = force
    to(:, slot_id) = torque
  end subroutine api_get_forces

  !> Scalars: 1 time [s], 2 dt [s], 3 steps, 4 kinetic energy [J], 5 elastic energy [J],
  !> 6 gravitational energy [J], 7 pairs in the Verlet table, 8 particle contacts, 9 wall contacts,
  !> 10 max overlap [m], 11 table rebuilds, 12 floor y displacement [m], 13 floor x displacement [m],
  !> 14 wall x displacement [m], 15 tap in progress (0/1), 16 work done by the moving floor and
  !> walls on the spheres since set-up [J], 17 spheres asleep now, 18 the sum over the steps taken of
  !> the spheres asleep (tapdem_sleep; both 0 unless the scene's sleep_speed is > 0).
  subroutine api_scalars(out, ierr)
    real(dp), intent(out) :: out(18)
    integer(ip), intent(out) :: ierr
    integer(ip) :: npc, nwc
    real(dp) :: mo
    out = 0.0_dp
    if (.not. initialised) then
      call set_error(ierr, TAPDEM_ERR_STATE, 'scalars: no simulation is set up'); return
    end if
    ierr = TAPDEM_OK
    call contact_stats(npc, nwc, mo)
    out = [time, dt, real(nstep, dp), kinetic_energy(), elastic_energy(), gravitational_energy(), &
           real(npairs, dp), real(npc, dp), real(nwc, dp), mo, real(n_rebuilds, dp), floor_u(2), floor_u(1), &
           wall_u(1), merge(1.0_dp, 0.0_dp, motion /= 0), boundary_work, real(n_asleep, dp), real(asleep_steps, dp)]
  end subroutine api_scalars

  !> Clocks only (cheap, no observables): time [s], dt [s], steps taken.
  subroutine api_clocks(t, step_dt, steps, ierr)
    real(dp), intent(out) :: t, step_dt
    integer(i8), intent(out) :: steps
    integer(ip), intent(out) :: ierr
    t = time; step_dt = dt; steps = nstep
    if (.not. initialised) then
      call set_error(ierr, TAPDEM_ERR_STATE, 'clocks: no simulation is set up'); return
    end if
    ierr = TAPDEM_OK
  end subroutine api_clocks

  !> Begin one half-sine tap now: direction 1 vertical, 2 horizontal; gamma = tap intensity.
  subroutine api_start_tap(direction, gamma, ierr)
    integer(ip), intent(in) :: direction
    real(dp), intent(in) :: gamma
    integer(ip), intent(out) :: ierr
    call clear_error()
    if (.not. initialised) then
      call set_error(ierr, TAPDEM_ERR_STATE, 'tap: no simulation is set up'); return
    end if
    call start_tap_motion(direction, gamma, ierr)
  end subroutine api_start_tap

  !> MSD sums of thesis Eq. 2.8: enable (1) or disable (0) accumulation, optionally reset them;
  !> returns the sums [m^2] and the number of steps accumulated. enable = -1 leaves it as it is.
  subroutine api_msd(enable, reset, sums, steps)
    integer(ip), intent(in) :: enable, reset
    real(dp), intent(out) :: sums(3)
    integer(i8), intent(out) :: steps
    if (enable == 0) msd_on = .false.
    if (enable == 1) msd_on = .true.
    if (reset /= 0) then
      msd_sum = 0.0_dp; msd_steps = 0
    end if
    sums = msd_sum
    steps = msd_steps
  end subroutine api_msd

  !> 1: skip what the scene does not need (default); 0: evaluate the full model everywhere.
  subroutine api_set_shortcuts(flag)
    integer(ip), intent(in) :: flag
    shortcuts = flag /= 0
  end subroutine api_set_shortcuts

  !> Pair kernel: 1 the fused kernel of tapdem_pair_kernel (default), 0 the reference loop through
  !> the scalar kernels of tapdem_contact_law. The same physics; tests compare the two.
  subroutine api_set_kernel(flag)
    integer(ip), intent(in) :: flag
    fast_kernel = flag /= 0
  end subroutine api_set_kernel

  !> Wall contacts: 1 wall by wall (tapdem_forces's wall_forces, default), 0 the reference loop of
  !> one wall_contact per list entry. Bit for bit the same; tests compare the two.
  subroutine api_set_wall_kernel(flag)
    integer(ip), intent(in) :: flag
    fast_walls = flag /= 0
  end subroutine api_set_wall_kernel

  !> Fused kernel only: 1 gaps over the inner list (default), 0 over the whole Verlet table at
  !> every step. Bit for bit the same forces; tests compare the two.
  subroutine api_set_inner_list(flag)
    integer(ip), intent(in) :: flag
    inner_list = flag /= 0
  end subroutine api_set_inner_list

  !> The fused kernel's inner list: its length (-1 when none is in use) and the lists made so far.
  subroutine api_inner_list_stats(length, made)
    integer(ip), intent(out) :: length
    integer(i8), intent(out) :: made
    call inner_stats(table_serial, length, made)
  end subroutine api_inner_list_stats

  !> x**(1/3) by the fused pair kernel's cube root (cube_root of tapdem_contact_law), for x in
  !> [2**-126, 2**127] (its test against libm).
  subroutine api_cbrt(xs, m, cs)
    integer(ip), intent(in) :: m
    real(dp), intent(in) :: xs(m)
    real(dp), intent(out) :: cs(m)
    cs = cube_root(xs)
  end subroutine api_cbrt

  !> O(N^2) audit: contacts missing from the Verlet table or the wall lists, and all contacts.
  subroutine api_check_table(missed, contacts, ierr)
    integer(ip), intent(out) :: missed, contacts
    integer(ip), intent(out) :: ierr
    missed = 0; contacts = 0
    if (.not. initialised) then
      call set_error(ierr, TAPDEM_ERR_STATE, 'check_table: no simulation is set up'); return
    end if
    ierr = TAPDEM_OK
    call audit_tables(missed, contacts)
  end subroutine api_check_table

  !> Drive the tangential kernel along a prescribed path of slip increments ds(:,k) under normal
  !> forces fn(k), contact normal (0,1,0); returns the stored force after every increment.
  subroutine api_tangential_path(m, ds, fn, mu, kt0, gexp, s_out)
    integer(ip), intent(in) :: m
    real(dp), intent(in) :: ds(3, m), fn(m), mu, kt0, gexp
    real(dp), intent(out) :: s_out(3, m)
    real(dp) :: s(3), tstar, nold
    integer(ip) :: dir, k
    s = 0.0_dp; tstar = 0.0_dp; nold = 0.0_dp; dir = 0
    do k = 1, m
      call tangential_force([0.0_dp, 1.0_dp, 0.0_dp], ds(:, k), fn(k), mu, kt0, gexp, s, tstar, dir, nold)
      s_out(:, k) = s
    end do
  end subroutine api_tangential_path

  !> Drive the simulation's own force evaluation (compute_forces: the selected pair kernel and the
  !> wall contacts, with their history bookkeeping) along a prescribed path: at every point k the
  !> positions, half-step velocities and spins are set to xs(:,:,k), vs(:,:,k), ws(:,:,k), the
  !> tables are rebuilt (histories carried) and the forces evaluated with slip dt; returns the
  !> forces and torques at every point. The clocks do not advance. For the contact-law tests.
  subroutine api_contact_path(np, m, xs, vs, ws, fo, to, ierr)
    integer(ip), intent(in) :: np, m
    real(dp), intent(in) :: xs(3, np, m), vs(3, np, m), ws(3, np, m)
    real(dp), intent(out) :: fo(3, np, m), to(3, np, m)
    integer(ip), intent(out) :: ierr
    integer(ip) :: k
    call clear_error()
    fo = 0.0_dp; to = 0.0_dp
    if (.not. initialised .or. np /= n) then
      call set_error(ierr, TAPDEM_ERR_STATE, 'contact_path: no simulation of this size is set up'); return
    end if
    ierr = TAPDEM_OK
    do k = 1, m
      x = xs(:, slot_id, k); v = vs(:, slot_id, k); w = ws(:, slot_id, k)
      call build_tables(ierr)
      if (ierr /= TAPDEM_OK) return
      call compute_forces(dt)
      fo(:, slot_id, k) = force
      to(:, slot_id, k) = torque
    end do
  end subroutine api_contact_path

  !> The start of a seeded random pour of a scene's count: positions (3,np), velocities, radii.
  subroutine api_pour(slot, serial, np, xo, vo, ro, seed, ierr)
    integer(ip), intent(in) :: slot, serial, np
    real(dp), intent(out) :: xo(3, np), vo(3, np), ro(np)
    integer(ip), intent(in) :: seed
    integer(ip), intent(out) :: ierr
    type(params_t) :: p
    call clear_error()
    xo = 0.0_dp; vo = 0.0_dp; ro = 0.0_dp
    call fetch_scene(slot, serial, p, ierr)
    if (ierr == TAPDEM_OK) call pour_positions(p, np, xo, vo, ro, seed, ierr)
  end subroutine api_pour

  !> Begin tap `number` through the protocol's driver (tapdem_driver's begin_tap: the direction of
  !> `choice` 1 vertical, 2 horizontal, 3 alternating; refused past tmax; the MSD sums restarted);
  !> the relaxation arguments are tapdem_cycle's.
  subroutine api_begin_tap(number, choice, gamma, mode, t_relax, t_check, rest_ke, rest_speed, rest_needed, &
                           rest_region, overlap_limit, ierr)
    integer(ip), intent(in) :: number, choice, mode, rest_needed
    real(dp), intent(in) :: gamma, t_relax, t_check, rest_ke, rest_speed, rest_region, overlap_limit
    integer(ip), intent(out) :: ierr
    call clear_error()
    if (.not. initialised) then
      call set_error(ierr, TAPDEM_ERR_STATE, 'tap: no simulation is set up'); return
    end if
    call begin_tap(number, choice, gamma, mode, t_relax, t_check, rest_ke, rest_speed, rest_needed, &
                   rest_region, overlap_limit, ierr)
  end subroutine api_begin_tap

  !> Begin the settling of a pour through the driver (bounded by t_settle and tmax).
  subroutine api_begin_pour(mode, t_settle, t_check, rest_ke, rest_speed, rest_needed, rest_region, overlap_limit, ierr)
    integer(ip), intent(in) :: mode, rest_needed
    real(dp), intent(in) :: t_settle, t_check, rest_ke, rest_speed, rest_region, overlap_limit
    integer(ip), intent(out) :: ierr
    call clear_error()
    if (.not. initialised) then
      call set_error(ierr, TAPDEM_ERR_STATE, 'pour: no simulation is set up'); return
    end if
    call begin_pour(mode, t_settle, t_check, rest_ke, rest_speed, rest_needed, rest_region, overlap_limit, ierr)
  end subroutine api_begin_pour

  !> The driver's rules without beginning anything: the direction of tap `number` for `choice`
  !> (0 for an unknown choice), and fits = 1 if a tap with a relaxation (bound) of t_relax begun
  !> now ends by tmax, with t_end the latest time it ends.
  subroutine api_tap_rules(choice, number, t_relax, direction, fits, t_end)
    integer(ip), intent(in) :: choice, number
    real(dp), intent(in) :: t_relax
    integer(ip), intent(out) :: direction, fits
    real(dp), intent(out) :: t_end
    direction = tap_direction_of(choice, number)
    fits = 0; t_end = 0.0_dp
    if (.not. initialised) return
    t_end = tap_end_bound(t_relax)
    fits = merge(1, 0, tap_fits(t_relax))
  end subroutine api_tap_rules

  !> Advance the cycle in progress by at most max_steps steps; done = 1 once it has finished.
  subroutine api_cycle_advance(max_steps, done, ierr)
    integer(i8), intent(in) :: max_steps
    integer(ip), intent(out) :: done, ierr
    call clear_error()
    done = 0
    if (.not. initialised) then
      call set_error(ierr, TAPDEM_ERR_STATE, 'tap: no simulation is set up'); return
    end if
    if (max_steps < 0) then
      call set_error(ierr, TAPDEM_ERR_VALUE, 'tap: the number of steps must be >= 0'); return
    end if
    call cycle_advance(max_steps, done, ierr)
  end subroutine api_cycle_advance

  !> The cycle's record: rs = [largest overlap / smaller radius at the checks, KE_trans/sum(m|g|d) and
  !> max speed/sqrt(|g| d_max) at the last check]; is = [phase, label, steps, relaxation steps,
  !> relaxation bound in steps, 1 if ended by the rest criterion].
  subroutine api_cycle_state(rs, is)
    real(dp), intent(out) :: rs(3)
    integer(i8), intent(out) :: is(6)
    rs = [cyc_max_overlap, cyc_last_ke, cyc_last_speed]
    is = [int(cyc_phase, i8), int(cyc_label, i8), cyc_steps, cyc_relax_steps, cyc_relax_max, &
          merge(1_i8, 0_i8, cyc_at_rest)]
  end subroutine api_cycle_state

  !> Sizes of a checkpoint: particles, Verlet pairs, the lengths of the scalar vectors and of the
  !> scene record (tapdem_checkpoint).
  subroutine api_checkpoint_size(np, npr, nrs, nis, nrec, ierr)
    integer(ip), intent(out) :: np, npr, nrs, nis, nrec, ierr
    np = n; npr = npairs; nrs = N_REAL_SCALARS; nis = N_INT_SCALARS; nrec = 0
    ierr = TAPDEM_OK
    if (N_BOX_WALLS /= 5 .or. N_FLOOR_WALLS /= 8 .or. N_FLOOR_SCALARS /= 16 .or. N_INT_SCALARS /= 32 .or. &
        N_REAL_SCALARS /= 32) then   ! the literal sizes of api_checkpoint_get and _set
      call set_error(ierr, TAPDEM_ERR_STATE, 'checkpoint: the build''s wall slots do not match the API''s sizes'); return
    end if
    if (.not. initialised) then
      call set_error(ierr, TAPDEM_ERR_STATE, 'checkpoint: no simulation is set up'); return
    end if
    if (grow_on) then
      call set_error(ierr, TAPDEM_ERR_STATE, GROWING_MESSAGE); return
    end if
    nrec = len(scene_record(scene_params))
  end subroutine api_checkpoint_size

  !> The complete state (tapdem_checkpoint): particle arrays, Verlet table with histories, wall
  !> lists with histories, the packed scalars, and the scene record as character codes (nrec of
  !> api_checkpoint_size).
  subroutine api_checkpoint_get(np, npr, nrec, xo, io, vo, wo, fo, to, ro, fi, pa, hr, hd, wl, whr, whd, so, rs, is, &
                                sl, fl, fhr, fhd, fs, rc, ierr)
    integer(ip), intent(in) :: np, npr
    real(dp), intent(out) :: xo(3, np), vo(3, np), wo(3, np), fo(3, np), to(3, np), ro(np)
    integer(ip), intent(out) :: io(3, np), fi(np + 1), pa(npr), hd(npr), wl(np, 5), whd(5, np), so(np)
    real(dp), intent(out) :: hr(6, npr), whr(6, 5, np)
    real(dp), intent(out) :: rs(32)
    integer(i8), intent(out) :: is(32)
    integer(ip), intent(out) :: sl(3, np)
    ! the rough floor's slots (literal sizes for f2py: N_FLOOR_WALLS = 8, N_FLOOR_SCALARS = 16)
    integer(ip), intent(out) :: fl(np, 8), fhd(8, np)
    real(dp), intent(out) :: fhr(6, 8, np)
    integer(i8), intent(out) :: fs(16)
    integer(ip), intent(in) :: nrec
    integer(ip), intent(out) :: rc(nrec)
    integer(ip), intent(out) :: ierr
    character(len=:), allocatable :: rec
    integer :: k
    rc = 0
    if (.not. initialised .or. np /= n .or. npr /= npairs) then
      call set_error(ierr, TAPDEM_ERR_STATE, 'checkpoint: no simulation of these sizes is set up'); return
    end if
    rec = scene_record(scene_params)
    if (len(rec) /= nrec) then
      call set_error(ierr, TAPDEM_ERR_STATE, 'checkpoint: the scene record is not of the size asked for'); return
    end if
    ierr = TAPDEM_OK
    call get_arrays(np, npr, xo, io, vo, wo, fo, to, ro, fi, pa, hr, hd, wl, whr, whd, sl, so, fl, fhr, fhd, fs)
    call pack_scalars(rs, is)
    do k = 1, nrec
      rc(k) = iachar(rec(k:k))
    end do
  end subroutine api_checkpoint_get

  !> Restore a state of api_checkpoint_get under a scene (refused if it belongs to another: its
  !> time step, its sphere count, or a field of its scene record that `allow`, Scene field names
  !> separated by spaces, does not name; a refused state leaves the simulation as it was).
  !> npairs: the pairs of the table; the pair arrays have nps >= max(npairs, 1) entries, of which
  !> the first npairs are read (f2py cannot pass arrays of length 0: Python pads a table of no
  !> pairs with one unused entry). nrec: the length of the scene record, whose character codes are
  !> the first nrec of rc (0: a checkpoint without a record; rc is then one unused entry).
  subroutine api_checkpoint_set(slot, serial, npairs, np, nps, xi, ii, vi, wi, fi_, ti, ri, fi, pa, hr, hd, wl, whr, &
                                whd, si, rs, is, sl, fl, fhr, fhd, fs, nrec, nrc, rc, allow, ierr)
    integer(ip), intent(in) :: np, nps, npairs
    real(dp), intent(in) :: xi(3, np), vi(3, np), wi(3, np), fi_(3, np), ti(3, np), ri(np)
    integer(ip), intent(in) :: ii(3, np), fi(np + 1), pa(nps), hd(nps), wl(np, 5), whd(5, np), si(np)
    real(dp), intent(in) :: hr(6, nps), whr(6, 5, np)
    real(dp), intent(in) :: rs(32)
    integer(i8), intent(in) :: is(32)
    integer(ip), intent(in) :: sl(3, np)
    integer(ip), intent(in) :: fl(np, 8), fhd(8, np)
    real(dp), intent(in) :: fhr(6, 8, np)
    integer(i8), intent(in) :: fs(16)
    integer(ip), intent(in) :: nrec, nrc
    integer(ip), intent(in) :: rc(nrc)
    character(len=*), intent(in) :: allow
    integer(ip), intent(out) :: ierr
    integer(ip), intent(in) :: slot, serial
    type(params_t) :: p
    character(len=:), allocatable :: rec
    integer :: k
    call clear_error()
    if (npairs < 0 .or. npairs > nps) then
      call set_error(ierr, TAPDEM_ERR_VALUE, 'checkpoint: the table pairs do not match the pair arrays'); return
    end if
    if (nrec < 0 .or. nrec > nrc .or. any(rc(1:max(nrec, 0)) < 32) .or. any(rc(1:max(nrec, 0)) > 126)) then
      call set_error(ierr, TAPDEM_ERR_VALUE, 'checkpoint: the scene record is not a line of printable ASCII'); return
    end if
    allocate(character(len=nrec) :: rec)
    do k = 1, nrec
      rec(k:k) = achar(rc(k))
    end do
    call fetch_scene(slot, serial, p, ierr)
    if (ierr /= TAPDEM_OK) return
    call restore_state(p, np, npairs, xi, ii, vi, wi, fi_, ti, ri, fi, pa(1:npairs), hr(:, 1:npairs), hd(1:npairs), &
                       wl, whr, whd, sl, si, rs, is, fl, fhr, fhd, fs, rec, allow, ierr)
  end subroutine api_checkpoint_set

  !> Bulk solids fraction of the lowest `fraction` of the fill height and the fill height [m]
  !> (the tapdem-sim measurement, docs/model.md sec. 9, D9).
  subroutine api_bulk_solids_fraction(fraction, nu, height, ierr)
    real(dp), intent(in) :: fraction
    real(dp), intent(out) :: nu, height
    integer(ip), intent(out) :: ierr
    nu = 0.0_dp; height = 0.0_dp
    if (.not. initialised) then
      call set_error(ierr, TAPDEM_ERR_STATE, 'bulk_solids_fraction: no simulation is set up'); return
    end if
    if (.not. (fraction > 0.0_dp .and. fraction <= 1.0_dp)) then
      call set_error(ierr, TAPDEM_ERR_VALUE, 'fraction: must be in (0, 1]'); return
    end if
    ierr = TAPDEM_OK
    call bulk_solids_fraction(fraction, nu, height)
  end subroutine api_bulk_solids_fraction

  !> The number of OpenMP threads of the core (1 .. MAX_THREADS; more than 1 needs OpenMP in the
  !> build). It holds for this process until set again.
  subroutine api_set_threads(nt, ierr)
    integer(ip), intent(in) :: nt
    integer(ip), intent(out) :: ierr
    logical :: ok
    character(len=120) :: msg
    ierr = TAPDEM_OK
    call set_threads(nt, ok)
    if (ok) return
    if (nt >= 1 .and. nt <= MAX_THREADS) then
      write(msg, '(a,i0,a)') 'threads = ', nt, ': this build of tapdem has no OpenMP, only threads = 1 runs'
    else
      write(msg, '(a,i0,a,i0)') 'threads = ', nt, ' is not allowed: an integer from 1 to ', MAX_THREADS
    end if
    call set_error(ierr, TAPDEM_ERR_VALUE, trim(msg))
  end subroutine api_set_threads

  !> Spatial sorting at the table rebuilds: 1 on, 0 off (the default). A memory layout, not
  !> physics: with it on, only the order of the sums over particles and contacts changes, and
  !> with it the last bits (docs/performance.md, "Spatial sorting"). It holds for this process
  !> until set again, as the thread count does.
  subroutine api_set_sort(flag, ierr)
    integer(ip), intent(in) :: flag
    integer(ip), intent(out) :: ierr
    ierr = TAPDEM_OK
    if (flag /= 0 .and. flag /= 1) then
      call set_error(ierr, TAPDEM_ERR_VALUE, 'sort: must be 0 (off) or 1 (on)'); return
    end if
    sort_on = flag == 1
  end subroutine api_set_sort

  !> Diagnostic of the sorting: whether it is on, the rebuilds since set-up or restore that changed
  !> the order of the slots, and the particle (0-based original index) held in each slot.
  subroutine api_sort_state(np, on, sorts, ids, ierr)
    integer(ip), intent(in) :: np
    integer(ip), intent(out) :: on
    integer(i8), intent(out) :: sorts
    integer(ip), intent(out) :: ids(np)
    integer(ip), intent(out) :: ierr
    on = merge(1, 0, sort_on); sorts = 0; ids = 0
    if (.not. initialised .or. np /= n) then
      call set_error(ierr, TAPDEM_ERR_STATE, 'sort_state: no simulation of this size is set up'); return
    end if
    ierr = TAPDEM_OK
    sorts = n_sorts
    ids = slot_id - 1
  end subroutine api_sort_state

  !> The thread count set, and how many threads ran the last threaded pair kernel (0: none yet).
  subroutine api_threads(requested, team)
    integer(ip), intent(out) :: requested, team
    requested = omp_threads
    team = last_team
  end subroutine api_threads

  !> The codes and slot names that Python shares with the core, as "name=value ..." (value: the
  !> code, or the 1-based slot). which: 'errors' (status codes of tapdem_errors), 'scalars' (slots
  !> of api_scalars), 'cycle_real' and 'cycle_int' (slots of api_cycle_state), 'phases' (cycle
  !> phases), 'directions' (tap directions), 'relax' (the rest criterion and fault limit by
  !> default, tapdem_cycle). Python reads its copies from here (tapdem._backend).
  subroutine api_codes(which, text)
    character(len=*), intent(in) :: which
    character(len=1024), intent(out) :: text
    select case (which)
    case ('errors')
      write(text, '(7(a,i0))') 'ok=', TAPDEM_OK, ' parse=', TAPDEM_ERR_PARSE, ' value=', TAPDEM_ERR_VALUE, &
           ' state=', TAPDEM_ERR_STATE, ' numeric=', TAPDEM_ERR_NUMERIC, ' io=', TAPDEM_ERR_IO, ' alloc=', TAPDEM_ERR_ALLOC
    case ('scalars')      ! the order of `out` in api_scalars
      text = 'time=1 dt=2 steps=3 kinetic_energy=4 elastic_energy=5 gravitational_energy=6 table_pairs=7 ' // &
             'particle_contacts=8 wall_contacts=9 max_overlap=10 table_rebuilds=11 floor_y=12 floor_x=13 ' // &
             'wall_x=14 tap_in_progress=15 boundary_work=16 sleeping=17 asleep_particle_steps=18'
    case ('cycle_real')   ! the order of rs in api_cycle_state
      text = 'max_overlap=1 rest_ke=2 rest_speed=3'
    case ('cycle_int')    ! the order of is in api_cycle_state
      text = 'phase=1 label=2 steps=3 relax_steps=4 relax_max=5 at_rest=6'
    case ('phases')
      write(text, '(4(a,i0))') 'idle=', PHASE_IDLE, ' moving=', PHASE_MOVING, ' relaxing=', PHASE_RELAXING, &
           ' done=', PHASE_DONE
    case ('directions')
      write(text, '(3(a,i0))') 'vertical=', TAP_VERTICAL, ' horizontal=', TAP_HORIZONTAL, ' alternating=', &
           TAP_ALTERNATING
    case ('checkpoint')   ! the checkpoint's arrays in argument order, with their kinds
      text = CHECKPOINT_ARRAYS
    case ('limits')       ! the limits the core enforces
      write(text, '(a,i0)') 'max_threads=', MAX_THREADS
    case ('driver')       ! tapdem_driver's constants
      write(text, '(a,es24.17)') 'bulk_region=', BULK_REGION
    case ('relax')
      write(text, '(a,es24.17,a,es24.17,a,es24.17,a,i0,a,es24.17,a,a,a,es24.17)') 'rest_ke=', REST_KE_DEFAULT, &
           ' rest_speed=', REST_SPEED_DEFAULT, ' check_interval=', CHECK_INTERVAL_DEFAULT, &
           ' rest_checks=', REST_CHECKS_DEFAULT, ' overlap_limit=', OVERLAP_LIMIT_DEFAULT, &
           ' mode=', trim(merge('rest ', 'fixed', RELAX_MODE_DEFAULT == 1)), ' rest_region=', REST_REGION_DEFAULT
    case default
      text = ''
    end select
  end subroutine api_codes

  subroutine api_release()
    call release_simulation()
  end subroutine api_release
end module tapdem_api
