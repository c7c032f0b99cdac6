!> Pure contact kernels: the Walton-Braun normal force with history (docs/model.md sec. 2, D1, D2) and
!> Walton's incremental Mindlin-Deresiewicz tangential force (docs/model.md sec. 3, D3, D4).
!> They know nothing of particles or walls; tapdem_forces hands them the contact geometry.
module tapdem_contact_law
  use tapdem_kinds, only: dp, ip
  implicit none
  private
  public :: normal_force, tangential_force

contains

  !> Walton-Braun partially latching spring (thesis Eqs. 2.1-2.3, docs/model.md sec. 2).
  !> Loading on k1 while delta >= delta_max; otherwise on the k2 line k2*(delta - delta_0),
  !> delta_0 = delta_max*(1 - k1/k2), clipped at 0. `unl` = 1 - k1/k2 in constant mode (1 - e^2);
  !> in slope mode k2 = k1 + S*F_max with F_max = k1*delta_max (D2).
  pure subroutine normal_force(delta, k1, unl, slope_mode, slope, dmax, fn)
    real(dp), intent(in) :: delta       !< overlap, > 0 [m]
    real(dp), intent(in) :: k1          !< loading stiffness [N/m]
    real(dp), intent(in) :: unl         !< 1 - k1/k2 (constant mode)
    logical, intent(in) :: slope_mode
    real(dp), intent(in) :: slope       !< S [1/m] (slope mode)
    real(dp), intent(inout) :: dmax     !< maximum overlap of this contact so far [m]
    real(dp), intent(out) :: fn         !< normal force magnitude, >= 0 [N]
    real(dp) :: k2
    if (delta >= dmax) then
      dmax = delta
      fn = k1 * delta
    else if (.not. slope_mode) then
      ! k2*(delta - delta_0) with k2 = k1/(1-unl), delta_0 = dmax*unl
      fn = max(0.0_dp, k1 * (delta - dmax*unl) / (1.0_dp - unl))
    else
      k2 = k1 + slope * k1 * dmax
      fn = max(0.0_dp, k2 * (delta - dmax*(1.0_dp - k1/k2)))
    end if
  end subroutine normal_force

  !> Walton's incremental Mindlin-Deresiewicz law in 3-D (docs/model.md sec. 3.2, steps 2-8).
  !> s: stored tangential force (global frame); it accumulates along the slip of the second body
  !> relative to the first, so the friction force is +s on the first body and -s on the second.
  !> tstar: turning-point force, signed along the current force axis; dir: branch direction
  !> (+1, -1, 0 = none yet); nold: normal force at the previous step.
  pure subroutine tangential_force(nrm, ds, fn, mu, kt0, gexp, s, tstar, dir, nold)
    real(dp), intent(in) :: nrm(3)      !< unit contact normal (first body -> second)
    real(dp), intent(in) :: ds(3)       !< tangential slip increment of the contact point [m]
    real(dp), intent(in) :: fn          !< current normal force [N]
    real(dp), intent(in) :: mu          !< friction coefficient
    real(dp), intent(in) :: kt0         !< initial tangential stiffness [N/m]
    real(dp), intent(in) :: gexp        !< exponent gamma of the stiffness law (1/3)
    real(dp), intent(inout) :: s(3)
    real(dp), intent(inout) :: tstar
    integer(ip), intent(inout) :: dir
    real(dp), intent(inout) :: nold
    real(dp) :: smag, snew, es(3), dpar, dperp(3), fmax, denom, base, kt, spar, dsm
    integer(ip) :: d

    ! 2. carry the stored force into the current tangent plane, magnitude preserved (D4)
    smag = sqrt(s(1)**2 + s(2)**2 + s(3)**2)
    if (smag > 0.0_dp) then
      s = s - (s(1)*nrm(1) + s(2)*nrm(2) + s(3)*nrm(3)) * nrm
      snew = sqrt(s(1)**2 + s(2)**2 + s(3)**2)
      if (snew > 0.0_dp) then
        s = s * (smag / snew)
      else
        s = 0.0_dp
        smag = 0.0_dp
      end if
    end if
    ! 4. the turning point follows the normal force; T itself is not scaled (D3)
    if (nold > 0.0_dp) tstar = tstar * (fn / nold)
    nold = fn
    if (.not. (fn > 0.0_dp)) then          ! force-separated contact (docs/model.md sec. 3.1 guards)
      s = 0.0_dp; tstar = 0.0_dp; dir = 0
      return
    end if
    fmax = mu * fn
    ! 5. split the increment along the force axis and across it
    if (smag > 0.0_dp) then
      es = s / smag
    else
      dsm = sqrt(ds(1)**2 + ds(2)**2 + ds(3)**2)
      if (.not. (dsm > 0.0_dp)) return
      es = ds / dsm
      tstar = 0.0_dp
      dir = 0
    end if
    dpar = ds(1)*es(1) + ds(2)*es(2) + ds(3)*es(3)
    dperp = ds - dpar * es
    ! 6. branch direction; a reversal makes the current force the turning point
    if (dpar > 0.0_dp) then
      d = 1
    else if (dpar < 0.0_dp) then
      d = -1
    else
      d = dir
    end if
    if (dir /= 0 .and. d /= dir) tstar = smag
    dir = d
    ! Walton's stiffness k_t = k_t0 [1 - d (T - T*)/(mu N - d T*)]^gamma  (thesis Eq. 2.5), its base
    ! clipped to [0, 1] (D3): above 1 when a rising N has carried T* past T, and then k_t > k_t0
    ! would let a closed cycle of N and slip return more work than it took
    denom = fmax - real(d, dp) * tstar
    if (denom > 0.0_dp) then
      base = min(1.0_dp - real(d, dp) * (smag - tstar) / denom, 1.0_dp)
      kt = kt0 * max(base, 0.0_dp)**gexp
    else
      kt = 0.0_dp
    end if
    ! 7. update; a sideways change of slip is loaded with k_t0
    spar = smag + kt * dpar
    s = spar * es + kt0 * dperp
    if (spar < 0.0_dp) then
      ! the force axis flipped: express T* and the branch along the new axis
      tstar = -tstar
      dir = -dir
    end if
    ! 8. Coulomb limit
    snew = sqrt(s(1)**2 + s(2)**2 + s(3)**2)
    if (snew > fmax) s = s * (fmax / snew)
  end subroutine tangential_force
end module tapdem_contact_law
