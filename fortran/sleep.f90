!> Deactivation of resting spheres ("sleep", docs/model.md sec. 10.1): an optional knob of the scene
!> (sleep_speed > 0; off by default). A sleeping sphere is not integrated (its position stays
!> fixed, v = w = 0), its contacts with other sleeping spheres and with the still floor and walls are
!> not evaluated, and its contact histories are kept. Once per step, before the force evaluation
!> (positions x(n+1), velocities v(n+1/2)), sleep_update
!>   - wakes every sphere while a boundary moves (a tap in progress);
!>   - counts, per sphere, the consecutive steps with |v| and R |w| below c sqrt(|g| d_max);
!>   - wakes a sleeping sphere that touches an awake sphere above that threshold, that lost a
!>     contact in the last force evaluation (support removed), or that has no contact left;
!>   - puts to sleep an awake sphere whose count reached sleep_time / dt, that has a contact, and
!>     all of whose contact partners have reached it too or sleep.
!> Every decision of a step is taken on the state before any of them is applied, so the result
!> does not depend on the order of the spheres or on the thread count. With the knob off nothing
!> here runs and the step is the one without it, bit for bit.
module tapdem_sleep
  use tapdem_kinds, only: dp, ip, i8
  use tapdem_state, only: scene_params, n, v, w, radius, gravity, dt, motion, cyc_phase, floor_v, wall_v
  use tapdem_neighbours, only: first, partner, wall_active, N_WALLS, permute_extra
  use tapdem_contacts, only: h_dmax, wh_dmax, sync_histories
  implicit none
  private
  public :: sleep_on, sleep_ensure, sleep_release, sleep_update, sleep_get, sleep_set, all_asleep, n_asleep, &
            asleep_steps, awake_i, awake_r, is_asleep

  integer(ip), allocatable, save :: count_(:)   !< consecutive steps below the threshold (capped)
  integer(ip), allocatable, save :: asleep(:)   !< 1 asleep, 0 awake
  integer(ip), allocatable, save :: prev_(:)    !< contacts (pairs and walls) at the last update
  integer(ip), allocatable, save :: awake_i(:)  !< 1 - asleep, for the pair kernel's contact flag
  real(dp), allocatable, save :: awake_r(:)     !< the same as a real mask, for the integration
  logical, save :: all_asleep = .false.         !< every sphere sleeps (the step evaluates no force)
  integer(ip), save :: n_asleep = 0             !< spheres asleep now
  integer(i8), save :: asleep_steps = 0         !< sum over the steps taken of the spheres asleep (diagnostic)

  integer(ip), parameter :: COUNT_CAP = huge(1_ip) / 2

  ! ---- scratch of sleep_update, kept between steps (no allocation per step): per sphere, and the
  ! pairs in contact at the last force evaluation (ci(k) < cj(k), in table order)
  integer(ip), allocatable, save :: ncont(:), wake(:), cand(:), ci(:), cj(:)
  logical, allocatable, save :: slow(:)

