!> Every contact's history (docs/model.md sec. 3.3): the pair histories, parallel to the Verlet
!> table's partner array (tapdem_neighbours carries them over at a rebuild and into new slots when
!> it sorts), the wall histories per wall and sphere, and the fused pair kernel's copy of its
!> contacts' histories in contact order. The laws (tapdem_contact_law) are handed a history and
!> give it back; they never own one.
!>
!> The contact-ordered copy: on one thread the fused kernel (tapdem_pair_kernel) reads and writes
!> the histories of its contacts in hc, column by column in the order of its contact list
!> (hc_pair), and not in the table, so that it loads them contiguously instead of gathering them.
!> At the next step, if the kernel lists the same contacts, hc is used as it is; if not, it is
!> remade from the old one, a run of contacts common to both lists at a time (a contiguous copy);
!> a new contact's history comes from the table, and a pair that has left the list has separated,
!> so its history in the table is erased (order_histories). The table is then up to date for every
!> pair but those of hc; sync_histories writes hc back into it, and is called before anything else
!> reads the table (a table rebuild and sorting, checkpoints, the elastic energy, sleeping spheres,
!> the reference pair loop and the threaded kernel), and forget_contact_order after anything that
!> changes or moves the table's histories itself. With sleeping spheres on (masked), a pair of two
!> sleeping spheres leaves the list with its history kept: the kernel then writes the table as well
!> (hc stays a copy of it). The values are those the table would hold, so the forces are bit for
!> bit those of a kernel that reads the table.
module tapdem_contacts
  use tapdem_kinds, only: dp, ip
  use tapdem_errors, only: TAPDEM_OK, TAPDEM_ERR_ALLOC, set_error
  implicit none
  private
  public :: h_dmax, h_s, h_tstar, h_nold, h_dir
  public :: wh_dmax, wh_s, wh_tstar, wh_nold, wh_dir, allocate_wall_histories, free_histories
  public :: NH, hc, sync_histories, flush_histories, forget_contact_order, order_histories

  ! ---- pair histories, parallel to the Verlet table's partner array: delta_max [m], S [N], T* [N],
  ! N_old [N], the branch direction
  real(dp), allocatable, save :: h_dmax(:), h_s(:,:), h_tstar(:), h_nold(:)
  integer(ip), allocatable, save :: h_dir(:)
  ! ---- wall histories, (wall, sphere): the same five
  real(dp), allocatable, save :: wh_dmax(:,:), wh_s(:,:,:), wh_tstar(:,:), wh_nold(:,:)
  integer(ip), allocatable, save :: wh_dir(:,:)

  ! ---- the contact-ordered copy (see the header): hc(k, :) holds the history of contact hc_pair(k)
  ! of the last step's contact list (hc_n of them): d_max, S (3), T*, N_old and the branch (as a
  ! real); spare zero rows follow, for the lanes of a last block past its contacts. hc_new is the
  ! buffer the next list's copy is made in.
  integer, parameter :: NH = 7            !< columns of hc
  real(dp), allocatable, save :: hc(:,:), hc_new(:,:)
  integer(ip), allocatable, save :: hc_pair(:)
  integer(ip), save :: hc_n = 0
  logical, save :: hc_valid = .false.     !< hc holds the histories of the pairs of hc_pair
  logical, save :: hc_dirty = .false.     !< hc is newer than the table (sync_histories)

