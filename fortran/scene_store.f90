!> The scenes that Python holds: each parsed and validated scene is kept in a slot until Python
!> frees it, and every call of the f2py surface that acts on a scene names it by its handle, a slot
!> and a serial number. A serial is never reused, so a call with a stale handle (a freed scene, or
!> a handle from another process) is refused instead of acting on another scene.
module tapdem_scene_store
  use tapdem_kinds, only: ip
  use tapdem_errors, only: TAPDEM_OK, TAPDEM_ERR_STATE, TAPDEM_ERR_ALLOC, MSG_LEN, set_error
  use tapdem_params, only: params_t
  implicit none
  private
  public :: store_scene, fetch_scene, fetch_ignored, free_scene

  type :: slot_t
    type(params_t) :: p
    integer(ip) :: serial = 0                  !< 0: the slot is free
    character(len=MSG_LEN) :: ignored = ''     !< ignored legacy names the parsed text assigned
  end type slot_t

  type(slot_t), allocatable, save :: slots(:)
  integer(ip), save :: last_serial = 0

contains

  !> Keep scene p; returns its handle (slot, serial).
  subroutine store_scene(p, ignored, slot, serial, ierr)
    type(params_t), intent(in) :: p
    character(len=*), intent(in) :: ignored
    integer(ip), intent(out) :: slot, serial, ierr
    type(slot_t), allocatable :: grown(:)
    integer :: k, st
    ierr = TAPDEM_OK
    slot = 0; serial = 0
    if (.not. allocated(slots)) then
      allocate(slots(16), stat=st)
      if (st /= 0) then
        call set_error(ierr, TAPDEM_ERR_ALLOC, 'scene: cannot allocate the scene store'); return
      end if
    end if
    do k = 1, size(slots)
      if (slots(k)%serial == 0) then
        slot = k; exit
      end if
    end do
    if (slot == 0) then
      allocate(grown(2 * size(slots)), stat=st)
      if (st /= 0) then
        call set_error(ierr, TAPDEM_ERR_ALLOC, 'scene: cannot grow the scene store'); return
      end if
      grown(1:size(slots)) = slots
      slot = size(slots) + 1
      call move_alloc(grown, slots)
    end if
    last_serial = last_serial + 1
    serial = last_serial
    slots(slot)%p = p
    slots(slot)%serial = serial
    slots(slot)%ignored = ignored
  end subroutine store_scene

  logical function live(slot, serial)
    integer(ip), intent(in) :: slot, serial
    live = .false.
    if (.not. allocated(slots)) return
    if (slot < 1 .or. slot > size(slots)) return
    live = serial > 0 .and. slots(slot)%serial == serial
  end function live

  !> The scene of a handle; a stale handle is a state error.
  subroutine fetch_scene(slot, serial, p, ierr)
    integer(ip), intent(in) :: slot, serial
    type(params_t), intent(out) :: p
    integer(ip), intent(out) :: ierr
    ierr = TAPDEM_OK
    if (.not. live(slot, serial)) then
      call set_error(ierr, TAPDEM_ERR_STATE, 'scene: the handle names no live scene (it was freed, or made ' // &
           'in another process); parse the scene again'); return
    end if
    p = slots(slot)%p
  end subroutine fetch_scene

  subroutine fetch_ignored(slot, serial, ignored, ierr)
    integer(ip), intent(in) :: slot, serial
    character(len=*), intent(out) :: ignored
    integer(ip), intent(out) :: ierr
    type(params_t) :: p
    ignored = ''
    call fetch_scene(slot, serial, p, ierr)
    if (ierr == TAPDEM_OK) ignored = slots(slot)%ignored
  end subroutine fetch_ignored

  !> Free the slot of a handle (nothing happens for a stale one).
  subroutine free_scene(slot, serial)
    integer(ip), intent(in) :: slot, serial
    if (live(slot, serial)) slots(slot)%serial = 0
  end subroutine free_scene
end module tapdem_scene_store
