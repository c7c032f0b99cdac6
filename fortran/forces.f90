!> Force evaluation: the pairs of the Verlet table, through the fused kernel of tapdem_pair_kernel
!> (the default: the same laws, arranged for speed) or through the scalar kernels of
!> tapdem_contact_law (the reference), and the wall contacts through the scalar kernels. Only what
!> the scene needs is evaluated: no tangential law or torques when every friction coefficient is
!> zero, no lateral walls when they are periodic. The walls of a cylindrical container are those of
!> tapdem_container (wall_geometry). With sleeping spheres (tapdem_sleep) a pair of two
!> sleeping spheres and the wall contacts of a sleeping sphere are not evaluated (their histories
!> are kept; the walls are still whenever a sphere sleeps).
module tapdem_forces
  use tapdem_kinds, only: dp, ip
  use tapdem_state, only: scene_params, n, x, v, w, force, torque, radius, k1_pair, k1_wall, &
                          unload_ratio_pair, unload_ratio_wall, kt0_pair, kt0_wall, friction, wall_friction, floor_mu, &
                          tangential_exponent, slope_pair, slope_wall, slope_mode, box, periodic, &
                          fast_kernel, fast_walls, inner_list, floor_u, floor_v, wall_u, wall_v, boundary_work, &
                          tangential_model
  use tapdem_contact_law, only: normal_force, slip_increment, tangential_force, lever
  use tapdem_pair_kernel, only: pair_forces, inner_pairs
  use tapdem_sleep, only: sleep_on, sleep_ensure, awake_i
  use tapdem_neighbours, only: first, partner, npairs, table_serial, min_image, N_WALLS, wall_active, wall_count, &
                               wall_list, count_missed_contacts
  use tapdem_contacts, only: h_dmax, h_s, h_tstar, h_nold, h_dir, wh_dmax, wh_s, wh_tstar, wh_nold, wh_dir, &
                             sync_histories, forget_contact_order
  use tapdem_container, only: curved_wall, curved_wall_contact, FLOOR_SPHERE_WALL
  implicit none
  private
  public :: compute_forces, wall_geometry, audit_tables

  !> Inner skin of the pair kernel's inner list, as a fraction of the search distance (0.25: for
  !> the thesis's 0.4 d that is 0.1 d, LAMMPS's usual skin). docs/performance-history.md, "The third step".
  real(dp), parameter :: INNER_SKIN_FRACTION = 0.25_dp

