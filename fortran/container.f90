!> The curved walls of a container (docs/model.md sec. 4.1): the geometry of the walls whose
!> contact point, normal and gap depend on the sphere. The flat walls (the floor and the box's
!> planes) keep their fixed frames in tapdem_neighbours (wall_gap) and tapdem_forces (wall_frame);
!> a wall that is not a plane is described here, once, and both the near-wall lists and the wall
!> contacts ask curved_wall_contact for it. The walls are numbered as in tapdem_neighbours
!> (1 floor, 2..5 the lateral walls): a cylinder is lateral wall 2, and 3..5 are then inactive.
!> A next shape (a mesh, an inclined floor) is another case of curved_wall / curved_wall_contact.
module tapdem_container
  use tapdem_kinds, only: dp, ip
  use tapdem_params, only: CONTAINER_CYLINDER
  use tapdem_state, only: scene_params, box, wall_u
  implicit none
  private
  public :: curved_wall, curved_wall_contact, CYLINDER_WALL

  !> the slot of the cylinder's wall among the walls of tapdem_neighbours
  integer, parameter :: CYLINDER_WALL = 2

contains

  !> Whether wall k of the scene's container is curved (its geometry is curved_wall_contact's).
  pure logical function curved_wall(k)
    integer, intent(in) :: k
    curved_wall = k == CYLINDER_WALL .and. scene_params%container == CONTAINER_CYLINDER
  end function curved_wall

  !> Sphere (centre xi, radius ri) against curved wall k: the gap (negative: the overlap), the
  !> unit normal nrm from the sphere's centre to the nearest wall point, and that point.
  !> Cylinder: the vertical axis through (xcell/2, zcell/2) displaced with the lateral walls
  !> (wall_u, docs/model.md sec. 5), radius R; the normal is radial, rho/|rho| with rho the
  !> horizontal offset of the centre from the axis, gap = R - |rho| - ri. On the axis itself
  !> (|rho| = 0, gap R - ri > 0 by validation) the normal is taken along +x.
  pure subroutine curved_wall_contact(k, xi, ri, gap, nrm, point)
    integer, intent(in) :: k
    real(dp), intent(in) :: xi(3), ri
    real(dp), intent(out) :: gap, nrm(3), point(3)
    real(dp) :: c(3), rho(3), r
    select case (k)
    case (CYLINDER_WALL)
      c = [0.5_dp * box(1) + wall_u(1), xi(2), 0.5_dp * box(3) + wall_u(3)]
      rho = [xi(1) - c(1), 0.0_dp, xi(3) - c(3)]
      r = sqrt(rho(1)**2 + rho(3)**2)
      if (r > 0.0_dp) then
        nrm = rho / r
      else
        nrm = [1.0_dp, 0.0_dp, 0.0_dp]
      end if
      gap = scene_params%container_radius - r - ri
      point = c + scene_params%container_radius * nrm
    case default
      gap = huge(1.0_dp); nrm = 0.0_dp; point = xi
    end select
  end subroutine curved_wall_contact
end module tapdem_container
