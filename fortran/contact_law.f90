!> The contact laws, each stated once: the Walton-Braun normal force with history (docs/model.md
!> sec. 2, D1, D2), the slip of the contact point, Walton's incremental Mindlin-Deresiewicz
!> tangential force with its Coulomb limit (sec. 3, D3, D4) and the lever of the torques. They
!> know nothing of particles, walls or tables: every input is an argument and the history each
!> needs is passed in and out, never owned (the slot shape of LAMMPS GRANULAR's kernels).
!>
!> Every procedure is elemental (tangential_force, for one contact, pure) and written with selects
!> instead of branches. The fused pair kernel (tapdem_pair_kernel) calls them on the lane arrays of
!> a block of 32 contacts, where link-time optimisation inlines them (meson.build: b_lto,
!> -fno-semantic-interposition) and gfortran vectorises the lanes; the wall contacts and the
!> reference pair loop (tapdem_forces) call them one contact at a time, the tangential law through
!> tangential_force. That law comes in three pieces, tangential_axis (steps 2 and 4-6 of
!> sec. 3.2), walton_stiffness (thesis Eq. 2.5) and tangential_update (steps 7-8), because the
!> fused kernel takes the stiffness's power for all its lanes at once between them.
!>
!> Rounding. On x86-64-v3 gfortran contracts a*b + c into a fused multiply-add, and which product
!> of a*b + c*d it fuses can depend on the code the sum is inlined into. So in every sum of
!> products here the second product is in parentheses, which gfortran rounds on its own
!> (-fprotect-parens, its default): a*b + (c*d) + e*f is fma(e, f, fma(a, b, c*d)) wherever a law
!> is inlined, the roundings both paths had before the laws were written once. `fused` chooses
!> between two roundings of the same arithmetic: .true., the fused kernel's (a unit vector as its
!> components times one reciprocal square root, the Coulomb test on squares); .false., the scalar
!> one (components divided by the norm, the test on the norm, a force let go of stored as +0),
!> which the walls and the reference pair loop use. The two differ in the last bit of a force
!> (tests/test_kernel.py checks the pair paths against each other to 1e-11 of the largest force);
!> both are kept so that every trajectory is bit for bit what it was before the laws were written
!> once, here (docs/performance.md, "Contact law stated once").
module tapdem_contact_law
  use tapdem_kinds, only: dp, ip
  use, intrinsic :: iso_fortran_env, only: sp => real32, i4 => int32
  implicit none
  private
  public :: normal_force, slip_increment, tangential_axis, walton_stiffness, walton_stiffness_third, &
            tangential_update, lever, tangential_force, cube_root, CB_LO, CB_HI

  real(dp), parameter :: CB_LO = 2.0_dp**(-126), CB_HI = 2.0_dp**127   !< the range of cube_root

