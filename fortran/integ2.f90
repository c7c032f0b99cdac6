!> integ2: the velocity-Verlet step in the half-step form of the thesis code (Appendix A), with the
!> per-step MSD sums of thesis Eq. 2.8 and the Verlet-table trigger of thesis 2.4.
!>
!> One step, with forces F(n) known at positions x(n):
!>   1. kick:   v(n+1/2) = v(n-1/2) + (F(n)/m + g) dt ;  w(n+1/2) = w(n-1/2) + T(n)/I dt
!>   2. drift:  dx = v(n+1/2) dt ; x(n+1) = x(n) + dx ; MSD sums += dx^2 (if on)
!>   3. clock:  t += dt ; floor and walls moved to t ; in a pour by growing radii, the radii set to t
!>   4. wrap periodic positions (image counters)
!>   5. trigger: acc += d_max ; rebuild the tables if acc > search/2 - d_max (d_max: the largest
!>      displacement, plus the largest radius increase of the step while the radii grow)
!>   6. forces F(n+1), the slip increments taken from v(n+1/2)
!> With sleeping spheres (tapdem_sleep, a knob that is off by default) step 1-2 run in a masked copy
!> that leaves a sleeping sphere where it is (v = w = 0), the sleep state is updated just before
!> step 6, and step 6 is skipped while every sphere sleeps (its forces are then not used).
module tapdem_integ2
  use tapdem_kinds, only: dp, ip, i8
  use tapdem_errors, only: TAPDEM_OK, TAPDEM_ERR_NUMERIC, set_error
  use tapdem_state, only: scene_params, n, x, v, w, force, torque, inv_mass, inv_inertia, dt, time, nstep, &
                          gravity, msd_on, msd_sum, msd_steps, acc_disp, tangential_model, particle_label, &
                          radius, slot_id, grow_on, grow_f0, grow_rate, grow_t0, grow_final
  use tapdem_neighbours, only: build_tables
  use tapdem_forces, only: compute_forces
  use tapdem_threads, only: omp_threads, thread_range, MAX_THREADS
  use tapdem_pair_kernel, only: note_step_displacement
  !$ use omp_lib, only: omp_get_thread_num
  use tapdem_boundaries, only: advance_boundaries, wrap_periodic
  use tapdem_sleep, only: sleep_on, sleep_ensure, sleep_update, all_asleep, awake_r
  implicit none
  private
  public :: integrate

