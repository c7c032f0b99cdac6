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
!> Wall slots are those of tapdem_neighbours (1 floor, 2..5 the lateral walls): a cylinder is slot
!> 2, and 3..5 are then inactive. A next container (a mesh, an inclined floor) is another value of
!> params_t%container with its case in each of these routines (and, for a floor that is not
!> the plane y = floor_u(2), curved_wall(1) true); nothing outside this module computes its shape.
module tapdem_container
  use tapdem_kinds, only: dp, ip
  use tapdem_param_table, only: params_t, CONTAINER_CYLINDER
  use tapdem_params, only: container_area, PI
  use tapdem_state, only: scene_params, box, wall_u, wall_v
  implicit none
  private
  public :: curved_wall, curved_wall_contact, container_gap_at_rest, container_area, pour_area, CYLINDER_WALL

  !> the slot of the cylinder's wall among the walls of tapdem_neighbours
  integer, parameter :: CYLINDER_WALL = 2

contains

  !> Whether wall k of the scene's container is curved (its geometry is curved_wall_contact's).
  pure logical function curved_wall(k)
    integer, intent(in) :: k
    curved_wall = k == CYLINDER_WALL .and. scene_params%container == CONTAINER_CYLINDER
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