contains

  !> Contact forces and torques at the current positions. `slip_dt` multiplies the half-step
  !> relative velocity into the slip increment (dt during stepping, 0 at setup).
  subroutine compute_forces(slip_dt)
    real(dp), intent(in) :: slip_dt
    integer(ip) :: i, k, q
    logical :: tang, sleeping

    tang = tangential_model()
    sleeping = sleep_on()
    call sleep_ensure()
    if (fast_kernel .and. allocated(partner)) then
      call pair_forces(n, npairs, first, partner, table_serial, x, v, w, radius, force, torque, &
                       h_dmax, h_s, h_tstar, h_nold, h_dir, &
                       box, periodic, k1_pair, unload_ratio_pair, slope_mode, slope_pair, kt0_pair, friction, &
                           tangential_exponent, slip_dt, tang, &
                       merge(INNER_SKIN_FRACTION * scene_params%search_distance, 0.0_dp, inner_list), &
                       sleeping, awake_i)
    else
      call reference_pair_forces(slip_dt, tang, sleeping)
    end if

    if (fast_walls) then
      call wall_forces(slip_dt, tang, sleeping)
    else
      do k = 1, N_WALLS
        if (wall_active(k)) call wall_list_contacts(k, slip_dt, tang, sleeping)
      end do
    end if
  end subroutine compute_forces

  !> O(N^2) audit (count_missed_contacts of tapdem_neighbours): the contacts that the Verlet table,
  !> the wall lists or, when the fused kernel uses one, its inner list lack, and all contacts.
  subroutine audit_tables(missed, contacts)
    integer(ip), intent(out) :: missed, contacts
    integer(ip), allocatable :: inner(:)
    integer(ip) :: n_in
    call inner_pairs(table_serial, inner, n_in)
    if (n_in >= 0 .and. fast_kernel .and. inner_list) then
      call count_missed_contacts(missed, contacts, inner)   ! the fused kernel measures only these
    else
      call count_missed_contacts(missed, contacts)
    end if
  end subroutine audit_tables

  !> The pair loop through the scalar kernels of tapdem_contact_law: the reference that
  !> tapdem_pair_kernel is tested against (api_set_kernel).
  subroutine reference_pair_forces(slip_dt, tang, sleeping)
    real(dp), intent(in) :: slip_dt
    logical, intent(in) :: tang, sleeping
    integer(ip) :: i, j, a
    real(dp) :: xi(3), ri, d(3), r2, rs, r, delta, nrm(3), fn, fc(3), ds(3), s(3), lev(3)

    call sync_histories()               ! the fused kernel's contact-ordered histories into the table,
    call forget_contact_order()         ! where this loop changes them
    force = 0.0_dp
    if (tang) torque = 0.0_dp
    do i = 1, n
      xi = x(:, i)
      ri = radius(i)
      do a = first(i), first(i + 1) - 1
        j = partner(a)
        d = x(:, j) - xi
        call min_image(d)
        r2 = d(1)**2 + d(2)**2 + d(3)**2
        rs = ri + radius(j)
        if (r2 >= rs * rs) then
          if (h_dmax(a) /= 0.0_dp) then        ! geometric separation erases the history (D1)
            h_dmax(a) = 0.0_dp; h_s(:, a) = 0.0_dp; h_tstar(a) = 0.0_dp; h_nold(a) = 0.0_dp; h_dir(a) = 0
          end if
          cycle
        end if
        if (sleeping) then                      ! two sleeping spheres: not evaluated, history kept
          if (awake_i(i) == 0 .and. awake_i(j) == 0) cycle
        end if
        r = sqrt(r2)
        delta = rs - r
        nrm = d / r
        call normal_force(delta, k1_pair, unload_ratio_pair, slope_mode, slope_pair, h_dmax(a), fn)
        fc = -fn * nrm                          ! on i
        if (tang) then
          ! slip of j's contact point relative to i's, lever arm = R (D4)
          lev = radius(j) * w(:, j) + ri * w(:, i)
          call slip_increment(v(1, j) - v(1, i), v(2, j) - v(2, i), v(3, j) - v(3, i), lev(1), lev(2), lev(3), &
                              nrm(1), nrm(2), nrm(3), slip_dt, ds(1), ds(2), ds(3))
          s = h_s(:, a)
          call tangential_force(nrm, ds, fn, friction, kt0_pair, tangential_exponent, s, h_tstar(a), h_dir(a), h_nold(a))
          h_s(:, a) = s
          fc = fc + s
          ! tau_i = R_i n x S, tau_j = R_j n x S
          call lever(nrm(1), nrm(2), nrm(3), s(1), s(2), s(3), lev(1), lev(2), lev(3))
          torque(:, i) = torque(:, i) + ri * lev
          torque(:, j) = torque(:, j) + radius(j) * lev
        end if
        force(:, i) = force(:, i) + fc
        force(:, j) = force(:, j) - fc
      end do
    end do
  end subroutine reference_pair_forces

  !> Wall k as the contact laws see it: the axis c of its normal, whether it bounds the spheres
  !> from below along c (the floor, x-low, z-low: the gap is x(c) - ref) or from above (x-high,
  !> z-high: the gap is ref - x(c)), its position ref along c, the normal nrm (particle -> wall)
  !> and its velocity vw.
  pure subroutine wall_frame(k, c, low, ref, nrm, vw)
    integer, intent(in) :: k
    integer, intent(out) :: c
    logical, intent(out) :: low
    real(dp), intent(out) :: ref, nrm(3), vw(3)
    nrm = 0.0_dp
    vw = wall_v
    select case (k)
    case (1)
      c = 2; low = .true.; ref = floor_u(2); vw = floor_v
    case (2)
      c = 1; low = .true.; ref = wall_u(1)
    case (3)
      c = 1; low = .false.; ref = box(1) + wall_u(1)
    case (4)
      c = 3; low = .true.; ref = wall_u(3)
    case default
      c = 3; low = .false.; ref = box(3) + wall_u(3)
    end select
    nrm(c) = merge(-1.0_dp, 1.0_dp, low)
  end subroutine wall_frame

  !> Overlap and normal (particle -> wall) of sphere i with wall k, and the wall's velocity: a flat
  !> wall's from its frame, a curved wall's (the cylinder) from tapdem_container.
  pure subroutine wall_geometry(k, i, delta, nrm, vw)
    integer, intent(in) :: k
    integer(ip), intent(in) :: i
    real(dp), intent(out) :: delta, nrm(3), vw(3)
    integer :: c
    logical :: low
    real(dp) :: ref, pt(3)
    if (curved_wall(k)) then
      call curved_wall_contact(k, x(:, i), radius(i), delta, nrm, pt, vw)
      delta = -delta
      return
    end if
    call wall_frame(k, c, low, ref, nrm, vw)
    delta = wall_overlap(i, c, low, ref)
  end subroutine wall_geometry

  !> Overlap of sphere i with the wall of frame (c, low, ref) (wall_frame); <= 0: a gap.
  pure real(dp) function wall_overlap(i, c, low, ref) result(delta)
    integer(ip), intent(in) :: i
    integer, intent(in) :: c
    logical, intent(in) :: low
    real(dp), intent(in) :: ref
    if (low) then
      delta = radius(i) - (x(c, i) - ref)
    else
      delta = radius(i) - (ref - x(c, i))
    end if
  end function wall_overlap

  !> The sphere-wall contacts of the near-wall lists, wall by wall (the default path): each wall's
  !> frame (its normal's axis, position, normal and velocity) once, then its list, entry for entry
  !> the arithmetic of wall_contact (the reference, api_set_wall_kernel), bit for bit.
  subroutine wall_forces(slip_dt, tang, sleeping)
    real(dp), intent(in) :: slip_dt
    logical, intent(in) :: tang, sleeping
    integer :: k, c
    integer(ip) :: q, i
    logical :: low
    real(dp) :: ref, nrm(3), vw(3)
    do k = 1, N_WALLS
      if (.not. wall_active(k)) cycle
      if (curved_wall(k)) then             ! a curved wall: the geometry of each sphere's contact
        call wall_list_contacts(k, slip_dt, tang, sleeping)
        cycle
      end if
      call wall_frame(k, c, low, ref, nrm, vw)
      do q = 1, wall_count(k)
        i = wall_list(q, k)
        if (sleeping) then
          if (awake_i(i) == 0) cycle
        end if
        call wall_law(k, i, wall_overlap(i, c, low, ref), nrm, vw, slip_dt, tang)
      end do
    end do
  end subroutine wall_forces

  !> Wall k's near-wall list, one wall_contact per entry (its geometry per sphere): the reference
  !> wall loop, and a curved wall's in the default one. Sleeping spheres are passed over.
  subroutine wall_list_contacts(k, slip_dt, tang, sleeping)
    integer, intent(in) :: k
    real(dp), intent(in) :: slip_dt
    logical, intent(in) :: tang, sleeping
    integer(ip) :: q, i
    do q = 1, wall_count(k)
      i = wall_list(q, k)
      if (sleeping) then
        if (awake_i(i) == 0) cycle
      end if
      call wall_contact(k, i, slip_dt, tang)
    end do
  end subroutine wall_list_contacts

  !> One sphere-wall contact: the same law with the boundary parameters, m* = m (D5).
  subroutine wall_contact(k, i, slip_dt, tang)
    integer, intent(in) :: k
    integer(ip), intent(in) :: i
    real(dp), intent(in) :: slip_dt
    logical, intent(in) :: tang
    real(dp) :: delta, nrm(3), vw(3)
    call wall_geometry(k, i, delta, nrm, vw)
    call wall_law(k, i, delta, nrm, vw, slip_dt, tang)
  end subroutine wall_contact

  !> The law of sphere i on wall k at overlap delta (<= 0: none, the history is erased).
  subroutine wall_law(k, i, delta, nrm, vw, slip_dt, tang)
    integer, intent(in) :: k
    integer(ip), intent(in) :: i
    real(dp), intent(in) :: delta, nrm(3), vw(3), slip_dt
    logical, intent(in) :: tang
    real(dp) :: fn, fc(3), ds(3), s(3), rw(3), lev(3), mu
    if (delta <= 0.0_dp) then
      if (wh_dmax(k, i) /= 0.0_dp) then
        wh_dmax(k, i) = 0.0_dp; wh_s(:, k, i) = 0.0_dp; wh_tstar(k, i) = 0.0_dp; wh_nold(k, i) = 0.0_dp
        wh_dir(k, i) = 0
      end if
      return
    end if
    call normal_force(delta, k1_wall, unload_ratio_wall, slope_mode, slope_wall, wh_dmax(k, i), fn)
    fc = -fn * nrm
    if (tang) then
      rw = radius(i) * w(:, i)            ! the wall does not rotate
      call slip_increment(vw(1) - v(1, i), vw(2) - v(2, i), vw(3) - v(3, i), rw(1), rw(2), rw(3), &
                          nrm(1), nrm(2), nrm(3), slip_dt, ds(1), ds(2), ds(3))
      s = wh_s(:, k, i)
      mu = wall_friction
      if (k == 1 .or. k >= FLOOR_SPHERE_WALL) mu = floor_mu   ! the floor (wall_frame) and its fixed spheres
      call tangential_force(nrm, ds, fn, mu, kt0_wall, tangential_exponent, s, wh_tstar(k, i), wh_dir(k, i), wh_nold(k, i))
      wh_s(:, k, i) = s
      fc = fc + s
      call lever(nrm(1), nrm(2), nrm(3), s(1), s(2), s(3), lev(1), lev(2), lev(3))
      torque(:, i) = torque(:, i) + radius(i) * lev
    end if
    ! power of the boundary on the sphere, over the step that brought it here (zero at rest)
    boundary_work = boundary_work + (fc(1)*vw(1) + fc(2)*vw(2) + fc(3)*vw(3)) * slip_dt
    force(:, i) = force(:, i) + fc
  end subroutine wall_law
end module tapdem_forces
