!> Chain cells, the Verlet table and the near-wall lists (thesis 2.4).
!> A pair (i<j) is in the table when its gap |x_j - x_i| - R_i - R_j is below `search`; a particle is
!> in a wall's list when its gap to that wall is below `search`. The table is rebuilt by the
!> trigger-distance rule (integ2), which keeps every force evaluation within search/2 of accumulated
!> displacement, so no contact is ever missed. Contact histories (owned by tapdem_contacts) survive
!> rebuilds: pair histories are matched by (i, j); wall histories are stored per particle. With
!> sort_on, each rebuild first puts the particles' slots in the order of their cells
!> (permute_slots), so that the partners of a sphere lie near it in memory; the old table is carried
!> into the new slots with its histories.
module tapdem_neighbours
  use tapdem_kinds, only: dp, ip, i8
  use tapdem_errors, only: TAPDEM_OK, TAPDEM_ERR_ALLOC, set_error
  use tapdem_state, only: scene_params, n, x, images, v, w, force, torque, radius, inv_mass, inv_inertia, mass, &
                          slot_id, sort_on, n_sorts, box, periodic, floor_u, wall_u, acc_disp, n_rebuilds
  use tapdem_container, only: curved_wall, curved_wall_contact
  use tapdem_threads, only: omp_threads, thread_range
  use tapdem_contacts, only: h_dmax, h_s, h_tstar, h_nold, h_dir, wh_dmax, wh_s, wh_tstar, wh_nold, wh_dir, &
                             allocate_wall_histories, free_histories, sync_histories, forget_contact_order
  !$ use omp_lib, only: omp_get_thread_num
  implicit none
  private
  public :: build_tables, free_tables, min_image, count_missed_contacts, pair_overlap
  public :: first, partner, npairs, table_serial
  public :: N_WALLS, N_BOX_WALLS, N_FLOOR_WALLS, wall_active, wall_count, wall_list
  public :: allocate_wall_history, permute_extra, slot_hook

  !> A procedure that permutes per-slot data kept outside this module (tapdem_sleep's counters and
  !> flags): slot s takes what slot order(s) held. permute_slots calls it, when set, with the
  !> particle arrays (tapdem_sleep depends on this module, so it registers itself here).
  abstract interface
    subroutine slot_hook(order)
      import :: ip
      integer(ip), intent(in) :: order(:)
    end subroutine slot_hook
  end interface
  procedure(slot_hook), pointer, save :: permute_extra => null()

  ! ---- Verlet table in compressed rows: partners of i are partner(first(i):first(i+1)-1), ascending
  ! (the pair histories of tapdem_contacts are parallel to partner)
  integer(ip), allocatable, save :: first(:), partner(:)
  integer(ip), save :: npairs = 0
  !> changes whenever the table is remade or freed, never repeats in a process: what is derived
  !> from the table (the pair kernel's inner list) compares it with the value it was made at
  integer(i8), protected, save :: table_serial = 0

  ! ---- walls: 1 floor (y), 2 x-low, 3 x-high, 4 z-low, 5 z-high; with a cylindrical container
  ! ---- 2 is the cylinder and 3..5 are inactive; 6..13 the colours of a rough floor's lattice
  ! ---- (tapdem_container; N_BOX_WALLS are the slots a checkpoint's wall arrays have always held)
  integer, parameter :: N_WALLS = 13, N_BOX_WALLS = 5, N_FLOOR_WALLS = N_WALLS - N_BOX_WALLS
  logical, save :: wall_active(N_WALLS) = .false.
  integer(ip), save :: wall_count(N_WALLS) = 0
  integer(ip), allocatable, save :: wall_list(:,:)       !< (n, N_WALLS)

contains

  !> Minimum-image separation in the periodic directions (positions are wrapped, |d| < L).
  pure subroutine min_image(d)
    real(dp), intent(inout) :: d(3)
    if (periodic) then
      if (d(1) > 0.5_dp*box(1)) then
        d(1) = d(1) - box(1)
      else if (d(1) < -0.5_dp*box(1)) then
        d(1) = d(1) + box(1)
      end if
      if (d(3) > 0.5_dp*box(3)) then
        d(3) = d(3) - box(3)
      else if (d(3) < -0.5_dp*box(3)) then
        d(3) = d(3) + box(3)
      end if
    end if
  end subroutine min_image

  !> Overlap R_i + R_j - |x_j - x_i| of a pair (minimum image) [m]; negative = gap.
  real(dp) function pair_overlap(i, j) result(delta)
    integer(ip), intent(in) :: i, j
    real(dp) :: d(3)
    d = x(:, j) - x(:, i)
    call min_image(d)
    delta = radius(i) + radius(j) - norm2(d)
  end function pair_overlap

  !> The near-wall lists, empty, and the wall histories (tapdem_contacts), zero.
  subroutine allocate_wall_history(ierr)
    integer(ip), intent(out) :: ierr
    integer :: st
    ierr = TAPDEM_OK
    if (allocated(wall_list)) deallocate(wall_list)
    allocate(wall_list(n, N_WALLS), stat=st)
    if (st /= 0) then
      call set_error(ierr, TAPDEM_ERR_ALLOC, 'cannot allocate wall contact histories'); return
    end if
    wall_list = 0                       ! the entries past wall_count go into checkpoints too
    wall_count = 0
    call allocate_wall_histories(N_WALLS, n, ierr)
  end subroutine allocate_wall_history

  !> The table, the wall lists and every contact history gone.
  subroutine free_tables()
    if (allocated(first)) deallocate(first)
    if (allocated(partner)) deallocate(partner)
    if (allocated(wall_list)) deallocate(wall_list)
    call free_histories()
    npairs = 0
    wall_count = 0
    table_serial = table_serial + 1
  end subroutine free_tables

  !> Rebuild the Verlet table and the near-wall lists from the current positions.
  subroutine build_tables(ierr)
    integer(ip), intent(out) :: ierr
    real(dp) :: cutoff, lo(3), csize(3)
    integer(ip) :: nc(3), ncell, c(3), i, k, cc, m, st, nold_pairs, nt
    integer(ip), allocatable :: cell_of(:), cstart(:), cpart(:), fill(:), new_first(:), new_partner(:)
    integer(ip), allocatable :: row_len(:), tcount(:)
    real(dp), allocatable :: n_dmax(:), n_s(:,:), n_tstar(:), n_nold(:)
    integer(ip), allocatable :: n_dir(:)
    integer(ip) :: ko, kn, ke

    ierr = TAPDEM_OK
    call sync_histories()               ! the histories are carried over (and sorted) from the table
    cutoff = 2.0_dp * maxval(radius) + scene_params%search_distance
    ! ---- cell grid: periodic directions span the box, the others the particles' extent
    do k = 1, 3
      if (periodic .and. k /= 2) then
        lo(k) = 0.0_dp
        nc(k) = max(1, int(box(k) / cutoff))
        csize(k) = box(k) / nc(k)
      else
        lo(k) = minval(x(k, :))
        nc(k) = max(1, min(int((maxval(x(k, :)) - lo(k)) / cutoff), 100000))
        csize(k) = max((maxval(x(k, :)) - lo(k)) / nc(k), cutoff)
      end if
    end do
    ncell = nc(1) * nc(2) * nc(3)
    allocate(cell_of(n), cstart(ncell + 1), cpart(n), fill(ncell), stat=st)
    if (st /= 0) then
      call set_error(ierr, TAPDEM_ERR_ALLOC, 'cannot allocate the cell grid'); return
    end if
    cstart = 0
    do i = 1, n
      do k = 1, 3
        c(k) = min(max(int((x(k, i) - lo(k)) / csize(k)), 0), nc(k) - 1)
      end do
      cell_of(i) = 1 + c(1) + nc(1) * (c(2) + nc(2) * c(3))
      cstart(cell_of(i) + 1) = cstart(cell_of(i) + 1) + 1
    end do
    cstart(1) = 1
    do cc = 1, ncell
      cstart(cc + 1) = cstart(cc + 1) + cstart(cc)
    end do
    fill = 0
    do i = 1, n
      cc = cell_of(i)
      cpart(cstart(cc) + fill(cc)) = i
      fill(cc) = fill(cc) + 1
    end do
    ! ---- spatial sorting: slot s takes the particle of slot cpart(s), the cells in row-major order
    ! (x fastest, then y, then z), each cell's particles in their old order; the grid is then that
    ! of the new slots, cell by cell in order
    if (sort_on) then
      call permute_slots(cpart, ierr)
      if (ierr /= TAPDEM_OK) return
      cell_of = cell_of(cpart)
      cpart = [(i, i = 1, n)]
    end if

    ! ---- pairs, row by row (rows ascending in i, partners sorted ascending). Each thread finds
    ! the rows of a static share into a buffer of its own; the buffers are copied into the table
    ! in thread order, so the table is the same for any thread count.
    nt = omp_threads
    allocate(new_first(n + 1), row_len(n), tcount(nt), stat=st)
    if (st /= 0) then
      call set_error(ierr, TAPDEM_ERR_ALLOC, 'cannot allocate the Verlet table'); return
    end if
    st = 0
    !$omp parallel num_threads(nt) default(shared) if(nt > 1)
    call find_rows()
    !$omp end parallel
    if (st /= 0) then
      call set_error(ierr, TAPDEM_ERR_ALLOC, 'cannot allocate the Verlet table'); return
    end if
    new_first(1) = 1
    do i = 1, n
      new_first(i + 1) = new_first(i) + row_len(i)
    end do

    ! ---- carry histories over by merging old and new rows
    allocate(n_dmax(m), n_s(3, m), n_tstar(m), n_nold(m), n_dir(m), stat=st)
    if (st /= 0) then
      call set_error(ierr, TAPDEM_ERR_ALLOC, 'cannot allocate contact histories'); return
    end if
    n_dmax = 0.0_dp; n_s = 0.0_dp; n_tstar = 0.0_dp; n_nold = 0.0_dp; n_dir = 0
    nold_pairs = npairs
    if (allocated(first) .and. nold_pairs > 0) then
      !$omp parallel do num_threads(nt) default(shared) private(i, ko, ke, kn) schedule(static) if(nt > 1)
      do i = 1, n
        ko = first(i); ke = first(i + 1) - 1
        do kn = new_first(i), new_first(i + 1) - 1
          do while (ko <= ke)
            if (partner(ko) >= new_partner(kn)) exit
            ko = ko + 1
          end do
          if (ko > ke) exit
          if (partner(ko) == new_partner(kn)) then
            n_dmax(kn) = h_dmax(ko); n_s(:, kn) = h_s(:, ko); n_tstar(kn) = h_tstar(ko)
            n_nold(kn) = h_nold(ko); n_dir(kn) = h_dir(ko)
          end if
        end do
      end do
      !$omp end parallel do
    end if
    call move_alloc(new_first, first)
    call move_alloc(new_partner, partner)
    call move_alloc(n_dmax, h_dmax); call move_alloc(n_s, h_s); call move_alloc(n_tstar, h_tstar)
    call move_alloc(n_nold, h_nold); call move_alloc(n_dir, h_dir)
    npairs = m

    ! ---- near-wall lists
    wall_count = 0
    do k = 1, N_WALLS
      if (.not. wall_active(k)) cycle
      do i = 1, n
        if (wall_gap(k, i) < scene_params%search_distance) then
          wall_count(k) = wall_count(k) + 1
          wall_list(wall_count(k), k) = i
        end if
      end do
    end do
    n_rebuilds = n_rebuilds + 1
    acc_disp = 0.0_dp
    table_serial = table_serial + 1     ! the pair indices of the kernel's inner list are the old table's,
    call forget_contact_order()         ! and those of the contact-ordered histories

  contains

    !> One thread's share of the rows (all of them on one thread): their partners, each row
    !> sorted, into a buffer; then, in thread order, into new_partner (m pairs in all).
    subroutine find_rows()
      integer(ip) :: t, lo, hi, i, j, k, a, b, cc, c(3), offs(3, 3), noff(3), ox, oy, oz, nb(3), mb, cap, s, row_start
      integer(ip), allocatable :: buf(:), tmp(:)
      real(dp) :: d(3), r2, rc
      t = 0
      !$ t = omp_get_thread_num()
      call thread_range(n, nt, t, lo, hi)
      cap = max(16 * (hi - lo + 1), 1024)
      allocate(buf(cap), stat=s)
      mb = 0
      if (s == 0) then
        do i = lo, hi
          row_start = mb + 1
          cc = cell_of(i) - 1
          c(1) = mod(cc, nc(1)); c(2) = mod(cc / nc(1), nc(2)); c(3) = cc / (nc(1) * nc(2))
          do k = 1, 3
            call neighbour_offsets(c(k), nc(k), periodic .and. k /= 2, offs(:, k), noff(k))
          end do
          do oz = 1, noff(3)
            do oy = 1, noff(2)
              do ox = 1, noff(1)
                nb = [offs(ox, 1), offs(oy, 2), offs(oz, 3)]
                cc = 1 + nb(1) + nc(1) * (nb(2) + nc(2) * nb(3))
                do a = cstart(cc), cstart(cc + 1) - 1
                  j = cpart(a)
                  if (j <= i) cycle
                  d = x(:, j) - x(:, i)
                  call min_image(d)
                  r2 = d(1)**2 + d(2)**2 + d(3)**2
                  rc = radius(i) + radius(j) + scene_params%search_distance
                  if (r2 < rc * rc) then
                    if (mb == cap) then
                      cap = 2 * cap
                      allocate(tmp(cap))
                      tmp(1:mb) = buf(1:mb)
                      call move_alloc(tmp, buf)
                    end if
                    mb = mb + 1
                    buf(mb) = j
                  end if
                end do
              end do
            end do
          end do
          ! insertion sort of the row (short)
          do a = row_start + 1, mb
            j = buf(a)
            b = a - 1
            do while (b >= row_start)
              if (buf(b) <= j) exit
              buf(b + 1) = buf(b)
              b = b - 1
            end do
            buf(b + 1) = j
          end do
          row_len(i) = mb - row_start + 1
        end do
      end if
      tcount(t + 1) = merge(mb, -1_ip, s == 0)     ! -1: this thread could not allocate
      !$omp barrier
      !$omp single
      if (any(tcount < 0)) then
        st = 1
      else
        m = sum(tcount)
        allocate(new_partner(m), stat=st)
      end if
      !$omp end single
      if (st == 0) then
        b = sum(tcount(1:t))
        new_partner(b + 1:b + mb) = buf(1:mb)
      end if
    end subroutine find_rows
  end subroutine build_tables

  !> Put the particle of slot order(s) into slot s, for every per-particle array (state, slot
  !> identities, wall histories) and the Verlet table with its pair histories, which is carried into
  !> the new slots as a table of the same pairs (rows ascending, partners ascending). A pair whose
  !> two spheres swap their order gets the opposite tangential force: s is the force on the first
  !> sphere (tapdem_contact_law); its turning point, branch and normal history are unchanged.
  !> The identity permutation changes nothing.
  subroutine permute_slots(order, ierr)
    integer(ip), intent(in) :: order(:)
    integer(ip), intent(out) :: ierr
    integer(ip), allocatable :: newslot(:), nf(:), np_(:), src(:), nfill(:)
    real(dp), allocatable :: n_dmax(:), n_s(:,:), n_tstar(:), n_nold(:)
    integer(ip), allocatable :: n_dir(:)
    integer(ip) :: i, s, k, a, b, q, key, ks, st
    ierr = TAPDEM_OK
    if (all(order == [(i, i = 1, n)])) return
    n_sorts = n_sorts + 1
    x = x(:, order); images = images(:, order); v = v(:, order); w = w(:, order)
    force = force(:, order); torque = torque(:, order); radius = radius(order)
    inv_mass = inv_mass(order); inv_inertia = inv_inertia(order); mass = mass(order)
    slot_id = slot_id(order)
    if (associated(permute_extra)) call permute_extra(order)
    if (allocated(wh_dmax)) then
      wh_dmax = wh_dmax(:, order); wh_s = wh_s(:, :, order); wh_tstar = wh_tstar(:, order)
      wh_nold = wh_nold(:, order); wh_dir = wh_dir(:, order)
    end if
    if (.not. allocated(first) .or. npairs == 0) return
    ! ---- the old table in the new slots: pair (i, j) becomes (min, max) of their new slots
    allocate(newslot(n), nf(n + 1), nfill(n), np_(npairs), src(npairs), n_dmax(npairs), n_s(3, npairs), &
             n_tstar(npairs), n_nold(npairs), n_dir(npairs), stat=st)
    if (st /= 0) then
      call set_error(ierr, TAPDEM_ERR_ALLOC, 'cannot allocate the sorted Verlet table'); return
    end if
    newslot(order) = [(s, s = 1, n)]
    nf = 0
    do i = 1, n
      do k = first(i), first(i + 1) - 1
        a = min(newslot(i), newslot(partner(k)))
        nf(a + 1) = nf(a + 1) + 1
      end do
    end do
    nf(1) = 1
    do s = 1, n
      nf(s + 1) = nf(s + 1) + nf(s)
    end do
    nfill = 0
    do i = 1, n
      do k = first(i), first(i + 1) - 1
        a = newslot(i); b = newslot(partner(k))
        q = nf(min(a, b)) + nfill(min(a, b))
        nfill(min(a, b)) = nfill(min(a, b)) + 1
        np_(q) = max(a, b)
        src(q) = merge(k, -k, a < b)        ! negative: the pair's spheres swapped their order
      end do
    end do
    ! each row sorted by partner (rows are short: insertion sort)
    do s = 1, n
      do q = nf(s) + 1, nf(s + 1) - 1
        key = np_(q); ks = src(q)
        b = q - 1
        do while (b >= nf(s))
          if (np_(b) <= key) exit
          np_(b + 1) = np_(b); src(b + 1) = src(b)
          b = b - 1
        end do
        np_(b + 1) = key; src(b + 1) = ks
      end do
    end do
    do q = 1, npairs
      k = abs(src(q))
      n_dmax(q) = h_dmax(k); n_tstar(q) = h_tstar(k); n_nold(q) = h_nold(k); n_dir(q) = h_dir(k)
      n_s(:, q) = merge(h_s(:, k), -h_s(:, k), src(q) > 0)
    end do
    call move_alloc(nf, first); call move_alloc(np_, partner)
    call move_alloc(n_dmax, h_dmax); call move_alloc(n_s, h_s); call move_alloc(n_tstar, h_tstar)
    call move_alloc(n_nold, h_nold); call move_alloc(n_dir, h_dir)
  end subroutine permute_slots

  !> Gap between sphere i and wall k (negative = overlap) [m]; a curved wall's is tapdem_container's.
  pure real(dp) function wall_gap(k, i) result(g)
    integer, intent(in) :: k
    integer(ip), intent(in) :: i
    real(dp) :: nrm(3), pt(3), vw(3)
    if (curved_wall(k)) then
      call curved_wall_contact(k, x(:, i), radius(i), g, nrm, pt, vw)
      return
    end if
    select case (k)
    case (1); g = x(2, i) - floor_u(2) - radius(i)
    case (2); g = x(1, i) - wall_u(1) - radius(i)
    case (3); g = box(1) + wall_u(1) - x(1, i) - radius(i)
    case (4); g = x(3, i) - wall_u(3) - radius(i)
    case default; g = box(3) + wall_u(3) - x(3, i) - radius(i)
    end select
  end function wall_gap

  !> The distinct neighbour cells of cell c along one axis (1, 2 or 3 of them).
  pure subroutine neighbour_offsets(c, nc, wrap, offs, noff)
    integer(ip), intent(in) :: c, nc
    logical, intent(in) :: wrap
    integer(ip), intent(out) :: offs(3), noff
    integer(ip) :: o, cand, q
    logical :: dup
    noff = 0
    do o = -1, 1
      cand = c + o
      if (wrap) then
        cand = modulo(cand, nc)
      else if (cand < 0 .or. cand >= nc) then
        cycle
      end if
      dup = .false.
      do q = 1, noff
        if (offs(q) == cand) dup = .true.
      end do
      if (.not. dup) then
        noff = noff + 1
        offs(noff) = cand
      end if
    end do
  end subroutine neighbour_offsets

  !> O(N^2) check of the tables: contacts (overlap > 0) that the Verlet table, the subset of its
  !> pairs inner (the pair kernel's inner list, when one is in use) or a wall list lacks.
  subroutine count_missed_contacts(missed, contacts, inner)
    integer(ip), intent(out) :: missed, contacts
    integer(ip), intent(in), optional :: inner(:)    !< pair indices of the table (absent: all of them)
    integer(ip) :: i, j, k, a, q
    logical, allocatable :: in_inner(:)
    real(dp) :: d(3), r2
    logical :: found
    missed = 0; contacts = 0
    allocate(in_inner(npairs))
    in_inner = .not. present(inner)
    if (present(inner)) then
      do q = 1, size(inner)
        in_inner(inner(q)) = .true.
      end do
    end if
    do i = 1, n
      do j = i + 1, n
        d = x(:, j) - x(:, i)
        call min_image(d)
        r2 = d(1)**2 + d(2)**2 + d(3)**2
        if (r2 < (radius(i) + radius(j))**2) then
          contacts = contacts + 1
          found = .false.
          do a = first(i), first(i + 1) - 1
            if (partner(a) == j) found = in_inner(a)
          end do
          if (.not. found) missed = missed + 1
        end if
      end do
      do k = 1, N_WALLS
        if (.not. wall_active(k)) cycle
        if (wall_gap(k, i) < 0.0_dp) then
          contacts = contacts + 1
          if (.not. any(wall_list(1:wall_count(k), k) == i)) missed = missed + 1
        end if
      end do
    end do
  end subroutine count_missed_contacts
end module tapdem_neighbours
