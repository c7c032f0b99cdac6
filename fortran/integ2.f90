!> integ2: the velocity-Verlet step in the half-step form of the thesis code (Appendix A), with the
!> per-step MSD sums of thesis Eq. 2.8 and the Verlet-table trigger of thesis 2.4.
!>
!> One step, with forces F(n) known at positions x(n):
!>   1. kick:   v(n+1/2) = v(n-1/2) + (F(n)/m + g) dt ;  w(n+1/2) = w(n-1/2) + T(n)/I dt
!>   2. drift:  dx = v(n+1/2) dt ; x(n+1) = x(n) + dx ; MSD sums += dx^2 (if on)
!>   3. clock:  t += dt ; floor and walls moved to t
!>   4. wrap periodic positions (image counters)
!>   5. trigger: acc += d_max ; rebuild the tables if acc > search/2 - d_max
!>   6. forces F(n+1), the slip increments taken from v(n+1/2)
module tapdem_integ2
  use tapdem_kinds, only: dp, ip, i8
  use tapdem_errors, only: TAPDEM_OK, TAPDEM_ERR_NUMERIC, set_error
  use tapdem_state
  use tapdem_neighbours, only: build_tables
  use tapdem_forces, only: compute_forces
  use tapdem_pair_kernel, only: note_step_displacement
  use tapdem_boundaries, only: advance_boundaries, wrap_periodic
  implicit none
  private
  public :: integrate

contains

  subroutine integrate(nsteps, ierr)
    integer(i8), intent(in) :: nsteps
    integer(ip), intent(out) :: ierr
    integer(i8) :: s
    integer(ip) :: i
    real(dp) :: dx(3), d2, d2max, dmax, dbound, msd_step(3), half_search
    logical :: rot

    ierr = TAPDEM_OK
    rot = tangential_model()
    half_search = 0.5_dp * prm%search_distance
    do s = 1, nsteps
      d2max = 0.0_dp
      msd_step = 0.0_dp
      do i = 1, n
        v(:, i) = v(:, i) + (f(:, i) * inv_mass(i) + grav) * dt
        dx = v(:, i) * dt
        x(:, i) = x(:, i) + dx
        d2 = dx(1)**2 + dx(2)**2 + dx(3)**2
        if (d2 > d2max) d2max = d2
        if (msd_on) msd_step = msd_step + dx**2
      end do
      if (rot) then
        do i = 1, n
          w(:, i) = w(:, i) + tq(:, i) * (inv_inertia(i) * dt)
        end do
      end if
      if (msd_on) then
        msd_sum = msd_sum + msd_step / real(n, dp)
        msd_steps = msd_steps + 1
      end if
      time = time + dt
      nstep = nstep + 1
      call advance_boundaries(dbound)
      call wrap_periodic()
      dmax = max(sqrt(d2max), dbound)
      acc_disp = acc_disp + dmax
      call note_step_displacement(dmax)
      if (acc_disp > half_search - dmax) then
        call build_tables(ierr)
        if (ierr /= TAPDEM_OK) return
      end if
      call compute_forces(dt)
      if (.not. (d2max < huge(d2max))) then
        call report_nan(ierr)
        return
      end if
    end do
  end subroutine integrate

  !> Name the first particle whose position is no longer finite.
  subroutine report_nan(ierr)
    integer(ip), intent(out) :: ierr
    integer(ip) :: i
    character(len=200) :: buf
    buf = 'numerical blow-up: a displacement is NaN or infinite'
    do i = 1, n
      if (any(.not. (abs(x(:, i)) < huge(1.0_dp)))) then
        write(buf, '(a,i0,a)') 'numerical blow-up: particle ', i - 1, ' has a NaN or infinite position'
        exit
      end if
    end do
    call set_error(ierr, TAPDEM_ERR_NUMERIC, trim(buf))
  end subroutine report_nan
end module tapdem_integ2
