!> The container's walls that are not planes (docs/model.md sec. 4.1): the one place their geometry
!> lives. The flat walls (the floor and the box's planes) keep their fixed frames in
!> tapdem_neighbours (wall_gap) and tapdem_forces (wall_frame), unchanged; a wall that is not a
!> plane is described here, once, and everything else asks this module:
!>   curved_wall(k)                  whether wall slot k is curved in this scene;
!>   curved_wall_contact(k, ...)     gap (distance), unit normal, nearest wall point and the wall's
!>                                   velocity, for a sphere, at the walls' current displacement
!>                                   (the near-wall lists, the Verlet audit, the wall contacts,
!>                                   the observables, the fault check of a cycle);
!>   container_gap_at_rest(p, ...)   the same gap with the walls at rest, from a scene alone (the
!>                                   set-up check, the pour column and the lattice start);
!>   container_area(p)               the horizontal cross-section (the bulk solids fraction, the
!>                                   fit check): defined in tapdem_params, whose fit check needs it
!>                                   before any state exists, and re-exported here;
!>   pour_area(p, rmax)              the cross-section the pour column's height is reckoned over.
!> Wall slots are those of tapdem_neighbours (1 floor, 2..5 the lateral walls, 6..13 the rough
!> floor's colours): a cylinder is slot 2, and 3..5 are then inactive. A rough floor (docs/model.md
!> sec. 4.2) is a lattice of fixed spheres, one curved wall per colour of the lattice: slot
!> FLOOR_SPHERE_WALL + c answers with the nearest site of colour c (4 colours of a square lattice,
!> 8 of a triangular one), and sites of one colour are at least 2*(r_max + r_f) apart, so that a
!> sphere touches at most one of them and a slot's contact history belongs to one fixed sphere. A next container (a mesh, an inclined floor) is another value of
!> params_t%container with its case in each of these routines (and, for a floor that is not
!> the plane y = floor_u(2), curved_wall(1) true); nothing outside this module computes its shape.
module tapdem_container
  use tapdem_kinds, only: dp, ip
  use tapdem_param_table, only: params_t, CONTAINER_CYLINDER, FLOOR_PLANE, FLOOR_TRIANGULAR, WALLS_PERIODIC
  use tapdem_params, only: container_area, PI
  use tapdem_state, only: scene_params, box, wall_u, wall_v, floor_u, floor_v
  implicit none
  private
  public :: curved_wall, curved_wall_contact, container_gap_at_rest, container_area, pour_area, CYLINDER_WALL
  public :: FLOOR_SPHERE_WALL, MAX_FLOOR_COLOURS, floor_colours, floor_base, floor_pitch, floor_sites

  !> the slot of the cylinder's wall among the walls of tapdem_neighbours
  integer, parameter :: CYLINDER_WALL = 2
  !> the slot of the rough floor's colour 0; colour c is slot FLOOR_SPHERE_WALL + c
  integer, parameter :: FLOOR_SPHERE_WALL = 6
  !> the most colours a floor lattice has (the triangular lattice's 2 x 4)
  integer, parameter :: MAX_FLOOR_COLOURS = 8

contains

  !> Whether wall k of the scene's container is curved (its geometry is curved_wall_contact's).
  pure logical function curved_wall(k)
    integer, intent(in) :: k
    curved_wall = (k == CYLINDER_WALL .and. scene_params%container == CONTAINER_CYLINDER) .or. &
                  (k >= FLOOR_SPHERE_WALL .and. k < FLOOR_SPHERE_WALL + floor_colours(scene_params))
  end function curved_wall

  !> Sphere (centre xi, radius ri) against curved wall k of the scene being simulated: the gap
  !> (negative: the overlap), the unit normal nrm from the sphere's centre to the nearest wall
  !> point, that point, and the wall's velocity vw there (its mean velocity over the step, the one
  !> the slip increment uses, docs/model.md sec. 4).
  !> Cylinder: the vertical axis through (xcell/2, zcell/2) displaced with the lateral walls
  !> (wall_u, docs/model.md sec. 5; in a horizontal tap it moves in x with the floor), radius R;
  !> the normal is radial, rho/|rho| with rho the horizontal offset of the centre from the axis,
  !> gap = R - |rho| - ri; the tube moves rigidly, so its velocity is the lateral walls', wall_v.
  !> On the axis itself (|rho| = 0, gap R - ri > 0 by validation) the normal is taken along +x.
  pure subroutine curved_wall_contact(k, xi, ri, gap, nrm, point, vw)
    integer, intent(in) :: k
    real(dp), intent(in) :: xi(3), ri
    real(dp), intent(out) :: gap, nrm(3), point(3), vw(3)
    real(dp) :: c(3)
    select case (k)
    case (CYLINDER_WALL)
      c = [0.5_dp * box(1) + wall_u(1), xi(2), 0.5_dp * box(3) + wall_u(3)]
      call tube(xi, ri, c, scene_params%container_radius, gap, nrm)
      point = c + scene_params%container_radius * nrm
      vw = wall_v
    case (FLOOR_SPHERE_WALL:FLOOR_SPHERE_WALL + MAX_FLOOR_COLOURS - 1)
      call floor_sphere(k - FLOOR_SPHERE_WALL, xi, ri, gap, nrm, point)
      vw = floor_v
    case default
      gap = huge(1.0_dp); nrm = 0.0_dp; point = xi; vw = 0.0_dp
    end select
  end subroutine curved_wall_contact

  !> The gap (negative: the overlap) of a sphere at xi of radius ri with the container's curved
  !> walls at rest, from the scene p alone (before a simulation exists); huge for a box.
  pure real(dp) function container_gap_at_rest(p, xi, ri) result(gap)
    type(params_t), intent(in) :: p
    real(dp), intent(in) :: xi(3), ri
    real(dp) :: nrm(3)
    if (p%container == CONTAINER_CYLINDER) then
      call tube(xi, ri, [0.5_dp * p%box(1), xi(2), 0.5_dp * p%box(3)], p%container_radius, gap, nrm)
    else
      gap = huge(1.0_dp)
    end if
  end function container_gap_at_rest

  !> The cross-section over which the pour column's height is reckoned [m^2] (tapdem_protocol,
  !> pour_positions; spheres up to rmax): the box's xcell*zcell (as it always was); in the
  !> cylinder the disc open to the centres, pi (R - rmax)^2 (in a tube a few d wide far less than
  !> pi R^2: at 0.30 of pi R^2 the random addition jams), and at least pi d_max^2/6 (a single
  !> column then at 0.30 along its height).
  pure real(dp) function pour_area(p, rmax) result(a)
    type(params_t), intent(in) :: p
    real(dp), intent(in) :: rmax
    if (p%container == CONTAINER_CYLINDER) then
      a = max(PI * (p%container_radius - rmax)**2, PI * (2.0_dp * rmax)**2 / 6.0_dp)
    else
      a = p%box(1) * p%box(3)
    end if
  end function pour_area

  !> The colours of scene p's floor lattice (docs/model.md sec. 4.2): 0 without one, 4 for the
  !> square lattice (the parities of its two indices), 8 for the triangular one (the parity along
  !> a row and the row modulo 4, so that the rows of a colour share their offset and the colour is a
  !> rectangular lattice of 2a x 2*sqrt(3)*a).
  pure integer function floor_colours(p)
    type(params_t), intent(in) :: p
    select case (p%floor_lattice)
    case (FLOOR_PLANE)
      floor_colours = 0
    case (FLOOR_TRIANGULAR)
      floor_colours = 8
    case default
      floor_colours = 4
    end select
  end function floor_colours

  !> The height of the rough floor's top above the floor plane: 2 r_f, 0 without a floor lattice
  !> (where the pour column and the lattice start begin).
  pure real(dp) function floor_base(p)
    type(params_t), intent(in) :: p
    floor_base = merge(2.0_dp * p%floor_sphere_radius, 0.0_dp, p%floor_lattice /= FLOOR_PLANE)
  end function floor_base

  !> The floor lattice's pitch a: floor_sphere_pitch, or 2 r_f (touching spheres) when that is 0.
  pure real(dp) function floor_pitch(p)
    type(params_t), intent(in) :: p
    floor_pitch = merge(p%floor_sphere_pitch, 2.0_dp * p%floor_sphere_radius, p%floor_sphere_pitch > 0.0_dp)
  end function floor_pitch

  !> The floor lattice of scene p at rest: site (i, j) (0-based) is at x = x0 + off(j) + i a,
  !> z = z0 + j h, with h = a (square) or a sqrt(3)/2 (triangular, off(j) = a/2 on odd rows, else 0).
  !> Periodic walls: the lattice repeats with the box (x0 = a/2, z0 = h/2; nx = xcell/a, nz =
  !> zcell/h, which validate_params has checked are whole multiples of the colour periods). Solid
  !> walls and the cylinder: as many sites as fit between the walls (every sphere inside them),
  !> centred in the box; in the cylinder only the sites within R - r_f of the axis exist (site_exists).
  pure subroutine floor_sites(p, a, h, x0, z0, nx, nz)
    type(params_t), intent(in) :: p
    real(dp), intent(out) :: a, h, x0, z0
    integer, intent(out) :: nx, nz
    real(dp) :: rf, offmax
    rf = p%floor_sphere_radius
    a = floor_pitch(p)
    h = a
    offmax = 0.0_dp
    if (p%floor_lattice == FLOOR_TRIANGULAR) then
      h = 0.5_dp * sqrt(3.0_dp) * a
      offmax = 0.5_dp * a
    end if
    if (p%lateral_walls == WALLS_PERIODIC) then
      nx = nint(p%box(1) / a); nz = nint(p%box(3) / h)
      x0 = 0.5_dp * a; z0 = 0.5_dp * h
    else
      nx = int((p%box(1) - 2.0_dp * rf - offmax) / a + 1.0e-9_dp) + 1
      nz = int((p%box(3) - 2.0_dp * rf) / h + 1.0e-9_dp) + 1
      x0 = 0.5_dp * (p%box(1) - (nx - 1) * a - offmax)
      z0 = 0.5_dp * (p%box(3) - (nz - 1) * h)
    end if
  end subroutine floor_sites

  !> Sphere (centre xi, radius ri) against colour c (0-based) of the rough floor: the nearest site
  !> s of that colour (the floor displaced by floor_u), the gap |s - xi| - ri - r_f, the unit
  !> normal (s - xi)/|s - xi| and the nearest point of the fixed sphere, s - r_f n. The colour is a
  !> rectangular lattice, so its nearest site is found coordinate by coordinate. A site that does not
  !> exist (beyond the solid walls' lattice, or outside the cylinder) gives no contact: the gap is
  !> then max(gap, 0), a lower bound of the gap to any site of the colour that exists (none of which
  !> is nearer), so that the near-wall lists stay complete.
  pure subroutine floor_sphere(c, xi, ri, gap, nrm, point)
    integer, intent(in) :: c
    real(dp), intent(in) :: xi(3), ri
    real(dp), intent(out) :: gap, nrm(3), point(3)
    real(dp) :: a, h, x0, z0, off, rf, s(3), d(3), r, rows
    integer :: nx, nz, ci, cj, jm, i, j
    logical :: exists
    call floor_sites(scene_params, a, h, x0, z0, nx, nz)
    rf = scene_params%floor_sphere_radius
    jm = merge(4, 2, scene_params%floor_lattice == FLOOR_TRIANGULAR)
    ci = mod(c, 2); cj = c / 2
    rows = real(jm, dp) * h
    j = cj + jm * nint((xi(3) - floor_u(3) - z0 - cj * h) / rows)
    off = 0.0_dp
    if (scene_params%floor_lattice == FLOOR_TRIANGULAR .and. mod(cj, 2) == 1) off = 0.5_dp * a
    i = ci + 2 * nint((xi(1) - floor_u(1) - x0 - off - ci * a) / (2.0_dp * a))
    s = [x0 + off + i * a, rf, z0 + j * h]
    exists = .true.
    if (scene_params%lateral_walls /= WALLS_PERIODIC) then
      exists = i >= 0 .and. i < nx .and. j >= 0 .and. j < nz
      if (exists .and. scene_params%container == CONTAINER_CYLINDER) &
        exists = (s(1) - 0.5_dp * box(1))**2 + (s(3) - 0.5_dp * box(3))**2 <= &
                 (scene_params%container_radius - rf)**2 * (1.0_dp + 1.0e-12_dp)
    end if
    s = s + floor_u
    d = s - xi
    r = sqrt(d(1)**2 + d(2)**2 + d(3)**2)
    if (r > 0.0_dp) then
      nrm = d / r
    else
      nrm = [0.0_dp, -1.0_dp, 0.0_dp]
    end if
    gap = r - ri - rf
    if (.not. exists) gap = max(gap, 0.0_dp)
    point = s - rf * nrm
  end subroutine floor_sphere

  !> A vertical tube of radius rc about the axis through c: gap and outward radial normal.
  pure subroutine tube(xi, ri, c, rc, gap, nrm)
    real(dp), intent(in) :: xi(3), ri, c(3), rc
    real(dp), intent(out) :: gap, nrm(3)
    real(dp) :: rho(3), r
    rho = [xi(1) - c(1), 0.0_dp, xi(3) - c(3)]
    r = sqrt(rho(1)**2 + rho(3)**2)
    if (r > 0.0_dp) then
      nrm = rho / r
    else
      nrm = [1.0_dp, 0.0_dp, 0.0_dp]
    end if
    gap = rc - r - ri
  end subroutine tube
end module tapdem_container