contains

  !> Wall histories for np spheres and nw walls, all zero.
  subroutine allocate_wall_histories(nw, np, ierr)
    integer, intent(in) :: nw
    integer(ip), intent(in) :: np
    integer(ip), intent(out) :: ierr
    integer :: st
    ierr = TAPDEM_OK
    if (allocated(wh_dmax)) deallocate(wh_dmax, wh_s, wh_tstar, wh_nold, wh_dir)
    allocate(wh_dmax(nw, np), wh_s(3, nw, np), wh_tstar(nw, np), wh_nold(nw, np), wh_dir(nw, np), stat=st)
    if (st /= 0) then
      call set_error(ierr, TAPDEM_ERR_ALLOC, 'cannot allocate wall contact histories'); return
    end if
    wh_dmax = 0.0_dp; wh_s = 0.0_dp; wh_tstar = 0.0_dp; wh_nold = 0.0_dp; wh_dir = 0
  end subroutine allocate_wall_histories

  !> Every history gone (with the table and the spheres), the contact-ordered copy too.
  subroutine free_histories()
    if (allocated(h_dmax)) deallocate(h_dmax, h_s, h_tstar, h_nold, h_dir)
    if (allocated(wh_dmax)) deallocate(wh_dmax, wh_s, wh_tstar, wh_nold, wh_dir)
    if (allocated(hc)) deallocate(hc, hc_new, hc_pair)
    call forget_contact_order()
  end subroutine free_histories

  !> The pair histories of the table brought up to date: the contact-ordered copy written back.
  !> Call it before reading the pair histories anywhere but in the fused kernel.
  subroutine sync_histories()
    if (allocated(h_dmax)) call flush_histories(h_dmax, h_s, h_tstar, h_nold, h_dir)
  end subroutine sync_histories

  !> sync_histories on the table's histories as the fused kernel holds them (its dummy arguments).
  subroutine flush_histories(hd, hs, ht, hn, hdir)
    real(dp), intent(inout) :: hd(:), hs(:,:), ht(:), hn(:)
    integer(ip), intent(inout) :: hdir(:)
    integer(ip) :: k, a
    if (.not. (hc_valid .and. hc_dirty)) return
    do k = 1, hc_n
      a = hc_pair(k)
      hd(a) = hc(k, 1); hs(1, a) = hc(k, 2); hs(2, a) = hc(k, 3); hs(3, a) = hc(k, 4)
      ht(a) = hc(k, 5); hn(a) = hc(k, 6); hdir(a) = nint(hc(k, 7), ip)
    end do
    hc_dirty = .false.
  end subroutine flush_histories

  !> The pair histories of the table were changed or moved outside the one-thread fused kernel
  !> (a table rebuild, the reference pair loop or the threaded kernel), after sync_histories: the
  !> contact-ordered copy is remade from the table at the next step.
  subroutine forget_contact_order()
    hc_valid = .false.; hc_dirty = .false.
  end subroutine forget_contact_order

  !> The histories of the contacts c_pair(1:nc) in contact order, in hc (see the module's header),
  !> with `spare` zero rows after them: kept as they are when the contacts are the last step's,
  !> else copied into hc_new and swapped in. A run of contacts that follow each other in both lists
  !> is one contiguous copy of the old rows; a contact that is not in the old list (new, or hc not
  !> valid) is read from the table (hd .. hdir, the fused kernel's view of it). masked (sleeping
  !> spheres): the kernel writes the table as well, so hc is not newer than it, and a pair that has
  !> left the list may be a sleeping pair, whose history is kept; otherwise such a pair has
  !> separated and its history is erased in the table, which hc stood in for.
  subroutine order_histories(m, nc, c_pair, spare, hd, hs, ht, hn, hdir, masked)
    integer(ip), intent(in) :: m, nc, c_pair(nc), spare
    real(dp), intent(inout) :: hd(m), hs(3, m), ht(m), hn(m)
    integer(ip), intent(inout) :: hdir(m)
    logical, intent(in) :: masked
    integer(ip) :: k, k1, i, i1, a, need
    integer(ip), allocatable :: tp(:)
    real(dp), allocatable :: th(:,:)
    logical :: hit
    hc_dirty = .not. masked             ! from here on, when the kernel has written its contacts
    need = nc + spare + 1
    if (.not. allocated(hc)) then
      allocate(hc(need + need / 4, NH), hc_new(need + need / 4, NH), hc_pair(need + need / 4))
      hc_valid = .false.
    else if (size(hc, 1) < need) then  ! larger buffers, the old list's rows kept
      allocate(th(need + need / 4, NH), tp(need + need / 4))
      if (hc_valid) then
        th(1:hc_n, :) = hc(1:hc_n, :); tp(1:hc_n) = hc_pair(1:hc_n)
      end if
      call move_alloc(th, hc); call move_alloc(tp, hc_pair)
      deallocate(hc_new); allocate(hc_new(size(hc, 1), NH))
    end if
    if (hc_valid .and. nc == hc_n) then
      if (all(c_pair(1:nc) == hc_pair(1:nc))) return
    end if
    if (.not. hc_valid) hc_n = 0
    i = 1; k = 1
    do while (k <= nc)
      a = c_pair(k)
      do while (i <= hc_n)
        if (hc_pair(i) >= a) exit
        if (.not. masked) call erase_pair(hc_pair(i))
        i = i + 1
      end do
      hit = .false.
      if (i <= hc_n) hit = hc_pair(i) == a
      if (hit) then
        k1 = k; i1 = i                  ! the run of contacts common to both lists from here
        do while (k1 < nc .and. i1 < hc_n)
          if (c_pair(k1 + 1) /= hc_pair(i1 + 1)) exit
          k1 = k1 + 1; i1 = i1 + 1
        end do
        hc_new(k:k1, :) = hc(i:i1, :)
        k = k1 + 1; i = i1 + 1
      else
        hc_new(k, 1) = hd(a); hc_new(k, 2:4) = hs(:, a); hc_new(k, 5) = ht(a); hc_new(k, 6) = hn(a)
        hc_new(k, 7) = real(hdir(a), dp)
        k = k + 1
      end if
    end do
    if (.not. masked) then
      do i1 = i, hc_n
        call erase_pair(hc_pair(i1))
      end do
    end if
    hc_new(nc + 1:nc + spare, :) = 0.0_dp
    call swap(hc, hc_new)
    hc_pair(1:nc) = c_pair(1:nc)
    hc_n = nc
    hc_valid = .true.
  contains
    subroutine erase_pair(b)
      integer(ip), intent(in) :: b
      hd(b) = 0.0_dp; hs(:, b) = 0.0_dp; ht(b) = 0.0_dp; hn(b) = 0.0_dp; hdir(b) = 0
    end subroutine erase_pair
    subroutine swap(p, q)
      real(dp), allocatable, intent(inout) :: p(:,:), q(:,:)
      real(dp), allocatable :: t(:,:)
      call move_alloc(p, t); call move_alloc(q, p); call move_alloc(t, q)
    end subroutine swap
  end subroutine order_histories
end module tapdem_contacts
