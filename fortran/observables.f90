!> Whole-system quantities computed on request (never inside the step loop).
module tapdem_observables
  use tapdem_kinds, only: dp, ip
  use tapdem_state, only: n, x, images, v, w, force, torque, radius, inv_mass, inv_inertia, mass, dt, &
                          k1_pair, k1_wall, unload_ratio_pair, unload_ratio_wall, kt0_pair, kt0_wall, &
                          slope_pair, slope_wall, slope_mode, gravity, box, tangential_model, scene_params
  use tapdem_neighbours
  use tapdem_contacts, only: h_dmax, h_s, wh_dmax, wh_s, sync_histories
  use tapdem_forces, only: wall_geometry
  use tapdem_params, only: PI
  use tapdem_container, only: container_area, floor_base
  use tapdem_sleep, only: is_asleep
  implicit none
  private
  public :: full_step_velocities, kinetic_energy, elastic_energy, gravitational_energy, contact_stats, &
            bulk_solids_fraction

contains

  !> Full-step velocities v(n) = v(n-1/2) + a(n) dt/2 (and the same for spin); 0 for a sleeping sphere.
  subroutine full_step_velocities(vf, wf)
    real(dp), intent(out) :: vf(3, n), wf(3, n)
    integer(ip) :: i
    do i = 1, n
      vf(:, i) = v(:, i) + (force(:, i) * inv_mass(i) + gravity) * (0.5_dp * dt)
      if (tangential_model()) then
        wf(:, i) = w(:, i) + torque(:, i) * (inv_inertia(i) * 0.5_dp * dt)
      else
        wf(:, i) = w(:, i)
      end if
      if (is_asleep(i)) then          ! a sleeping sphere is not integrated: at rest (tapdem_sleep)
        vf(:, i) = 0.0_dp; wf(:, i) = 0.0_dp
      end if
    end do
  end subroutine full_step_velocities

  !> Translational plus rotational kinetic energy at full steps [J].
  real(dp) function kinetic_energy() result(e)
    real(dp), allocatable :: vf(:,:), wf(:,:)
    integer(ip) :: i
    allocate(vf(3, n), wf(3, n))
    call full_step_velocities(vf, wf)
    e = 0.0_dp
    do i = 1, n
      e = e + 0.5_dp * mass(i) * sum(vf(:, i)**2) + 0.5_dp / inv_inertia(i) * sum(wf(:, i)**2)
    end do
  end function kinetic_energy

  !> Recoverable elastic energy stored in the contacts [J]: 1/2 k2 (delta - delta_0)^2 for the
  !> normal spring (= 1/2 k1 delta^2 when e = 1) and 1/2 |S|^2 / k_t0 for the tangential one.
  real(dp) function elastic_energy() result(e)
    integer(ip) :: i, a, k, q
    real(dp) :: delta, nrm(3), vw(3)
    call sync_histories()
    e = 0.0_dp
    do i = 1, n
      do a = first(i), first(i + 1) - 1
        delta = pair_overlap(i, partner(a))
        if (delta > 0.0_dp) e = e + spring(delta, h_dmax(a), k1_pair, unload_ratio_pair, slope_pair, h_s(:, a), kt0_pair)
      end do
    end do
    do k = 1, N_WALLS
      if (.not. wall_active(k)) cycle
      do q = 1, wall_count(k)
        i = wall_list(q, k)
        call wall_geometry(k, i, delta, nrm, vw)
        if (delta > 0.0_dp) e = e + spring(delta, wh_dmax(k, i), k1_wall, unload_ratio_wall, slope_wall, wh_s(:, k, i), kt0_wall)
      end do
    end do
  contains
    real(dp) function spring(dl, dm, kk1, un, sl, s, kt) result(es)
      real(dp), intent(in) :: dl, dm, kk1, un, sl, s(3), kt
      real(dp) :: k2, d0
      if (slope_mode) then
        k2 = kk1 + sl * kk1 * dm
      else
        k2 = kk1 / (1.0_dp - un)
      end if
      d0 = dm * (1.0_dp - kk1 / k2)
      es = 0.0_dp
      if (dl >= dm) then
        es = 0.5_dp * kk1 * dl**2 - 0.5_dp * kk1 * dm**2 + 0.5_dp * k2 * (dm - d0)**2
      else if (dl > d0) then
        es = 0.5_dp * k2 * (dl - d0)**2
      end if
      if (kt > 0.0_dp) es = es + 0.5_dp * sum(s**2) / kt
    end function spring
  end function elastic_energy

  !> Gravitational potential energy -sum m g.x (unwrapped positions, floor rest level = 0) [J].
  real(dp) function gravitational_energy() result(e)
    integer(ip) :: i
    e = 0.0_dp
    do i = 1, n
      e = e - mass(i) * dot_product(gravity, x(:, i) + images(:, i) * box)
    end do
  end function gravitational_energy

  !> Contacts with overlap > 0: particle pairs, particle-wall contacts, largest overlap [m].
  subroutine contact_stats(npc, nwc, max_overlap)
    integer(ip), intent(out) :: npc, nwc
    real(dp), intent(out) :: max_overlap
    integer(ip) :: i, a, k, q
    real(dp) :: delta, nrm(3), vw(3)
    npc = 0; nwc = 0; max_overlap = 0.0_dp
    do i = 1, n
      do a = first(i), first(i + 1) - 1
        delta = pair_overlap(i, partner(a))
        if (delta > 0.0_dp) then
          npc = npc + 1
          max_overlap = max(max_overlap, delta)
        end if
      end do
    end do
    do k = 1, N_WALLS
      if (.not. wall_active(k)) cycle
      do q = 1, wall_count(k)
        i = wall_list(q, k)
        call wall_geometry(k, i, delta, nrm, vw)
        if (delta > 0.0_dp) then
          nwc = nwc + 1
          max_overlap = max(max_overlap, delta)
        end if
      end do
    end do
  end subroutine contact_stats

  !> Bulk solids fraction of the lowest `fraction` of the fill height (docs/model.md sec. 9, D9): H is the highest
  !> sphere top above the floor's rest position y = 0 (above the top of a rough floor's fixed
  !> layer, floor_base, and the region starts there: docs/model.md sec. 4.2); spheres cut by the plane y = fraction*H, or by
  !> the floor, count with the part of their volume inside the slab, over the container's
  !> cross-section (the box's Lx Lz, or the cylinder's pi R^2). Same definition as
  !> tapdem.analysis.bulk_packing (which the tests compare it with).
  subroutine bulk_solids_fraction(fraction, nu, height)
    real(dp), intent(in) :: fraction
    real(dp), intent(out) :: nu, height
    real(dp) :: hm, vol, base
    integer(ip) :: i
    base = floor_base(scene_params)       ! a rough floor's fixed layer (0 on the plane, sec. 4.2)
    height = maxval(x(2, :) + radius) - base
    hm = fraction * height
    vol = 0.0_dp
    do i = 1, n
      vol = vol + below(base + hm, x(2, i), radius(i)) - below(base, x(2, i), radius(i))
    end do
    nu = vol / (container_area(scene_params) * hm)   ! box: Lx Lz; the tube: pi R^2 (sec. 4.1)
  contains
    !> volume of a sphere (centre y, radius r) below the plane at height t
    pure real(dp) function below(t, y, r) result(vb)
      real(dp), intent(in) :: t, y, r
      real(dp) :: h
      h = min(max(t - (y - r), 0.0_dp), 2.0_dp * r)
      vb = PI * h * h * (3.0_dp * r - h) / 3.0_dp
    end function below
  end subroutine bulk_solids_fraction
end module tapdem_observables