contains

  subroutine integrate(nsteps, ierr)
    integer(i8), intent(in) :: nsteps
    integer(ip), intent(out) :: ierr
    integer(i8) :: s
    real(dp) :: d2max, dmax, dbound, msd_step(3), half_search, wsum
    logical :: rot, sleeping

    ierr = TAPDEM_OK
    rot = tangential_model()
    sleeping = sleep_on()
    if (sleeping) call sleep_ensure()
    half_search = 0.5_dp * scene_params%search_distance
    do s = 1, nsteps
      wsum = 0.0_dp
      if (omp_threads > 1) then
        call kick_threaded(rot, sleeping, d2max, msd_step)
      else if (sleeping) then
        call kick_drift_masked(n, x, v, force, inv_mass, awake_r, gravity, dt, msd_on, d2max, msd_step)
        if (rot) call kick_spin_masked(n, w, torque, inv_inertia, awake_r, dt, wsum)
      else
        call kick_drift(n, x, v, force, inv_mass, gravity, dt, msd_on, d2max, msd_step)
        if (rot) call kick_spin(n, w, torque, inv_inertia, dt, wsum)
      end if
      if (.not. (abs(wsum) < huge(wsum))) d2max = huge(d2max)   ! a spin that is not finite
      if (msd_on) then
        msd_sum = msd_sum + msd_step / real(n, dp)
        msd_steps = msd_steps + 1
      end if
      time = time + dt
      nstep = nstep + 1
      ! a position, displacement or spin that is not finite stops the step here, before the table
      ! rebuild and the forces see it (the kicks fold all three into d2max; .not. (d2max < huge)
      ! is true for a NaN as well)
      if (.not. (d2max < huge(d2max))) then
        call report_nan(ierr)
        return
      end if
      call advance_boundaries(dbound)
      if (omp_threads == 1) call wrap_periodic()   ! (kick_threaded wraps its shares)
      dmax = max(sqrt(d2max), dbound)
      ! growing radii close a gap as a displacement does: the trigger counts the largest increase
      if (grow_on) dmax = dmax + grow_radii()
      acc_disp = acc_disp + dmax
      call note_step_displacement(dmax)
      if (acc_disp > half_search - dmax) then
        call build_tables(ierr)
        if (ierr /= TAPDEM_OK) return
      end if
      if (sleeping) then
        call sleep_update()
        if (.not. all_asleep) call compute_forces(dt)
      else
        call compute_forces(dt)
      end if
    end do
  end subroutine integrate

  !> The pour by growing radii (docs/protocol.md, "Pour"): every radius set to its final value times
  !> min(1, grow_f0 + grow_rate*(time - grow_t0)), a function of the clock alone; once that reaches
  !> 1 the radii are their final values exactly and the growth ends. Returns the largest increase [m].
  real(dp) function grow_radii() result(dr)
    real(dp) :: s, r
    integer(ip) :: i
    s = min(1.0_dp, grow_f0 + grow_rate * (time - grow_t0))
    dr = 0.0_dp
    do i = 1, n
      r = grow_final(slot_id(i)) * s
      dr = max(dr, r - radius(i))
      radius(i) = r
    end do
    if (s >= 1.0_dp) then
      grow_on = .false.
      deallocate(grow_final)
    end if
  end function grow_radii

  !> Steps 1-2 for the positions: kick, drift, the largest squared displacement and the sums of
  !> the squared displacements (thesis Eq. 2.8; used only when the MSD is on). Explicit-shape
  !> arrays, so that the loop vectorises. d2max is made huge when a displacement or a new position
  !> is not finite (gfortran's max passes over a NaN, so both are also summed: a NaN or an
  !> infinity in a term makes its sum NaN or infinite; a position can be NaN with a finite step).
  pure subroutine kick_drift(n, x, v, f, inv_mass, grav, dt, msd, d2max, msd_step)
    integer(ip), intent(in) :: n
    logical, intent(in) :: msd
    real(dp), intent(inout) :: x(3, n), v(3, n)
    real(dp), intent(in) :: f(3, n), inv_mass(n), grav(3), dt
    real(dp), intent(out) :: d2max, msd_step(3)
    integer(ip) :: i
    real(dp) :: v1, v2, v3, dx1, dx2, dx3, d2, d2sum, xsum
    d2max = 0.0_dp; d2sum = 0.0_dp; xsum = 0.0_dp
    do i = 1, n
      v1 = v(1, i) + (f(1, i) * inv_mass(i) + grav(1)) * dt
      v2 = v(2, i) + (f(2, i) * inv_mass(i) + grav(2)) * dt
      v3 = v(3, i) + (f(3, i) * inv_mass(i) + grav(3)) * dt
      v(1, i) = v1; v(2, i) = v2; v(3, i) = v3
      dx1 = v1 * dt; dx2 = v2 * dt; dx3 = v3 * dt
      x(1, i) = x(1, i) + dx1; x(2, i) = x(2, i) + dx2; x(3, i) = x(3, i) + dx3
      d2 = dx1 * dx1 + dx2 * dx2 + dx3 * dx3
      d2max = max(d2max, d2)
      d2sum = d2sum + d2
      xsum = xsum + (abs(x(1, i)) + abs(x(2, i)) + abs(x(3, i)))
    end do
    if (.not. (d2sum < huge(d2sum)) .or. .not. (xsum < huge(xsum))) d2max = huge(d2max)
    ! the MSD sums in a loop of their own, which keeps their order of summation
    msd_step = 0.0_dp
    if (msd) call msd_sums(n, v, dt, msd_step)
  end subroutine kick_drift

  !> Steps 1-2 on omp_threads threads, and step 4, the periodic wrap (which the boundaries of step 3
  !> do not touch), in the same parallel region: each takes a static, contiguous share of the particles.
  !> The largest squared displacement is the largest of the shares' (exact in any order; a share
  !> with a displacement, position or spin that is not finite makes it huge, so the blow-up check
  !> still sees it). The MSD sums are
  !> the shares' partial sums added in thread order: fixed for a given thread count, but not the
  !> one-thread order, so their last bits depend on the thread count.
  subroutine kick_threaded(rot, sleeping, d2max, msd_step)
    logical, intent(in) :: rot, sleeping
    real(dp), intent(out) :: d2max, msd_step(3)
    real(dp) :: d2(MAX_THREADS), ms(3, MAX_THREADS), ws(MAX_THREADS)
    integer(ip) :: t, lo, hi, nt
    nt = min(omp_threads, MAX_THREADS)
    !$omp parallel num_threads(nt) default(shared) private(t, lo, hi)
    t = 0
    !$ t = omp_get_thread_num()
    call thread_range(n, nt, t, lo, hi)
    ws(t + 1) = 0.0_dp
    if (hi >= lo .and. sleeping) then
      call kick_drift_masked(hi - lo + 1, x(:, lo:hi), v(:, lo:hi), force(:, lo:hi), inv_mass(lo:hi), awake_r(lo:hi), &
                             gravity, dt, msd_on, d2(t + 1), ms(:, t + 1))
      if (rot) call kick_spin_masked(hi - lo + 1, w(:, lo:hi), torque(:, lo:hi), inv_inertia(lo:hi), awake_r(lo:hi), &
                                     dt, ws(t + 1))
    else if (hi >= lo) then
      call kick_drift(hi - lo + 1, x(:, lo:hi), v(:, lo:hi), force(:, lo:hi), inv_mass(lo:hi), gravity, dt, msd_on, &
                      d2(t + 1), ms(:, t + 1))
      if (rot) call kick_spin(hi - lo + 1, w(:, lo:hi), torque(:, lo:hi), inv_inertia(lo:hi), dt, ws(t + 1))
    else
      d2(t + 1) = 0.0_dp; ms(:, t + 1) = 0.0_dp
    end if
    if (.not. (abs(ws(t + 1)) < huge(1.0_dp))) d2(t + 1) = huge(1.0_dp)   ! a spin that is not finite
    call wrap_periodic(lo, hi)
    !$omp end parallel
    d2max = 0.0_dp; msd_step = 0.0_dp
    do t = 0, nt - 1
      msd_step = msd_step + ms(:, t + 1)
    end do
    do t = 0, nt - 1
      if (.not. (d2(t + 1) < huge(1.0_dp))) then
        d2max = d2(t + 1); exit
      end if
      d2max = max(d2max, d2(t + 1))
    end do
  end subroutine kick_threaded

  !> kick_drift for sleeping spheres: the acceleration is multiplied by the mask aw (1 awake, 0
  !> asleep), so a sleeping sphere keeps v = 0 and its position bit for bit. Used only when the
  !> knob is on, so that the default step stays as it was.
  pure subroutine kick_drift_masked(n, x, v, f, inv_mass, aw, grav, dt, msd, d2max, msd_step)
    integer(ip), intent(in) :: n
    logical, intent(in) :: msd
    real(dp), intent(inout) :: x(3, n), v(3, n)
    real(dp), intent(in) :: f(3, n), inv_mass(n), aw(n), grav(3), dt
    real(dp), intent(out) :: d2max, msd_step(3)
    integer(ip) :: i
    real(dp) :: v1, v2, v3, dx1, dx2, dx3, d2, c, d2sum, xsum
    d2max = 0.0_dp; d2sum = 0.0_dp; xsum = 0.0_dp
    do i = 1, n
      c = aw(i) * dt
      v1 = v(1, i) + (f(1, i) * inv_mass(i) + grav(1)) * c
      v2 = v(2, i) + (f(2, i) * inv_mass(i) + grav(2)) * c
      v3 = v(3, i) + (f(3, i) * inv_mass(i) + grav(3)) * c
      v(1, i) = v1; v(2, i) = v2; v(3, i) = v3
      dx1 = v1 * dt; dx2 = v2 * dt; dx3 = v3 * dt
      x(1, i) = x(1, i) + dx1; x(2, i) = x(2, i) + dx2; x(3, i) = x(3, i) + dx3
      d2 = dx1 * dx1 + dx2 * dx2 + dx3 * dx3
      d2max = max(d2max, d2)
      d2sum = d2sum + d2
      xsum = xsum + (abs(x(1, i)) + abs(x(2, i)) + abs(x(3, i)))
    end do
    if (.not. (d2sum < huge(d2sum)) .or. .not. (xsum < huge(xsum))) d2max = huge(d2max)   ! as kick_drift
    msd_step = 0.0_dp
    if (msd) call msd_sums(n, v, dt, msd_step)
  end subroutine kick_drift_masked

  !> The sums over the particles of the squared displacements of a step, v dt (thesis Eq. 2.8).
  pure subroutine msd_sums(n, v, dt, msd_step)
    integer(ip), intent(in) :: n
    real(dp), intent(in) :: v(3, n), dt
    real(dp), intent(out) :: msd_step(3)
    integer(ip) :: i
    real(dp) :: dx1, dx2, dx3, m1, m2, m3
    m1 = 0.0_dp; m2 = 0.0_dp; m3 = 0.0_dp
    do i = 1, n
      dx1 = v(1, i) * dt; dx2 = v(2, i) * dt; dx3 = v(3, i) * dt
      m1 = m1 + dx1 * dx1; m2 = m2 + dx2 * dx2; m3 = m3 + dx3 * dx3
    end do
    msd_step = [m1, m2, m3]
  end subroutine msd_sums

  !> kick_spin with the mask of kick_drift_masked.
  pure subroutine kick_spin_masked(n, w, tq, inv_inertia, aw, dt, wsum)
    integer(ip), intent(in) :: n
    real(dp), intent(inout) :: w(3, n)
    real(dp), intent(in) :: tq(3, n), inv_inertia(n), aw(n), dt
    real(dp), intent(out) :: wsum
    integer(ip) :: i
    real(dp) :: c
    wsum = 0.0_dp
    do i = 1, n
      c = inv_inertia(i) * dt * aw(i)
      w(1, i) = w(1, i) + tq(1, i) * c; w(2, i) = w(2, i) + tq(2, i) * c; w(3, i) = w(3, i) + tq(3, i) * c
      wsum = wsum + (abs(w(1, i)) + abs(w(2, i)) + abs(w(3, i)))
    end do
  end subroutine kick_spin_masked

  !> Step 1 for the spins; wsum, the sum of their absolute components, is NaN or infinite when a
  !> spin is not finite (the blow-up check of integrate).
  pure subroutine kick_spin(n, w, tq, inv_inertia, dt, wsum)
    integer(ip), intent(in) :: n
    real(dp), intent(inout) :: w(3, n)
    real(dp), intent(in) :: tq(3, n), inv_inertia(n), dt
    real(dp), intent(out) :: wsum
    integer(ip) :: i
    real(dp) :: c
    wsum = 0.0_dp
    do i = 1, n
      c = inv_inertia(i) * dt
      w(1, i) = w(1, i) + tq(1, i) * c; w(2, i) = w(2, i) + tq(2, i) * c; w(3, i) = w(3, i) + tq(3, i) * c
      wsum = wsum + (abs(w(1, i)) + abs(w(2, i)) + abs(w(3, i)))
    end do
  end subroutine kick_spin

  !> Name the first particle whose position, displacement in the last step or spin is no longer
  !> finite (a finite position can still have moved by more than sqrt(huge) in one step).
  subroutine report_nan(ierr)
    integer(ip), intent(out) :: ierr
    integer(ip) :: i
    character(len=200) :: buf
    buf = 'numerical blow-up: a position, displacement or spin is NaN or infinite'
    do i = 1, n
      if (any(.not. (abs(x(:, i)) < huge(1.0_dp)))) then
        write(buf, '(a,i0,a)') 'numerical blow-up: particle ', particle_label(i), ' has a NaN or infinite position'
        exit
      end if
      if (.not. (sum((v(:, i) * dt)**2) < huge(1.0_dp))) then
        write(buf, '(a,i0,a,es10.3e3,a)') 'numerical blow-up: particle ', particle_label(i), ' moved by ', &
             norm2(v(:, i)) * dt, ' m in one step'
        exit
      end if
      if (any(.not. (abs(w(:, i)) < huge(1.0_dp)))) then
        write(buf, '(a,i0,a)') 'numerical blow-up: particle ', particle_label(i), ' has a NaN or infinite spin'
        exit
      end if
    end do
    call set_error(ierr, TAPDEM_ERR_NUMERIC, trim(buf))
  end subroutine report_nan
end module tapdem_integ2
