!> The common state of one simulation (the legacy common block, as a module): particles, boundary,
!> clocks, MSD sums and the constants derived from the scene. Owned and allocated only by Fortran.
module tapdem_state
  use tapdem_kinds, only: dp, ip, i8
  use tapdem_params, only: params_t
  implicit none
  private
  public :: scene_params, initialised, n, x, images, v, w, force, torque, radius, inv_mass, inv_inertia, &
            mass, dt, time, nstep, k1_pair, k1_wall, unload_ratio_pair, unload_ratio_wall, kt0_pair, &
            kt0_wall, friction, wall_friction, floor_mu, tangential_exponent, slope_pair, slope_wall, slope_mode, gravity, &
            box, periodic, tangential_on, shortcuts, msd_on, fast_kernel, fast_walls, inner_list, floor_u, floor_v, &
            wall_u, wall_v, motion, motion_t0, motion_amp, motion_omega, msd_sum, msd_steps, acc_disp, &
            n_rebuilds, boundary_work, cyc_phase, cyc_mode, cyc_label, cyc_steps, cyc_relax_steps, &
            cyc_relax_max, cyc_check_steps, cyc_rest_count, cyc_rest_needed, cyc_at_rest, cyc_rest_ke, &
            cyc_rest_speed, cyc_rest_region, cyc_overlap_limit, cyc_max_overlap, cyc_last_ke, &
            cyc_last_speed, tangential_model, slot_id, sort_on, n_sorts, particle_label, &
            grow_on, grow_f0, grow_rate, grow_t0, grow_final

  type(params_t), save :: scene_params             !< the scene being simulated
  logical, save :: initialised = .false.

  ! ---- particles (index 1..n), all SI
  integer(ip), save :: n = 0
  real(dp), allocatable, save :: x(:,:)            !< (3,n) positions, wrapped into the box in periodic directions [m]
  integer(ip), allocatable, save :: images(:,:)    !< (3,n) periodic image counters: unwrapped = x + images*box
  real(dp), allocatable, save :: v(:,:)            !< (3,n) half-step velocities v(n+1/2) [m/s]
  real(dp), allocatable, save :: w(:,:)            !< (3,n) half-step angular velocities [rad/s]
  real(dp), allocatable, save :: force(:,:)        !< (3,n) contact forces at the current positions [N]
  real(dp), allocatable, save :: torque(:,:)       !< (3,n) contact torques [N m]
  real(dp), allocatable, save :: radius(:)         !< radii [m]
  real(dp), allocatable, save :: inv_mass(:)       !< 1/m [1/kg]
  real(dp), allocatable, save :: inv_inertia(:)    !< 1/I, I = 2/5 m R^2 [1/(kg m^2)]
  real(dp), allocatable, save :: mass(:)           !< [kg]
  !> the particle held in each slot (1-based index of the arrays the simulation was set up from):
  !> the identity until a sorting rebuild permutes the slots (sort_on); every array that crosses
  !> the API is mapped through it, so that the caller sees the particles in their original order
  integer(ip), allocatable, save :: slot_id(:)

  ! ---- the pour by growing radii (docs/protocol.md, "Pour"): while grow_on, every step sets
  ! radius(i) = grow_final(slot_id(i)) * min(1, grow_f0 + grow_rate*(time - grow_t0)) (tapdem_integ2);
  ! the masses are the final spheres' throughout, so the time step of Eq. 2.10 holds
  logical, save :: grow_on = .false.               !< the radii are growing
  real(dp), save :: grow_f0 = 1.0_dp               !< starting radii, a fraction of the final radii
  real(dp), save :: grow_rate = 0.0_dp             !< growth rate [final radii per second, 1/s] (0.01*growth_rate)
  real(dp), save :: grow_t0 = 0.0_dp               !< simulated time at which the growth began [s]
  real(dp), allocatable, save :: grow_final(:)     !< final radii in the original particle order [m]

  ! ---- spatial sorting (docs/performance.md, "Spatial sorting"): a layout knob, not physics
  logical, save :: sort_on = .false.               !< at each table rebuild, put the slots in cell order
  integer(i8), save :: n_sorts = 0                 !< rebuilds that changed the order of the slots (diagnostic)

  ! ---- clocks
  real(dp), save :: dt = 0.0_dp                    !< time step [s]
  real(dp), save :: time = 0.0_dp                  !< simulated time [s]
  integer(i8), save :: nstep = 0                   !< steps taken since setup

  ! ---- contact constants (docs/model.md sec. 2-4; walls D5)
  real(dp), save :: k1_pair = 0.0_dp, k1_wall = 0.0_dp !< loading stiffness [N/m]
  real(dp), save :: unload_ratio_pair = 0.0_dp, unload_ratio_wall = 0.0_dp !< 1 - k1/k2 = 1 - e^2 (constant-k2 mode)
  real(dp), save :: kt0_pair = 0.0_dp, kt0_wall = 0.0_dp !< initial tangential stiffness ratk*k1 [N/m]
  real(dp), save :: friction = 0.0_dp, wall_friction = 0.0_dp
  real(dp), save :: floor_mu = 0.0_dp !< the floor's friction: floor_friction, or wall_friction when that is -1
  real(dp), save :: tangential_exponent = 1.0_dp/3.0_dp !< tangential exponent
  real(dp), save :: slope_pair = 0.0_dp, slope_wall = 0.0_dp !< slope mode S [1/m]
  logical, save :: slope_mode = .false.
  real(dp), save :: gravity(3) = 0.0_dp
  real(dp), save :: box(3) = 0.0_dp
  logical, save :: periodic = .true.               !< lateral walls periodic (x and z)
  logical, save :: tangential_on = .true.          !< some friction coefficient > 0: tangential law + rotation
  logical, save :: shortcuts = .true.              !< false: evaluate the full model even where it is known zero
  logical, save :: msd_on = .false.
  logical, save :: fast_kernel = .true.            !< false: the reference pair loop (testing switch)
  logical, save :: fast_walls = .true.            !< false: the reference wall loop, wall_contact (testing switch)
  logical, save :: inner_list = .true.             !< fused kernel: gaps over the inner list (testing switch)

  ! ---- boundary: floor and lateral walls as rigid bodies with a prescribed displacement
  real(dp), save :: floor_u(3) = 0.0_dp            !< floor displacement from rest [m]
  real(dp), save :: floor_v(3) = 0.0_dp            !< floor mean velocity over the last step [m/s]
  real(dp), save :: wall_u(3) = 0.0_dp             !< lateral-wall displacement [m]
  real(dp), save :: wall_v(3) = 0.0_dp
  integer(ip), save :: motion = 0                  !< 0 at rest, 1 vertical half-sine, 2 horizontal half-sine
  real(dp), save :: motion_t0 = 0.0_dp, motion_amp = 0.0_dp, motion_omega = 0.0_dp

  ! ---- thesis MSD (Eq. 2.8): running sums of the per-step mean squared displacement
  real(dp), save :: msd_sum(3) = 0.0_dp            !< [m^2]
  integer(i8), save :: msd_steps = 0

  ! ---- Verlet-table bookkeeping
  real(dp), save :: acc_disp = 0.0_dp              !< accumulated max displacement since the last rebuild [m]
  integer(i8), save :: n_rebuilds = 0

  ! ---- energy bookkeeping
  real(dp), save :: boundary_work = 0.0_dp         !< work done on the spheres by the moving floor and walls [J]

  ! ---- the tap cycle in progress (tapdem_cycle): one tap or settling, driven step by step
  integer(ip), save :: cyc_phase = 0               !< 0 idle, 1 boundary moving, 2 relaxing, 3 finished
  integer(ip), save :: cyc_mode = 0                !< relaxation: 0 fixed length, 1 until rest (fixed length = bound)
  integer(ip), save :: cyc_label = 0               !< tap number (0 = settling), used in fault messages
  integer(i8), save :: cyc_steps = 0               !< steps since the cycle began
  integer(i8), save :: cyc_relax_steps = 0         !< steps since the relaxation began
  integer(i8), save :: cyc_relax_max = 0           !< relaxation length (fixed) or its upper bound (rest)
  integer(i8), save :: cyc_check_steps = 1         !< steps between the rest/fault checks
  integer(ip), save :: cyc_rest_count = 0          !< consecutive checks that found the bed at rest
  integer(ip), save :: cyc_rest_needed = 3         !< consecutive checks needed to call it at rest
  logical, save :: cyc_at_rest = .false.           !< the rest criterion ended the relaxation
  real(dp), save :: cyc_rest_ke = 0.0_dp           !< rest: KE_trans / sum(m |g| d) below this
  real(dp), save :: cyc_rest_speed = 0.0_dp        !< rest: max |v| / sqrt(|g| d_max) below this
  real(dp), save :: cyc_rest_region = 1.0_dp       !< rest: measured over the lowest fraction of the fill height
  real(dp), save :: cyc_overlap_limit = 0.2_dp     !< fault: overlap / smaller radius above this
  real(dp), save :: cyc_max_overlap = 0.0_dp       !< largest overlap / smaller radius seen at the checks
  real(dp), save :: cyc_last_ke = 0.0_dp           !< KE_trans / sum(m |g| d) at the last check
  real(dp), save :: cyc_last_speed = 0.0_dp        !< max |v| / sqrt(|g| d_max) at the last check

contains

  !> The original 0-based index of the particle in slot i, as error messages name it.
  integer(ip) function particle_label(i)
    integer(ip), intent(in) :: i
    particle_label = slot_id(i) - 1
  end function particle_label

  !> Whether the tangential law, torques and rotation are evaluated this step.
  pure logical function tangential_model()
    tangential_model = tangential_on .or. .not. shortcuts
  end function tangential_model
end module tapdem_state
