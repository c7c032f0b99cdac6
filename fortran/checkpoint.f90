!> The complete state of a simulation as plain arrays, and back: particles (half-step velocities
!> and the forces of the current step included), the Verlet table with every pair's contact history,
!> the wall lists and wall histories, the boundary, the clocks, the MSD sums and the tap cycle in
!> progress, and the state of the sleeping spheres (tapdem_sleep: counters and flags by slot, an array of
!> its own that checkpoints written before it existed do not have: read as every sphere awake, counters 0).
!> Restoring it and stepping on gives bit-for-bit the trajectory that was never stopped.
!> The scalars are packed in two fixed-length vectors whose slots are listed in pack_scalars;
!> tapdem-sim writes the same arrays to an unformatted stream file.
!> The particle arrays (positions, images, velocities, spins, forces, torques, radii) are in the
!> particles' original order; the contact data (Verlet table, pair histories, wall lists, wall
!> histories) index the core's slots, and slot s holds particle slot_id(s) (the identity unless
!> spatial sorting has permuted them), which the checkpoint stores too, so that a restore puts
!> every particle back into its slot and continues bit for bit. Format 1 (before slot_id) is read
!> with the identity.
!> The wall arrays hold the box's five wall slots (N_BOX_WALLS) as they always have; the slots of
!> a rough floor's colours (N_FLOOR_WALLS, tapdem_container) are arrays of their own with their
!> flags and list lengths (floor scalars), which checkpoints written before them do not have: read
!> as no rough floor.
!> A checkpoint also records the scene it was taken under (scene_record: the text "name=value ..."
!> of every field but those of the tap protocol, by legacy name), and a restore under a scene where
!> one of them differs is refused with a message naming each, unless the caller allows it by its
!> Scene field name (a deliberate change, say of the wall friction). Checkpoints written before the
!> record existed have none, and only their time step and sphere count are checked.
module tapdem_checkpoint
  use tapdem_kinds, only: dp, ip, i8
  use tapdem_errors, only: TAPDEM_OK, TAPDEM_ERR_VALUE, TAPDEM_ERR_STATE, TAPDEM_ERR_IO, TAPDEM_ERR_ALLOC, set_error
  use tapdem_params, only: params_t, time_step, n_free
  use tapdem_param_table, only: N_RECORDED, RECORDED, RECORDED_KIND, RECORDED_FIELD, RECORDED_LABEL, &
                                table_real, table_int, table_str
  use tapdem_state, only: scene_params, initialised, n, x, images, v, w, force, torque, radius, dt, time, nstep, &
                          shortcuts, msd_on, floor_u, floor_v, wall_u, wall_v, motion, motion_t0, &
                          motion_amp, motion_omega, msd_sum, msd_steps, acc_disp, n_rebuilds, boundary_work, &
                          cyc_phase, cyc_mode, cyc_label, cyc_steps, cyc_relax_steps, cyc_relax_max, &
                          cyc_check_steps, cyc_rest_count, cyc_rest_needed, cyc_at_rest, cyc_rest_ke, &
                          cyc_rest_speed, cyc_rest_region, cyc_overlap_limit, cyc_max_overlap, cyc_last_ke, &
                          cyc_last_speed, slot_id, grow_on
  use tapdem_neighbours
  use tapdem_contacts, only: h_dmax, h_s, h_tstar, h_nold, h_dir, wh_dmax, wh_s, wh_tstar, wh_nold, wh_dir, &
                             sync_histories
  use tapdem_sleep, only: sleep_get, sleep_set, asleep_steps
  use tapdem_protocol, only: release_simulation, allocate_particles, derive_constants, derive_masses, scene_count
  implicit none
  private
  public :: CHECKPOINT_FORMAT, N_REAL_SCALARS, N_INT_SCALARS, N_FLOOR_SCALARS, pack_scalars, get_arrays, restore_state

  !> A checkpoint is refused while the radii of a pour by growing radii grow: the growth is not part
  !> of the saved state (it lasts a small part of the pour's settling, which a run file does not cut).
  character(len=*), parameter :: GROWING_MESSAGE = 'checkpoint: not while the radii of a pour grow ' // &
       '(pour_method = grow); advance the pour until they have reached their final size'
  public :: write_checkpoint_file, read_checkpoint_file, scene_record, check_scene_record, GROWING_MESSAGE

  integer(i8), parameter :: CHECKPOINT_FORMAT = 2    !< 2: with slot_id; format 1 is still read
  integer, parameter :: N_REAL_SCALARS = 32, N_INT_SCALARS = 32
  !> the floor scalars: wall_active (0/1), then wall_count, of the slots N_BOX_WALLS + 1 .. N_WALLS
  integer, parameter :: N_FLOOR_SCALARS = 2 * N_FLOOR_WALLS
  character(len=8), parameter :: FILE_MAGIC = 'TAPDEMCK'

contains

  !> The scene record of scene p: "name=value" for every recorded field (RECORDED, from the table
  !> of parameters: every field but those of the tap protocol) and the particle groups (ngroups,
  !> number(k), radius(k)), separated by single spaces. A real is written with the fewest digits
  !> that read back as the same double, so two records hold the same text exactly when the values
  !> are the same.
  function scene_record(p) result(text)
    type(params_t), intent(in) :: p
    character(len=:), allocatable :: text
    character(len=40) :: val
    real(dp) :: r
    integer(ip) :: iv, k
    logical :: ok
    write(val, '(i0)') p%n_groups
    text = 'ngroups=' // trim(val)
    do k = 1, p%n_groups
      write(val, '(i0)') p%group_count(k)
      text = text // ' ' // 'number(' // achar(iachar('0') + k) // ')=' // trim(val)
      text = text // ' ' // 'radius(' // achar(iachar('0') + k) // ')=' // trim(shortest(p%group_radius(k)))
    end do
    do k = 1, N_RECORDED
      select case (RECORDED_KIND(k))
      case ('r')
        call table_real(p, trim(RECORDED(k)), r, ok)
        val = shortest(r)
      case ('i', 'b')
        call table_int(p, trim(RECORDED(k)), iv, ok)
        write(val, '(i0)') iv
      case default
        call table_str(p, trim(RECORDED(k)), val, ok)
      end select
      text = text // ' ' // trim(RECORDED(k)) // '=' // trim(val)
    end do
  end function scene_record

  !> x with the fewest significant digits (2 to 17) that read back as x.
  function shortest(x) result(s)
    real(dp), intent(in) :: x
    character(len=40) :: s
    character(len=16) :: fmt
    real(dp) :: back
    integer :: d, ios
    do d = 2, 17
      write(fmt, '(a,i0,a,i0,a)') '(es', d + 8, '.', d - 1, ')'
      write(s, fmt) x
      read(s, *, iostat=ios) back
      if (ios == 0 .and. back == x) exit
    end do
    s = adjustl(s)
  end function shortest

  !> Refuse a checkpoint whose scene record `stored` names a value that differs in scene p, unless
  !> its Scene field is one of the space-separated names of `allow`. An empty record (a checkpoint
  !> written before records existed) is not checked; a name that p's record lacks (a field the
  !> build does not know) is passed over. The message names every field that differs, with both
  !> values.
  subroutine check_scene_record(p, stored, allow, ierr)
    type(params_t), intent(in) :: p
    character(len=*), intent(in) :: stored, allow
    integer(ip), intent(out) :: ierr
    character(len=:), allocatable :: list
    ierr = TAPDEM_OK
    list = record_differences(p, stored, allow)
    if (len(list) == 0) return
    call set_error(ierr, TAPDEM_ERR_VALUE, 'checkpoint: it was taken under another scene: ' // list // &
         ' (a restore that changes them on purpose names their fields in allow)')
  end subroutine check_scene_record

  !> The entries of the scene record `stored` that differ in scene p and whose Scene field `allow`
  !> does not name, as "label OLD in the checkpoint, NEW in this scene; ..." ('' if none; at most
  !> eight are listed).
  function record_differences(p, stored, allow) result(msg)
    type(params_t), intent(in) :: p
    character(len=*), intent(in) :: stored, allow
    character(len=:), allocatable :: msg
    character(len=:), allocatable :: now, name, old, new, label, field
    integer :: a, b, e, q, nbad
    msg = ''
    if (len_trim(stored) == 0) return
    now = ' ' // scene_record(p) // ' '
    nbad = 0
    a = 1
    do while (a <= len(stored))
      if (stored(a:a) == ' ') then
        a = a + 1; cycle
      end if
      b = index(stored(a:), ' ')
      b = merge(len(stored), a + b - 2, b == 0)
      e = index(stored(a:b), '=')
      if (e > 1) then
        name = stored(a:a + e - 2)
        old = stored(a + e:b)
        q = index(now, ' ' // name // '=')
        if (q > 0) then
          q = q + len(name) + 2
          new = now(q:q + index(now(q:), ' ') - 2)
          if (new /= old) then
            call describe(name, label, field)
            if (index(' ' // trim(allow) // ' ', ' ' // field // ' ') == 0) then
              nbad = nbad + 1
              if (nbad <= 8) msg = msg // merge('; ', '  ', nbad > 1) // label // ' ' // old // &
                                   ' in the checkpoint, ' // new // ' in this scene'
            end if
          end if
        end if
      end if
      a = b + 2
    end do
    if (nbad > 8) msg = msg // '; and more'
    if (nbad > 0) msg = msg(3:)
  end function record_differences

  !> " (label OLD in the checkpoint, NEW in this scene; ...)" of every field of the record that
  !> differs in scene p, allowed or not ('' if none or no record).
  function differing(p, rec) result(text)
    type(params_t), intent(in) :: p
    character(len=*), intent(in) :: rec
    character(len=:), allocatable :: text
    text = record_differences(p, rec, '')
    if (len(text) > 0) text = ' (' // text // ')'
  end function differing

  !> How a message names a record entry, and its Scene field (what `allow` names).
  subroutine describe(name, label, field)
    character(len=*), intent(in) :: name
    character(len=:), allocatable, intent(out) :: label, field
    integer :: k
    if (name == 'ngroups') then
      label = 'extra_groups (the number of particle groups)'; field = 'extra_groups'; return
    else if (name == 'number(1)') then
      label = 'n_particles (number(1))'; field = 'n_particles'; return
    else if (name == 'radius(1)') then
      label = 'radius (radius(1))'; field = 'radius'; return
    else if (index(name, 'number(') == 1 .or. index(name, 'radius(') == 1) then
      label = 'extra_groups (' // name // ')'; field = 'extra_groups'; return
    end if
    do k = 1, N_RECORDED
      if (trim(RECORDED(k)) == name) then
        label = trim(RECORDED_LABEL(k)); field = trim(RECORDED_FIELD(k)); return
      end if
    end do
    label = name; field = name
  end subroutine describe

  !> Scalars of the state. Reals: 1 time, 2 dt, 3-5 floor_u, 6-8 floor_v, 9-11 wall_u, 12-14 wall_v,
  !> 15 motion_t0, 16 motion_amp, 17 motion_omega, 18-20 msd_sum, 21 acc_disp, 22 rest_ke,
  !> 23 rest_speed, 24 overlap_limit, 25 max_overlap, 26 last_ke, 27 last_speed, 28 boundary_work,
  !> 29 rest_region (0 in checkpoints written before it existed: read as 1, every sphere).
  !> Integers: 1 format, 2 n, 3 npairs, 4 nstep, 5 motion, 6 msd_steps, 7 msd_on, 8 n_rebuilds,
  !> 9 shortcuts, 10-14 wall_active, 15-19 wall_count, 20 cyc_phase, 21 cyc_mode, 22 cyc_label,
  !> 23 cyc_steps, 24 cyc_relax_steps, 25 cyc_relax_max, 26 cyc_check_steps, 27 cyc_rest_count,
  !> 28 cyc_rest_needed, 29 cyc_at_rest, 30 the sphere count of the scene it was taken under (0 in
  !> checkpoints written before it existed), 31 the sum over the steps of the spheres asleep
  !> (tapdem_sleep; 0 before it existed).
  subroutine pack_scalars(rs, is)
    real(dp), intent(out) :: rs(N_REAL_SCALARS)
    integer(i8), intent(out) :: is(N_INT_SCALARS)
    integer :: k
    rs = 0.0_dp; is = 0
    rs(1) = time; rs(2) = dt; rs(3:5) = floor_u; rs(6:8) = floor_v; rs(9:11) = wall_u; rs(12:14) = wall_v
    rs(15) = motion_t0; rs(16) = motion_amp; rs(17) = motion_omega; rs(18:20) = msd_sum; rs(21) = acc_disp
    rs(22) = cyc_rest_ke; rs(23) = cyc_rest_speed; rs(24) = cyc_overlap_limit; rs(25) = cyc_max_overlap
    rs(26) = cyc_last_ke; rs(27) = cyc_last_speed; rs(28) = boundary_work; rs(29) = cyc_rest_region
    is(1) = CHECKPOINT_FORMAT; is(2) = n; is(3) = npairs; is(4) = nstep; is(5) = motion; is(6) = msd_steps
    is(7) = merge(1, 0, msd_on); is(8) = n_rebuilds; is(9) = merge(1, 0, shortcuts)
    do k = 1, N_BOX_WALLS
      is(9 + k) = merge(1, 0, wall_active(k))
      is(14 + k) = wall_count(k)
    end do
    is(20) = cyc_phase; is(21) = cyc_mode; is(22) = cyc_label; is(23) = cyc_steps; is(24) = cyc_relax_steps
    is(25) = cyc_relax_max; is(26) = cyc_check_steps; is(27) = cyc_rest_count; is(28) = cyc_rest_needed
    is(29) = merge(1, 0, cyc_at_rest)
    is(30) = scene_count
    is(31) = asleep_steps
  end subroutine pack_scalars

  subroutine unpack_scalars(rs, is)
    real(dp), intent(in) :: rs(N_REAL_SCALARS)
    integer(i8), intent(in) :: is(N_INT_SCALARS)
    integer :: k
    time = rs(1); dt = rs(2); floor_u = rs(3:5); floor_v = rs(6:8); wall_u = rs(9:11); wall_v = rs(12:14)
    motion_t0 = rs(15); motion_amp = rs(16); motion_omega = rs(17); msd_sum = rs(18:20); acc_disp = rs(21)
    cyc_rest_ke = rs(22); cyc_rest_speed = rs(23); cyc_overlap_limit = rs(24); cyc_max_overlap = rs(25)
    cyc_last_ke = rs(26); cyc_last_speed = rs(27); boundary_work = rs(28)
    cyc_rest_region = merge(rs(29), 1.0_dp, rs(29) > 0.0_dp)
    nstep = is(4); motion = int(is(5), ip); msd_steps = is(6); msd_on = is(7) /= 0; n_rebuilds = is(8)
    shortcuts = is(9) /= 0
    do k = 1, N_BOX_WALLS
      wall_active(k) = is(9 + k) /= 0
      wall_count(k) = int(is(14 + k), ip)
    end do
    cyc_phase = int(is(20), ip); cyc_mode = int(is(21), ip); cyc_label = int(is(22), ip); cyc_steps = is(23)
    cyc_relax_steps = is(24); cyc_relax_max = is(25); cyc_check_steps = is(26)
    cyc_rest_count = int(is(27), ip); cyc_rest_needed = int(is(28), ip); cyc_at_rest = is(29) /= 0
  end subroutine unpack_scalars

  !> Copy the arrays of the state out. hr(:, a) = [dmax, s(3), tstar, nold] of pair a;
  !> whr(:, k, i) the same for slot i and wall k; sl(:, i) = [steps below the sleep threshold,
  !> asleep (0/1), contacts at the last sleep update] of slot i (tapdem_sleep); so = slot_id. The
  !> particle arrays xo .. ro are in original order, the rest in slot order (module header).
  subroutine get_arrays(np, npr, xo, io, vo, wo, fo, to, ro, fi, pa, hr, hd, wl, whr, whd, sl, so, fl, fhr, fhd, fs)
    integer(ip), intent(in) :: np, npr
    real(dp), intent(out) :: xo(3, np), vo(3, np), wo(3, np), fo(3, np), to(3, np), ro(np)
    integer(ip), intent(out) :: io(3, np), fi(np + 1), pa(npr), hd(npr), wl(np, N_BOX_WALLS), whd(N_BOX_WALLS, np)
    integer(ip), intent(out) :: sl(3, np)
    real(dp), intent(out) :: hr(6, npr), whr(6, N_BOX_WALLS, np)
    integer(ip), intent(out) :: so(np)
    integer(ip), intent(out) :: fl(np, N_FLOOR_WALLS), fhd(N_FLOOR_WALLS, np)
    real(dp), intent(out) :: fhr(6, N_FLOOR_WALLS, np)
    integer(i8), intent(out) :: fs(N_FLOOR_SCALARS)
    xo(:, slot_id) = x; io(:, slot_id) = images; vo(:, slot_id) = v; wo(:, slot_id) = w
    fo(:, slot_id) = force; to(:, slot_id) = torque; ro(slot_id) = radius
    call sleep_get(sl)
    call pack_histories(hr, whr, fhr)
    fi = first(1:n + 1); pa = partner(1:npairs); hd = h_dir(1:npairs)
    wl = wall_list(:, 1:N_BOX_WALLS); whd = wh_dir(1:N_BOX_WALLS, :); so = slot_id
    fl = wall_list(:, N_BOX_WALLS + 1:N_WALLS); fhd = wh_dir(N_BOX_WALLS + 1:N_WALLS, :)
    call pack_floor_scalars(fs)
  end subroutine get_arrays

  !> The floor scalars of the state (module header).
  subroutine pack_floor_scalars(fs)
    integer(i8), intent(out) :: fs(N_FLOOR_SCALARS)
    integer :: k
    do k = 1, N_FLOOR_WALLS
      fs(k) = merge(1, 0, wall_active(N_BOX_WALLS + k))
      fs(N_FLOOR_WALLS + k) = wall_count(N_BOX_WALLS + k)
    end do
  end subroutine pack_floor_scalars

  !> The real parts of the pair and wall contact histories, packed as get_arrays documents.
  subroutine pack_histories(hr, whr, fhr)
    real(dp), intent(out) :: hr(6, npairs), whr(6, N_BOX_WALLS, n), fhr(6, N_FLOOR_WALLS, n)
    integer :: b, f
    call sync_histories()               ! h_dir too is up to date from here
    hr(1, :) = h_dmax(1:npairs); hr(2:4, :) = h_s(:, 1:npairs); hr(5, :) = h_tstar(1:npairs)
    hr(6, :) = h_nold(1:npairs)
    b = N_BOX_WALLS; f = b + 1
    whr(1, :, :) = wh_dmax(1:b, :); whr(2:4, :, :) = wh_s(:, 1:b, :); whr(5, :, :) = wh_tstar(1:b, :)
    whr(6, :, :) = wh_nold(1:b, :)
    fhr(1, :, :) = wh_dmax(f:, :); fhr(2:4, :, :) = wh_s(:, f:, :); fhr(5, :, :) = wh_tstar(f:, :)
    fhr(6, :, :) = wh_nold(f:, :)
  end subroutine pack_histories

  !> Rebuild the state of scene p from the arrays of get_arrays and the scalars of pack_scalars
  !> (format 1: si is not read, the slots are the identity). rec: the checkpoint's scene record
  !> ('' if it has none); allow: the Scene fields, separated by spaces, that may differ from it on
  !> purpose. Every check comes before anything is released: a refused checkpoint leaves the
  !> simulation in the core as it was.
  subroutine restore_state(p, np, npr, xi, ii, vi, wi, fi_, ti, ri, fi, pa, hr, hd, wl, whr, whd, sl, si, rs, is, &
                           fl, fhr, fhd, fs, rec, allow, ierr)
    type(params_t), intent(in) :: p
    integer(ip), intent(in) :: np, npr
    real(dp), intent(in) :: xi(3, np), vi(3, np), wi(3, np), fi_(3, np), ti(3, np), ri(np)
    integer(ip), intent(in) :: ii(3, np), fi(np + 1), pa(npr), hd(npr), wl(np, N_BOX_WALLS), whd(N_BOX_WALLS, np)
    integer(ip), intent(in) :: sl(3, np)
    real(dp), intent(in) :: hr(6, npr), whr(6, N_BOX_WALLS, np)
    integer(ip), intent(in) :: fl(np, N_FLOOR_WALLS), fhd(N_FLOOR_WALLS, np)
    real(dp), intent(in) :: fhr(6, N_FLOOR_WALLS, np)
    integer(i8), intent(in) :: fs(N_FLOOR_SCALARS)
    integer(ip), intent(in) :: si(np)
    real(dp), intent(in) :: rs(N_REAL_SCALARS)
    integer(i8), intent(in) :: is(N_INT_SCALARS)
    character(len=*), intent(in) :: rec, allow
    integer(ip), intent(out) :: ierr
    integer(ip) :: i, k, st
    integer :: b, f
    integer(ip), allocatable :: ids(:)
    logical, allocatable :: seen(:)
    character(len=200) :: buf

    ierr = TAPDEM_OK
    if (is(1) /= CHECKPOINT_FORMAT .and. is(1) /= 1) then
      write(buf, '(a,i0,a,i0)') 'checkpoint: format ', is(1), ' is not a supported format: 1 to ', CHECKPOINT_FORMAT
      call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf)); return
    end if
    ! a checkpoint belongs to one scene: its time step, and the sphere count of that scene (the
    ! fields of its scene record that differ, which say why, are named after them)
    if (.not. (rs(2) == time_step(p))) then
      write(buf, '(a,es14.7,a,es14.7,a)') 'checkpoint: it was taken with the time step ', rs(2), &
           ' s, but this scene has ', time_step(p), ' s: it belongs to another scene'
      call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf) // differing(p, rec)); return
    end if
    if (is(30) > 0 .and. is(30) /= n_free(p)) then
      write(buf, '(a,i0,a,i0,a)') 'checkpoint: it was taken under a scene of ', is(30), &
           ' spheres, but this scene has ', n_free(p), ': it belongs to another scene'
      call set_error(ierr, TAPDEM_ERR_VALUE, trim(buf) // differing(p, rec)); return
    end if
    call check_scene_record(p, rec, allow, ierr)
    if (ierr /= TAPDEM_OK) return
    if (is(2) /= np .or. is(3) /= npr .or. np < 1 .or. npr < 0) then
      call set_error(ierr, TAPDEM_ERR_VALUE, 'checkpoint: the array sizes do not match its scalars'); return
    end if
    if (fi(1) /= 1 .or. fi(np + 1) /= npr + 1 .or. any(fi(2:np + 1) < fi(1:np))) then
      call set_error(ierr, TAPDEM_ERR_VALUE, 'checkpoint: the Verlet table rows are not consistent'); return
    end if
    do i = 1, np
      if (any(pa(fi(i):fi(i + 1) - 1) <= i) .or. any(pa(fi(i):fi(i + 1) - 1) > np)) then
        call set_error(ierr, TAPDEM_ERR_VALUE, 'checkpoint: a Verlet table partner is out of range'); return
      end if
    end do
    do k = 1, N_BOX_WALLS
      if (is(14 + k) < 0 .or. is(14 + k) > np) then
        call set_error(ierr, TAPDEM_ERR_VALUE, 'checkpoint: a wall list length is out of range'); return
      end if
      if (any(wl(1:is(14 + k), k) < 1) .or. any(wl(1:is(14 + k), k) > np)) then
        call set_error(ierr, TAPDEM_ERR_VALUE, 'checkpoint: a wall list entry is out of range'); return
      end if
    end do
    do k = 1, N_FLOOR_WALLS
      if (fs(N_FLOOR_WALLS + k) < 0 .or. fs(N_FLOOR_WALLS + k) > np) then
        call set_error(ierr, TAPDEM_ERR_VALUE, 'checkpoint: a rough-floor list length is out of range'); return
      end if
      if (any(fl(1:fs(N_FLOOR_WALLS + k), k) < 1) .or. any(fl(1:fs(N_FLOOR_WALLS + k), k) > np)) then
        call set_error(ierr, TAPDEM_ERR_VALUE, 'checkpoint: a rough-floor list entry is out of range'); return
      end if
    end do
    if (.not. (ri(1) > 0.0_dp) .or. any(.not. (ri > 0.0_dp))) then
      call set_error(ierr, TAPDEM_ERR_VALUE, 'checkpoint: radii must be > 0'); return
    end if
    ! the particle of each slot: a permutation of 1 .. np
    if (is(1) == 1) then
      ids = [(i, i = 1, np)]
    else
      ids = si
    end if
    allocate(seen(np))
    seen = .false.
    do i = 1, np
      if (ids(i) < 1 .or. ids(i) > np) exit
      if (seen(ids(i))) exit
      seen(ids(i)) = .true.
    end do
    if (.not. all(seen)) then
      call set_error(ierr, TAPDEM_ERR_VALUE, 'checkpoint: the slot particles are not a permutation of 1 .. N'); return
    end if

    call release_simulation()
    call allocate_particles(np, ierr)
    if (ierr /= TAPDEM_OK) return
    call derive_constants(p)
    slot_id = ids
    x = xi(:, ids); images = ii(:, ids); v = vi(:, ids); w = wi(:, ids); force = fi_(:, ids)
    torque = ti(:, ids); radius = ri(ids)
    call derive_masses()
    call allocate_wall_history(ierr)
    if (ierr /= TAPDEM_OK) return
    allocate(first(np + 1), partner(npr), h_dmax(npr), h_s(3, npr), h_tstar(npr), h_nold(npr), h_dir(npr), stat=st)
    if (st /= 0) then
      call set_error(ierr, TAPDEM_ERR_ALLOC, 'checkpoint: cannot allocate the Verlet table'); return
    end if
    first = fi; partner = pa; h_dir = hd; npairs = npr
    h_dmax = hr(1, :); h_s = hr(2:4, :); h_tstar = hr(5, :); h_nold = hr(6, :)
    b = N_BOX_WALLS; f = b + 1
    wall_list(:, 1:b) = wl; wh_dir(1:b, :) = whd
    wh_dmax(1:b, :) = whr(1, :, :); wh_s(:, 1:b, :) = whr(2:4, :, :); wh_tstar(1:b, :) = whr(5, :, :)
    wh_nold(1:b, :) = whr(6, :, :)
    wall_list(:, f:) = fl; wh_dir(f:, :) = fhd
    wh_dmax(f:, :) = fhr(1, :, :); wh_s(:, f:, :) = fhr(2:4, :, :); wh_tstar(f:, :) = fhr(5, :, :)
    wh_nold(f:, :) = fhr(6, :, :)
    call unpack_scalars(rs, is)
    do k = 1, N_FLOOR_WALLS
      wall_active(b + k) = fs(k) /= 0
      wall_count(b + k) = int(fs(N_FLOOR_WALLS + k), ip)
    end do
    call sleep_set(sl, max(0_i8, is(31)))
    scene_count = int(merge(is(30), int(n_free(p), i8), is(30) > 0), ip)
    initialised = .true.
  end subroutine restore_state

  !> Write the state to an unformatted stream file, atomically: a temporary file is written and
  !> closed, then renamed over `path`, so a crash leaves the previous file intact.
  subroutine write_checkpoint_file(path, ierr)
    character(len=*), intent(in) :: path
    integer(ip), intent(out) :: ierr
    real(dp) :: rs(N_REAL_SCALARS)
    integer(i8) :: is(N_INT_SCALARS)
    integer :: u, ios, st
    real(dp), allocatable :: hr(:,:), whr(:,:,:), fhr(:,:,:), xo(:,:), vo(:,:), wo(:,:), fo(:,:), to(:,:), ro(:)
    integer(ip), allocatable :: io(:,:), sl(:,:)
    integer(i8) :: fs(N_FLOOR_SCALARS)
    character(len=:), allocatable :: rec
    ierr = TAPDEM_OK
    if (.not. initialised) then
      call set_error(ierr, TAPDEM_ERR_STATE, 'checkpoint: no simulation is set up'); return
    end if
    if (grow_on) then
      call set_error(ierr, TAPDEM_ERR_STATE, GROWING_MESSAGE); return
    end if
    call pack_scalars(rs, is)
    allocate(hr(6, npairs), whr(6, N_BOX_WALLS, n), fhr(6, N_FLOOR_WALLS, n), xo(3, n), vo(3, n), wo(3, n), &
             fo(3, n), to(3, n), ro(n), io(3, n), sl(3, n), stat=st)
    if (st /= 0) then
      call set_error(ierr, TAPDEM_ERR_ALLOC, 'checkpoint: cannot allocate buffers'); return
    end if
    call pack_histories(hr, whr, fhr)
    call pack_floor_scalars(fs)
    xo(:, slot_id) = x; io(:, slot_id) = images; vo(:, slot_id) = v; wo(:, slot_id) = w
    fo(:, slot_id) = force; to(:, slot_id) = torque; ro(slot_id) = radius
    call sleep_get(sl)
    open(newunit=u, file=path // '.tmp', access='stream', form='unformatted', status='replace', iostat=ios)
    if (ios /= 0) then
      call set_error(ierr, TAPDEM_ERR_IO, 'checkpoint: cannot write ' // path // '.tmp'); return
    end if
    rec = scene_record(scene_params)
    write(u, iostat=ios) FILE_MAGIC, is, rs, xo, io, vo, wo, fo, to, ro, first(1:n + 1), partner(1:npairs), &
                         hr, h_dir(1:npairs), wall_list(:, 1:N_BOX_WALLS), whr, wh_dir(1:N_BOX_WALLS, :), slot_id, &
                         sl, int(len(rec), i8), rec, fs, wall_list(:, N_BOX_WALLS + 1:N_WALLS), fhr, &
                         wh_dir(N_BOX_WALLS + 1:N_WALLS, :)
    close(u)
    if (ios /= 0) then
      call set_error(ierr, TAPDEM_ERR_IO, 'checkpoint: writing ' // path // '.tmp failed'); return
    end if
    call rename(path // '.tmp', path, ios)
    if (ios /= 0) call set_error(ierr, TAPDEM_ERR_IO, 'checkpoint: cannot rename ' // path // '.tmp to ' // path)
  end subroutine write_checkpoint_file

  !> Read a file of write_checkpoint_file and restore the state of scene p from it (refused if it
  !> was taken under another scene: tapdem-sim restarts the scene of its checkpoint).
  subroutine read_checkpoint_file(p, path, ierr)
    type(params_t), intent(in) :: p
    character(len=*), intent(in) :: path
    integer(ip), intent(out) :: ierr
    character(len=8) :: magic
    real(dp) :: rs(N_REAL_SCALARS)
    integer(i8) :: is(N_INT_SCALARS)
    integer :: u, ios, st
    integer(ip) :: np, npr
    real(dp), allocatable :: xi(:,:), vi(:,:), wi(:,:), fi_(:,:), ti(:,:), ri(:), hr(:,:), whr(:,:,:), fhr(:,:,:)
    integer(ip), allocatable :: ii(:,:), fi(:), pa(:), hd(:), wl(:,:), whd(:,:), si(:), sl(:,:), fl(:,:), fhd(:,:)
    integer(i8) :: fs(N_FLOOR_SCALARS)
    integer(i8) :: nrec
    character(len=:), allocatable :: rec
    ierr = TAPDEM_OK
    open(newunit=u, file=path, access='stream', form='unformatted', status='old', action='read', iostat=ios)
    if (ios /= 0) then
      call set_error(ierr, TAPDEM_ERR_IO, 'restart: cannot open ' // path); return
    end if
    read(u, iostat=ios) magic, is, rs
    if (ios /= 0 .or. magic /= FILE_MAGIC) then
      close(u)
      call set_error(ierr, TAPDEM_ERR_IO, 'restart: ' // path // ' is not a tapdem checkpoint file'); return
    end if
    if (is(2) < 1 .or. is(3) < 0 .or. is(2) > 100000000_i8 .or. is(3) > 2000000000_i8) then
      close(u)
      call set_error(ierr, TAPDEM_ERR_IO, 'restart: ' // path // ' has impossible sizes'); return
    end if
    np = int(is(2), ip); npr = int(is(3), ip)
    allocate(xi(3, np), vi(3, np), wi(3, np), fi_(3, np), ti(3, np), ri(np), hr(6, npr), whr(6, N_BOX_WALLS, np), &
             ii(3, np), fi(np + 1), pa(npr), hd(npr), wl(np, N_BOX_WALLS), whd(N_BOX_WALLS, np), si(np), sl(3, np), &
             fl(np, N_FLOOR_WALLS), fhr(6, N_FLOOR_WALLS, np), fhd(N_FLOOR_WALLS, np), stat=st)
    if (st /= 0) then
      close(u)
      call set_error(ierr, TAPDEM_ERR_ALLOC, 'restart: cannot allocate buffers'); return
    end if
    read(u, iostat=ios) xi, ii, vi, wi, fi_, ti, ri, fi, pa, hr, hd, wl, whr, whd
    if (ios == 0 .and. is(1) >= 2) read(u, iostat=ios) si
    if (ios /= 0) then
      close(u)
      call set_error(ierr, TAPDEM_ERR_IO, 'restart: ' // path // ' is truncated'); return
    end if
    ! the sleep state, at the end: a file written before it existed ends here (every sphere awake)
    read(u, iostat=ios) sl
    if (ios /= 0) sl = 0
    ! then the scene record: a file written before it existed has none (only dt and N are checked)
    rec = ''
    if (ios == 0) read(u, iostat=ios) nrec
    if (ios == 0 .and. nrec > 0 .and. nrec < 1000000_i8) then
      deallocate(rec)
      allocate(character(len=nrec) :: rec)
      read(u, iostat=ios) rec
      if (ios /= 0) rec = ''
    end if
    ! then the rough floor's slots: a file written before they existed has none (no rough floor)
    fs = 0; fl = 0; fhr = 0.0_dp; fhd = 0
    if (ios == 0) read(u, iostat=ios) fs, fl, fhr, fhd
    if (ios /= 0) then
      fs = 0; fl = 0; fhr = 0.0_dp; fhd = 0
    end if
    close(u)
    call restore_state(p, np, npr, xi, ii, vi, wi, fi_, ti, ri, fi, pa, hr, hd, wl, whr, whd, sl, si, rs, is, &
                       fl, fhr, fhd, fs, rec, '', ierr)
  end subroutine read_checkpoint_file
end module tapdem_checkpoint