contains

  !> Whether the scene asks for sleeping spheres.
  pure logical function sleep_on()
    sleep_on = scene_params%sleep_speed > 0.0_dp
  end function sleep_on

  !> Whether sphere i sleeps now (its full-step velocity is then 0: it is not integrated).
  logical function is_asleep(i)
    integer(ip), intent(in) :: i
    is_asleep = .false.
    if (allocated(asleep)) is_asleep = asleep(i) == 1
  end function is_asleep

  !> The per-sphere arrays exist for the current n (all awake when they are made).
  subroutine sleep_ensure()
    if (allocated(asleep)) then
      if (size(asleep) == n) return
      call sleep_release()
    end if
    allocate(count_(n), asleep(n), prev_(n), awake_i(n), awake_r(n))
    count_ = 0; asleep = 0; prev_ = 0; awake_i = 1; awake_r = 1.0_dp
    all_asleep = .false.; n_asleep = 0
    permute_extra => sleep_permute
  end subroutine sleep_ensure

  !> Spatial sorting moved the particles between slots (tapdem_neighbours' permute_slots): the
  !> per-slot sleep state follows them (slot s takes what slot order(s) held).
  subroutine sleep_permute(order)
    integer(ip), intent(in) :: order(:)
    if (.not. allocated(asleep)) return
    count_ = count_(order); asleep = asleep(order); prev_ = prev_(order)
    awake_i = awake_i(order); awake_r = awake_r(order)
  end subroutine sleep_permute

  !> Forget the state (a new simulation; asleep_steps restarts at 0).
  subroutine sleep_release()
    if (allocated(asleep)) deallocate(count_, asleep, prev_, awake_i, awake_r)
    if (allocated(ncont)) deallocate(ncont, wake, cand, slow)
    if (allocated(ci)) deallocate(ci, cj)
    all_asleep = .false.; n_asleep = 0; asleep_steps = 0
  end subroutine sleep_release

  !> The state for a checkpoint: sl(:, i) = [count, asleep, contacts at the last update].
  subroutine sleep_get(sl)
    integer(ip), intent(out) :: sl(3, n)
    call sleep_ensure()
    sl(1, :) = count_; sl(2, :) = asleep; sl(3, :) = prev_
  end subroutine sleep_get

  !> Restore the state of sleep_get (zeros: every sphere awake, counters 0) and the diagnostic sum.
  subroutine sleep_set(sl, steps)
    integer(ip), intent(in) :: sl(3, n)
    integer(i8), intent(in) :: steps
    call sleep_release()
    call sleep_ensure()
    count_ = max(0, min(sl(1, :), COUNT_CAP)); asleep = merge(1, 0, sl(2, :) /= 0); prev_ = max(0, sl(3, :))
    call refresh_masks()
    asleep_steps = steps
  end subroutine sleep_set

  subroutine refresh_masks()
    awake_i = 1 - asleep
    awake_r = real(awake_i, dp)
    n_asleep = sum(asleep)
    all_asleep = n_asleep == n .and. n > 0
  end subroutine refresh_masks

  !> One step's update (see the module's header); called only when sleep_on().
  subroutine sleep_update()
    integer(ip) :: i, j, a, k, need, nk, q
    real(dp) :: thr, thr2
    logical :: moving

    call sleep_ensure()
    moving = motion /= 0 .or. cyc_phase == 1 .or. any(floor_v /= 0.0_dp) .or. any(wall_v /= 0.0_dp)
    if (moving) then                    ! a boundary moves: every sphere awake, counters 0
      if (n_asleep > 0 .or. any(count_ /= 0)) then
        count_ = 0; asleep = 0; prev_ = 0
        call refresh_masks()
      end if
      return
    end if
    ! every sphere asleep and the boundaries still: no force was evaluated and nothing moved, so
    ! nothing can change
    if (all_asleep) then
      asleep_steps = asleep_steps + n_asleep
      return
    end if

    thr = scene_params%sleep_speed * sqrt(norm2(gravity) * 2.0_dp * maxval(radius))
    thr2 = thr * thr
    need = max(1_ip, int(min(ceiling(scene_params%sleep_time / dt - 1.0e-9_dp, i8), int(COUNT_CAP, i8)), ip))
    if (allocated(ncont)) then
      if (size(ncont) /= n) deallocate(ncont, wake, cand, slow)
    end if
    if (.not. allocated(ncont)) allocate(ncont(n), wake(n), cand(n), slow(n))
    if (allocated(ci)) then
      if (size(ci) < first(n + 1) - 1) deallocate(ci, cj)
    end if
    if (.not. allocated(ci)) allocate(ci(max(1_ip, first(n + 1) - 1)), cj(max(1_ip, first(n + 1) - 1)))
    do i = 1, n
      slow(i) = v(1, i)**2 + v(2, i)**2 + v(3, i)**2 < thr2 .and. &
                radius(i)**2 * (w(1, i)**2 + w(2, i)**2 + w(3, i)**2) < thr2
      if (asleep(i) == 0) count_(i) = merge(min(count_(i) + 1, COUNT_CAP), 0, slow(i))
    end do
    ! contacts of the last force evaluation: a pair or wall history with dmax > 0 (kept for the
    ! pairs of two sleeping spheres, which are not evaluated), listed in one pass over the table;
    ! the rules below run over that list
    call sync_histories()
    ncont = 0
    nk = 0
    do i = 1, n
      do a = first(i), first(i + 1) - 1
        ci(nk + 1) = i; cj(nk + 1) = partner(a)
        nk = nk + merge(1, 0, h_dmax(a) > 0.0_dp)
      end do
    end do
    do q = 1, nk
      i = ci(q); j = cj(q)
      ncont(i) = ncont(i) + 1; ncont(j) = ncont(j) + 1
    end do
    do i = 1, n
      do k = 1, N_WALLS
        if (wall_active(k)) then
          if (wh_dmax(k, i) > 0.0_dp) ncont(i) = ncont(i) + 1
        end if
      end do
    end do
    ! wake: no contact left, a contact lost, or touched by an awake sphere above the threshold
    do i = 1, n
      wake(i) = merge(1, 0, asleep(i) == 1 .and. (ncont(i) == 0 .or. ncont(i) < prev_(i)))
    end do
    do q = 1, nk
      i = ci(q); j = cj(q)
      if (asleep(i) == 1 .and. asleep(j) == 0 .and. .not. slow(j)) wake(i) = 1
      if (asleep(j) == 1 .and. asleep(i) == 0 .and. .not. slow(i)) wake(j) = 1
    end do
    do i = 1, n
      if (wake(i) == 1) then
        asleep(i) = 0; count_(i) = 0
      end if
    end do
    ! sleep: slow for long enough, in contact, and every contact partner slow for long enough too
    ! (or asleep); the decisions are taken before any is applied
    do i = 1, n
      cand(i) = merge(1, 0, asleep(i) == 0 .and. count_(i) >= need .and. ncont(i) > 0)
    end do
    do q = 1, nk
      i = ci(q); j = cj(q)
      if (asleep(j) == 0 .and. count_(j) < need) cand(i) = 0
      if (asleep(i) == 0 .and. count_(i) < need) cand(j) = 0
    end do
    do i = 1, n
      if (cand(i) == 1) then
        asleep(i) = 1
        v(:, i) = 0.0_dp; w(:, i) = 0.0_dp
      end if
    end do
    prev_ = ncont
    call refresh_masks()
    asleep_steps = asleep_steps + n_asleep
  end subroutine sleep_update
end module tapdem_sleep