contains

  !> Walton-Braun partially latching spring (thesis Eqs. 2.1-2.3, docs/model.md sec. 2).
  !> Loading on k1 while delta >= delta_max; otherwise on the k2 line k2*(delta - delta_0),
  !> delta_0 = delta_max*(1 - k1/k2), clipped at 0. `unl` = 1 - k1/k2 in constant mode (1 - e^2);
  !> in slope mode k2 = k1 + S*F_max with F_max = k1*delta_max (D2). Both lines are evaluated and
  !> one selected (the same value as a branch: k2 (delta - delta_0) >= k1 delta exactly when
  !> delta >= delta_max).
  elemental subroutine normal_force(delta, k1, unl, slope_mode, slope, dmax, fn)
    real(dp), intent(in) :: delta       !< overlap, > 0 [m]
    real(dp), intent(in) :: k1          !< loading stiffness [N/m]
    real(dp), intent(in) :: unl         !< 1 - k1/k2 (constant mode)
    logical, intent(in) :: slope_mode
    real(dp), intent(in) :: slope       !< S [1/m] (slope mode)
    real(dp), intent(inout) :: dmax     !< maximum overlap of this contact so far [m]
    real(dp), intent(out) :: fn         !< normal force magnitude, >= 0 [N]
    real(dp) :: k2, fu
    if (slope_mode) then
      k2 = k1 + slope * k1 * dmax
      fu = max(0.0_dp, k2 * (delta - dmax * (1.0_dp - k1 / k2)))
    else
      ! k2*(delta - delta_0) with k2 = k1/(1-unl), delta_0 = dmax*unl
      fu = max(0.0_dp, k1 * (delta - dmax * unl) / (1.0_dp - unl))
    end if
    fn = merge(k1 * delta, fu, delta >= dmax)
    dmax = max(delta, dmax)
  end subroutine normal_force

  !> Slip increment of the second body's contact point relative to the first's over dt (docs/model.md
  !> sec. 3.2 step 3), lever arms R (D4): ds = (c - (c.n) n) dt with c = u - a x n, u the velocity
  !> of the second body relative to the first (v_j - v_i; a wall's velocity - v_i) and a the sum of
  !> the lever-weighted spins (R_j w_j + R_i w_i; R_i w_i against a wall).
  elemental subroutine slip_increment(u1, u2, u3, a1, a2, a3, n1, n2, n3, dt, ds1, ds2, ds3)
    real(dp), intent(in) :: u1, u2, u3  !< relative velocity [m/s]
    real(dp), intent(in) :: a1, a2, a3  !< R_j w_j + R_i w_i [m/s]
    real(dp), intent(in) :: n1, n2, n3  !< unit normal, first body -> second
    real(dp), intent(in) :: dt          !< time over which the slip accrues [s]
    real(dp), intent(out) :: ds1, ds2, ds3   !< tangential slip [m]
    real(dp) :: c1, c2, c3, cn
    c1 = u1 - (a2 * n3 - (a3 * n2))
    c2 = u2 - (a3 * n1 - (a1 * n3))
    c3 = u3 - (a1 * n2 - (a2 * n1))
    cn = c1 * n1 + (c2 * n2) + c3 * n3
    ds1 = (c1 - cn * n1) * dt
    ds2 = (c2 - cn * n2) * dt
    ds3 = (c3 - cn * n3) * dt
  end subroutine slip_increment

  !> Walton's incremental Mindlin-Deresiewicz law in 3-D (docs/model.md sec. 3.2), steps 2 and 4-6:
  !> the stored force S carried into the current tangent plane with its magnitude kept (D4), the
  !> turning point T* following the normal force (D3; T itself is not scaled), the force axis
  !> e_S (the slip's when there is no force yet, which also resets T* and the branch), the split
  !> of the slip along the axis and across it, the branch direction (a reversal makes the current
  !> force the turning point), and the base of Walton's stiffness (thesis Eq. 2.5),
  !> 1 - d (T - T*)/(mu N - d T*), clipped to at most 1 (D3: above 1 when a rising N has carried
  !> T* past T, and then k_t > k_t0 would let a closed cycle of N and slip return more work than
  !> it took; below 0 walton_stiffness gives 0). S accumulates along the slip of the second body
  !> relative to the first: the friction force is +S on the first body, -S on the second.
  elemental subroutine tangential_axis(fused, n1, n2, n3, ds1, ds2, ds3, fn, mu, s1, s2, s3, no, tst, dr, &
                                       smag, e1, e2, e3, dpar, q1, q2, q3, fmax, ok, denom, base)
    logical, intent(in) :: fused            !< the fused kernel's rounding (module header)
    real(dp), intent(in) :: n1, n2, n3      !< unit contact normal (first body -> second)
    real(dp), intent(in) :: ds1, ds2, ds3   !< tangential slip increment (slip_increment) [m]
    real(dp), intent(in) :: fn              !< normal force of this step [N]
    real(dp), intent(in) :: mu              !< friction coefficient
    real(dp), intent(in) :: s1, s2, s3      !< stored tangential force S [N]
    real(dp), intent(in) :: no              !< normal force of the previous step, N_old [N]
    real(dp), intent(inout) :: tst          !< turning point T*, signed along the force axis [N]
    real(dp), intent(inout) :: dr           !< branch direction: +1, -1, 0 (none yet)
    real(dp), intent(out) :: smag           !< |S| carried into the plane (0: no force) [N]
    real(dp), intent(out) :: e1, e2, e3     !< force axis e_S
    real(dp), intent(out) :: dpar           !< slip along e_S [m]
    real(dp), intent(out) :: q1, q2, q3     !< slip across e_S [m]
    real(dp), intent(out) :: fmax           !< Coulomb limit mu N [N]
    real(dp), intent(out) :: ok             !< 1: the contact carries a tangential force, 0: none
    real(dp), intent(out) :: denom          !< mu N - d T* [N]
    real(dp), intent(out) :: base           !< base of the stiffness law, at most 1
    real(dp) :: ss, sn, p1, p2, p3, pp, sc, sm, dsm2, uds, dn
    ! 2. S_proj = S - (S.n) n; S := |S| e_S with e_S = S_proj/|S_proj|
    ss = s1 * s1 + (s2 * s2) + s3 * s3
    sn = s1 * n1 + (s2 * n2) + s3 * n3
    p1 = s1 - sn * n1; p2 = s2 - sn * n2; p3 = s3 - sn * n3
    pp = p1 * p1 + (p2 * p2) + p3 * p3
    smag = merge(sqrt(ss), 0.0_dp, pp > 0.0_dp)
    if (fused) then
      sc = 1.0_dp / sqrt(merge(pp, 1.0_dp, pp > 0.0_dp))
      e1 = p1 * sc; e2 = p2 * sc; e3 = p3 * sc
    else                              ! S_proj scaled to |S|, then divided by |S|
      sc = sqrt(merge(pp, 1.0_dp, pp > 0.0_dp))
      sm = merge(smag, 1.0_dp, pp > 0.0_dp)
      e1 = (p1 * (sm / sc)) / sm; e2 = (p2 * (sm / sc)) / sm; e3 = (p3 * (sm / sc)) / sm
    end if
    ! 4. T* follows N (D3)
    tst = merge(tst * (fn / merge(no, 1.0_dp, no > 0.0_dp)), tst, no > 0.0_dp)
    fmax = mu * fn
    ! 5. no force yet: the slip sets the axis. uds = 1: the axis comes from the slip; ok = 1: the
    ! contact carries a tangential force (nested selects: a vectorisable form of .and. and .or.)
    dsm2 = ds1 * ds1 + (ds2 * ds2) + ds3 * ds3
    uds = merge(0.0_dp, merge(1.0_dp, 0.0_dp, dsm2 > 0.0_dp), pp > 0.0_dp)
    ok = merge(merge(1.0_dp, uds, pp > 0.0_dp), 0.0_dp, fn > 0.0_dp)
    if (fused) then
      sc = 1.0_dp / sqrt(merge(dsm2, 1.0_dp, uds > 0.0_dp))
      e1 = merge(ds1 * sc, e1, uds > 0.0_dp)
      e2 = merge(ds2 * sc, e2, uds > 0.0_dp)
      e3 = merge(ds3 * sc, e3, uds > 0.0_dp)
    else
      sc = sqrt(merge(dsm2, 1.0_dp, uds > 0.0_dp))
      e1 = merge(ds1 / sc, e1, uds > 0.0_dp)
      e2 = merge(ds2 / sc, e2, uds > 0.0_dp)
      e3 = merge(ds3 / sc, e3, uds > 0.0_dp)
    end if
    tst = merge(0.0_dp, tst, uds > 0.0_dp); dr = merge(0.0_dp, dr, uds > 0.0_dp)
    dpar = ds1 * e1 + (ds2 * e2) + ds3 * e3
    q1 = ds1 - dpar * e1; q2 = ds2 - dpar * e2; q3 = ds3 - dpar * e3
    ! 6. branch; a reversal (dn = -dr /= 0) sets T* = T
    dn = merge(1.0_dp, merge(-1.0_dp, dr, dpar < 0.0_dp), dpar > 0.0_dp)
    tst = merge(smag, tst, dr * dn < 0.0_dp)
    dr = dn
    denom = fmax - dn * tst
    base = min(1.0_dp - dn * (smag - tst) / merge(denom, 1.0_dp, denom > 0.0_dp), 1.0_dp)
  end subroutine tangential_axis

  !> Walton's stiffness k_t = k_t0 base**gamma (thesis Eq. 2.5), with the base of tangential_axis
  !> cut off below at 0 (D3); 0 when mu N - d T* <= 0.
  elemental real(dp) function walton_stiffness(base, denom, kt0, gexp) result(kt)
    real(dp), intent(in) :: base, denom
    real(dp), intent(in) :: kt0         !< initial tangential stiffness [N/m]
    real(dp), intent(in) :: gexp        !< exponent gamma
    kt = merge(kt0 * max(base, 0.0_dp)**gexp, 0.0_dp, denom > 0.0_dp)
  end function walton_stiffness

  !> walton_stiffness for gamma = 1/3 through cube_root, without a libm call: right for bases
  !> in [CB_LO, CB_HI] and <= 0 (the caller takes walton_stiffness for the others, none seen).
  elemental real(dp) function walton_stiffness_third(base, denom, kt0) result(kt)
    real(dp), intent(in) :: base, denom, kt0
    kt = merge(kt0 * cube_root(min(max(base, CB_LO), CB_HI)), 0.0_dp, base > 0.0_dp .and. denom > 0.0_dp)
  end function walton_stiffness_third

  !> Walton's law, steps 7-8 of docs/model.md sec. 3.2: the update S = (|S| + k_t ds_par) e_S +
  !> k_t0 ds_perp (a sideways change of slip is loaded with k_t0); if the force axis flipped
  !> (|S| + k_t ds_par < 0), T* and the branch are expressed along the new axis; the Coulomb limit
  !> |S| <= mu N (D3). A contact without a tangential force (ok = 0) keeps none, and a
  !> force-separated one (N = 0) no turning point or branch either.
  elemental subroutine tangential_update(fused, smag, kt, dpar, e1, e2, e3, q1, q2, q3, kt0, fmax, ok, fn, &
                                         s1, s2, s3, tst, dr)
    logical, intent(in) :: fused            !< the fused kernel's rounding (module header)
    real(dp), intent(in) :: smag, dpar, e1, e2, e3, q1, q2, q3, fmax, ok !< of tangential_axis
    real(dp), intent(in) :: kt              !< Walton's stiffness (walton_stiffness) [N/m]
    real(dp), intent(in) :: kt0             !< initial tangential stiffness [N/m]
    real(dp), intent(in) :: fn              !< normal force of this step [N]
    real(dp), intent(out) :: s1, s2, s3     !< the new tangential force S [N]
    real(dp), intent(inout) :: tst, dr      !< turning point and branch (tangential_axis)
    real(dp) :: spar, snew2, sc
    ! 7. update; sideways with k_t0
    spar = smag + kt * dpar
    s1 = spar * e1 + (kt0 * q1)
    s2 = spar * e2 + (kt0 * q2)
    s3 = spar * e3 + (kt0 * q3)
    tst = merge(-tst, tst, spar < 0.0_dp)
    dr = merge(-dr, dr, spar < 0.0_dp)
    ! 8. Coulomb limit
    snew2 = s1 * s1 + (s2 * s2) + s3 * s3
    if (fused) then
      sc = merge(fmax / sqrt(merge(snew2, 1.0_dp, snew2 > fmax * fmax)), 1.0_dp, snew2 > fmax * fmax)
      sc = sc * ok
      s1 = s1 * sc; s2 = s2 * sc; s3 = s3 * sc
    else                              ! a force let go of is +0, as the scalar law always kept it
      sc = sqrt(snew2)
      sc = merge(fmax / merge(sc, 1.0_dp, sc > fmax), 1.0_dp, sc > fmax)
      s1 = merge(s1 * sc, 0.0_dp, ok > 0.0_dp)
      s2 = merge(s2 * sc, 0.0_dp, ok > 0.0_dp)
      s3 = merge(s3 * sc, 0.0_dp, ok > 0.0_dp)
    end if
    tst = merge(tst, 0.0_dp, fn > 0.0_dp); dr = merge(dr, 0.0_dp, fn > 0.0_dp)
  end subroutine tangential_update

  !> The lever n x S of the friction torques (docs/model.md sec. 3.2 step 9): tau_i = R_i n x S,
  !> tau_j = R_j n x S.
  elemental subroutine lever(n1, n2, n3, s1, s2, s3, l1, l2, l3)
    real(dp), intent(in) :: n1, n2, n3, s1, s2, s3
    real(dp), intent(out) :: l1, l2, l3   !< [N]
    l1 = n2 * s3 - (n3 * s2)
    l2 = n3 * s1 - (n1 * s3)
    l3 = n1 * s2 - (n2 * s1)
  end subroutine lever

  !> Walton's tangential law for one contact, steps 2-8 (tangential_axis, walton_stiffness,
  !> tangential_update) in the scalar rounding: the walls, the reference pair loop and
  !> api_tangential_path. s: stored tangential force (global frame), +s on the first body;
  !> tstar: turning point, signed along the force axis; dir: branch direction (+1, -1, 0 = none
  !> yet); nold: normal force at the previous step, set to fn.
  pure subroutine tangential_force(nrm, ds, fn, mu, kt0, gexp, s, tstar, dir, nold)
    real(dp), intent(in) :: nrm(3)      !< unit contact normal (first body -> second)
    real(dp), intent(in) :: ds(3)       !< tangential slip increment of the contact point [m]
    real(dp), intent(in) :: fn          !< current normal force [N]
    real(dp), intent(in) :: mu          !< friction coefficient
    real(dp), intent(in) :: kt0         !< initial tangential stiffness [N/m]
    real(dp), intent(in) :: gexp        !< exponent gamma of the stiffness law (1/3)
    real(dp), intent(inout) :: s(3)     !< [N]
    real(dp), intent(inout) :: tstar    !< [N]
    integer(ip), intent(inout) :: dir
    real(dp), intent(inout) :: nold     !< [N]
    real(dp) :: dr, smag, e(3), dpar, q(3), fmax, ok, denom, base
    dr = real(dir, dp)
    call tangential_axis(.false., nrm(1), nrm(2), nrm(3), ds(1), ds(2), ds(3), fn, mu, s(1), s(2), s(3), nold, &
                         tstar, dr, smag, e(1), e(2), e(3), dpar, q(1), q(2), q(3), fmax, ok, denom, base)
    call tangential_update(.false., smag, walton_stiffness(base, denom, kt0, gexp), dpar, e(1), e(2), e(3), &
                           q(1), q(2), q(3), kt0, fmax, ok, fn, s(1), s(2), s(3), tstar, dr)
    dir = nint(dr, ip)
    nold = fn
  end subroutine tangential_force

  !> x**(1/3) for x in [CB_LO, CB_HI] (where a single-precision first guess exists), without a
  !> libm call and without a branch, so that the loop calling it vectorises: a bit-level first
  !> guess of x**(-1/3) in single precision, two Newton steps with their second-order term for the
  !> inverse cube root (no division), and one Newton step on the cube root itself. Within 1 ulp of
  !> the correctly rounded value (tests/test_kernel.py checks it against libm's pow).
  elemental real(dp) function cube_root(x) result(c)
    real(dp), intent(in) :: x
    ! bits(x**(-1/3)) ~ (4/3) bits(1) - bits(x)/3, the constant tuned over the mantissa: within
    ! 3.4 % of x**(-1/3); each step below cubes the error (2.0e-4, then 3.6e-11); the last step
    ! on the cube root brings it to rounding.
    integer(i4), parameter :: MAGIC = 1419915818_i4     ! z'54A2322A'
    integer(i4) :: b
    real(dp) :: r, h, y
    b = transfer(real(x, sp), b)
    b = MAGIC - b / 3_i4
    r = real(transfer(b, 1.0_sp), dp)
    h = 1.0_dp - x * (r * r * r)
    r = r + r * h * (1.0_dp / 3.0_dp + h * (2.0_dp / 9.0_dp))
    h = 1.0_dp - x * (r * r * r)
    r = r + r * h * (1.0_dp / 3.0_dp + h * (2.0_dp / 9.0_dp))
    y = x * (r * r)
    c = y - (y * y * y - x) * (r * r) * (1.0_dp / 3.0_dp)
  end function cube_root
end module tapdem_contact_law
