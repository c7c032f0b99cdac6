!> The pair loop over the Verlet table, written for speed (docs/performance-history.md, "The second
!> speed step" onwards).
!>
!> The same physics as tapdem_contact_law's normal_force and tangential_force (docs/model.md
!> sec. 2 and sec. 3.2), which remain the reference: `tapdem_forces` runs that scalar path when the reference
!> kernel is selected, and tests/test_kernel.py checks the two against each other. What differs is
!> only how the work is arranged:
!>   - pass 1 measures the gaps and lists the contacts and the separations without a branch; it
!>     runs over an inner list (the table pairs closer than an inner skin), remade over the whole
!>     table whenever a pair outside it could have closed its gap;
!>   - pass 2 evaluates both laws over the contact list, 32 contacts at a time, with selects in
!>     place of the branches that go either way from step to step in a bed at rest, so that
!>     gfortran vectorises the lanes;
!>   - every array is an explicit-shape dummy argument, so the compiler knows they are contiguous
!>     and distinct (module allocatables are reloaded through their descriptors at every access);
!>   - the magnitude-preserving projection and the force axis share one square root and one
!>     division (e_S = S_proj/|S_proj|, then S = |S| e_S); the Coulomb test compares squares;
!>   - with gamma = 1/3 the power is a cube root evaluated without libm (cbrt_array, within 1 ulp);
!>   - on one thread pass 2 reads the contacts' histories from a copy kept in contact order
!>     (hc, below), so that it loads them contiguously instead of gathering them from the table;
!>   - on one thread the scatter keeps the sums of the row's sphere in registers while its row
!>     lasts (the same additions in the same order) and stores them once; lane copies are loops,
!>     not array sections, which gfortran turns into rep movsq (docs/performance-history.md,
!>     "The eighth step").
!> These change the last bits of a force, not the model.
!>
!> The contact-ordered histories: on one thread pass 2 reads and writes the histories of the
!> contacts in hc, column by column in the order of the contact list (hc_pair), and not in the
!> table (hd, hs, ht, hn, hdir). At the next step, if pass 1 lists the same contacts, hc is used as
!> it is; if not, it is remade from the old one, a run of contacts common to both lists at a time
!> (a contiguous copy); a new contact's history comes from the table, and a pair that has left the
!> list has separated, so its history in the table is erased. The table is then up to date for
!> every pair but those of hc; flush_histories writes hc back into it, and is called before
!> anything else reads the table (a table rebuild and sorting, checkpoints, the elastic energy,
!> sleeping spheres, the reference and the threaded kernel). With sleeping spheres on (masked), a
!> pair of two sleeping spheres leaves the list with its history kept: pass 2 then writes the
!> table as well (hc stays a copy of it). The values are those the table would hold, so the
!> forces are bit for bit those of a kernel that reads the table.
!>
!> With law_precision = 'single' (a knob of the scene, off by default; docs/model.md sec. 10.2) pass 2
!> runs contact_block_single instead: the same laws with real32 lanes (eight to a vector register
!> instead of four), the overlap, the velocity difference and the sum of the tangential force
!> formed in double. The choice is made once per force evaluation, outside the block loop, so the
!> default path is the code it was.
!> It reads and writes the table's histories, as the threaded kernel does (the
!> contact-ordered copy is written back first, and remade when the default block runs again).
!>
!> With more than one OpenMP thread (set_threads; docs/performance.md, "Threads") the same two
!> passes run on contiguous shares of the inner list (cut by the threads' measured speeds:
!> cut_shares; the results do not depend on the cuts), and pass 2 writes each contact's
!> force and lever (n x S) into a slot of its own instead of adding them to the particles. A third
!> pass over the particles then sums, for each one, the slots of its contacts in the order of the
!> one-thread scatter (those where it is the second sphere, then those of its own row, each in
!> table order). No two threads write the same word, nothing is an atomic or a reduction, and
!> every sum is taken in one order that depends on neither the thread count nor the schedule.
module tapdem_pair_kernel
  use tapdem_kinds, only: dp, ip, i8
  use, intrinsic :: iso_fortran_env, only: sp => real32, i4 => int32
  !$ use omp_lib, only: omp_get_thread_num, omp_get_num_threads, omp_get_wtime
  implicit none
  private
  public :: pair_forces, cbrt_array, cbrt_single_of_double, free_scratch, invalidate_inner, note_step_displacement, &
            inner_pairs, inner_stats, set_threads, omp_threads, MAX_THREADS, thread_range, last_team, &
            invalidate_histories, flush_histories

  integer, parameter :: LB = 32          !< contacts evaluated together in pass 2
  real(dp), parameter :: CB_LO = 2.0_dp**(-126), CB_HI = 2.0_dp**127   !< the range of cbrt_array

  ! ---- scratch of the pair kernel: the pairs in contact (and their rows), the pairs just separated
  integer(ip), allocatable, save :: c_pair(:), c_row(:), s_pair(:)

  ! ---- the contact-ordered histories (see the header): hc(k, :) holds the history of contact
  ! hc_pair(k) of the last step's contact list (hc_n of them): d_max, S (3), T*, N_old and the
  ! branch (as a real); LB - 1 zero rows follow, for the lanes of a last block past its contacts.
  ! hc_new is the buffer the next list's copy is made in.
  integer, parameter :: NH = 7
  real(dp), allocatable, save :: hc(:,:), hc_new(:,:)
  integer(ip), allocatable, save :: hc_pair(:)
  integer(ip), save :: hc_n = 0
  logical, save :: hc_valid = .false.     !< hc holds the histories of the pairs of hc_pair
  logical, save :: hc_dirty = .false.     !< hc is newer than the table (flush_histories)

  ! ---- the inner list: the pairs of the Verlet table closer than the inner skin when it was
  ! made (in table order, with their rows). No pair outside it can touch while the accumulated
  ! largest displacement since then stays below half the inner skin.
  integer(ip), allocatable, save :: in_pair(:), in_row(:)
  integer(ip), save :: n_in = 0
  logical, save :: inner_valid = .false.
  real(dp), save :: inner_acc = 0.0_dp        !< sum of the steps' largest displacements since [m]
  integer(i8), save :: inner_made = 0         !< inner lists made (diagnostic)

  ! ---- threads (set_threads): the core's parallel loops use omp_threads threads; 1 runs the
  ! one-thread code, unchanged
  integer, parameter :: MAX_THREADS = 1024       !< the largest thread count accepted
  integer(ip), save :: omp_threads = 1
  integer(ip), save :: last_team = 0             !< threads that ran the last threaded pair kernel (diagnostic)
  ! scratch of the threaded kernel, per entry q of the inner list: in contact (0/1), the contact
  ! force on the first sphere and the lever n x S (sl_q(1:3, q) and sl_q(4:6, q), side by side so
  ! that the sums read one run of memory per contact); the inner list by rows (in_first) and by
  ! second sphere (j_first, j_list: inner entries in ascending order)
  integer(ip), allocatable, save :: c_q(:), touch_q(:), in_first(:), j_first(:), j_list(:)
  real(dp), allocatable, save :: sl_q(:,:)
  ! the threads' shares (cut_shares): thread t (0-based) takes the entries in_cut(t) + 1 ..
  ! in_cut(t + 1) of the inner list in pass 1 and pass 2, and the particles p_cut(t) + 1 ..
  ! p_cut(t + 1) in the sums
  integer(ip), save :: in_cut(0:MAX_THREADS) = 0, p_cut(0:MAX_THREADS) = 0
  !> the work of a contact in pass 2 against that of an inner-list entry in pass 1 (measured on the
  !> bench bed at rest: about 45 ns against 6 ns; docs/performance-history.md, "Threads: one
  !> realization on several cores (OpenMP)")
  integer, parameter :: W_CONTACT = 7
  !> the shares are cut again every RECUT_STEPS threaded steps (and whenever the inner list is made)
  integer, parameter :: RECUT_STEPS = 64
  integer, save :: since_cut = 0
  ! the threads' speeds since the last cut: busy(1, t), the seconds thread t spent in pass 1 and
  ! pass 2, on a share of weight busy(3, t) per step; busy(2, t) and busy(4, t), the same for the
  ! sums (a thread's numbers 64 bytes from the next thread's, so that they share no cache line)
  real(dp), save :: busy(8, 0:MAX_THREADS - 1) = 0.0_dp

contains

  subroutine ensure_scratch(m)
    integer(ip), intent(in) :: m
    if (allocated(c_pair)) then
      if (size(c_pair) >= m + 1) return
      deallocate(c_pair, c_row, s_pair, in_pair, in_row)
    end if
    allocate(c_pair(m + m / 4 + 1), c_row(m + m / 4 + 1), s_pair(m + m / 4 + 1))
    allocate(in_pair(m + m / 4 + 1), in_row(m + m / 4 + 1))
    inner_valid = .false.
  end subroutine ensure_scratch

  subroutine free_scratch()
    if (allocated(c_pair)) deallocate(c_pair, c_row, s_pair)
    if (allocated(in_pair)) deallocate(in_pair, in_row)
    if (allocated(hc)) deallocate(hc, hc_new, hc_pair)
    call free_thread_scratch()
    inner_valid = .false.
    hc_valid = .false.; hc_dirty = .false.
  end subroutine free_scratch

  !> The pair histories of the table were changed or moved outside the one-thread fused kernel
  !> (a table rebuild, the reference or the threaded kernel), after flush_histories: the
  !> contact-ordered copy is remade from the table at the next step.
  subroutine invalidate_histories()
    hc_valid = .false.; hc_dirty = .false.
  end subroutine invalidate_histories

  !> Bring the table's pair histories up to date: the contacts' histories of hc written back
  !> (nothing to do when the table is already current).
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

  subroutine free_thread_scratch()
    if (allocated(c_q)) deallocate(c_q, touch_q, sl_q)
    if (allocated(in_first)) deallocate(in_first, j_first, j_list)
  end subroutine free_thread_scratch

  !> The number of threads of the core's parallel loops (1 .. MAX_THREADS). Without OpenMP in the
  !> build only 1 is accepted. ok = .false.: refused, nothing changed.
  subroutine set_threads(nt, ok)
    integer(ip), intent(in) :: nt
    logical, intent(out) :: ok
    logical :: have_omp
    have_omp = .false.
    !$ have_omp = .true.
    ok = nt >= 1 .and. nt <= MAX_THREADS .and. (have_omp .or. nt == 1)
    if (.not. ok) return
    if (nt /= omp_threads) busy = 0.0_dp   ! speeds measured with another count
    omp_threads = nt
    inner_valid = .false.              ! the threaded scratch is sized for the thread count
  end subroutine set_threads

  !> The threaded kernel's view of a new inner list: its rows (in_first), its entries by second
  !> sphere in ascending order (j_first, j_list: a counting sort), the slots of the contact
  !> lists with one spare per thread (gap_pass_inner declares its lists one longer than its share,
  !> so each share's section of k + 1 slots stays clear of the next share's), each entry's contact
  !> flag touch_q from the nc contacts c_pair of the table-wide gap pass just made (ascending, as
  !> the inner list is; read before the contact slots may be made longer), and the threads' shares.
  subroutine index_inner(n, m, partner, nc)
    integer(ip), intent(in) :: n, m, partner(m), nc
    integer(ip) :: q, p, j, need, kc
    integer(ip), allocatable :: nxt(:), flag(:)
    allocate(flag(n_in))
    kc = 1
    do q = 1, n_in
      flag(q) = 0
      if (kc <= nc) then
        if (c_pair(kc) == in_pair(q)) then
          flag(q) = 1; kc = kc + 1
        end if
      end if
    end do
    need = n_in + omp_threads + 1
    if (allocated(c_q)) then
      if (size(c_q) < need) deallocate(c_q, touch_q, sl_q)
    end if
    if (.not. allocated(c_q)) then
      allocate(c_q(need + need / 4), touch_q(need + need / 4), sl_q(6, need + need / 4))
      sl_q = 0.0_dp
    end if
    if (size(c_pair) < need) then
      deallocate(c_pair, c_row, s_pair)
      allocate(c_pair(need + need / 4), c_row(need + need / 4), s_pair(need + need / 4))
    end if
    if (allocated(in_first)) then
      if (size(in_first) /= n + 1 .or. size(j_list) < n_in) deallocate(in_first, j_first, j_list)
    end if
    if (.not. allocated(in_first)) allocate(in_first(n + 1), j_first(n + 1), j_list(need + need / 4))
    in_first = 0; j_first = 0
    do q = 1, n_in
      in_first(in_row(q) + 1) = in_first(in_row(q) + 1) + 1
      j = partner(in_pair(q))
      j_first(j + 1) = j_first(j + 1) + 1
    end do
    in_first(1) = 1; j_first(1) = 1
    do p = 1, n
      in_first(p + 1) = in_first(p + 1) + in_first(p)
      j_first(p + 1) = j_first(p + 1) + j_first(p)
    end do
    allocate(nxt(n))
    nxt = j_first(1:n)                  ! the next free place of each particle's entries
    do q = 1, n_in
      j = partner(in_pair(q))
      j_list(nxt(j)) = q
      nxt(j) = nxt(j) + 1
    end do
    touch_q(1:n_in) = flag
    call cut_shares(n)
  end subroutine index_inner

  !> Cut the threads' shares so that they take the same time, not the same length. In pass 1 and
  !> pass 2 an inner-list entry weighs 1, plus W_CONTACT if it is in contact (touch_q); in the
  !> sums a particle weighs 1 plus its entries in the inner list. Each thread's part of the
  !> weight follows its speed, measured since the last cut (its share's weight over the time it
  !> took; equal parts before any is measured, and no part outside 1/2 to 3/2 of the equal one): a
  !> thread that another process slows down gets less. Each share is contiguous and in order. The
  !> forces do not depend on the cuts, only the time does: each contact is evaluated by the same
  !> lane code wherever it falls, and each particle's sum is taken in the same order by whichever
  !> thread, so a run stays bit for bit the same whatever the cuts.
  subroutine cut_shares(n)
    integer(ip), intent(in) :: n
    integer(ip) :: q, p, tcut
    real(dp) :: w, total, frac(0:MAX_THREADS)
    call speed_fractions(1, frac)
    total = 0.0_dp
    do q = 1, n_in
      total = total + (1 + W_CONTACT * touch_q(q))
    end do
    w = 0.0_dp; tcut = 1
    in_cut = n_in; in_cut(0) = 0
    do q = 1, n_in
      w = w + (1 + W_CONTACT * touch_q(q))
      call advance_cuts(q, w, total, frac, tcut, in_cut)
    end do
    call speed_fractions(2, frac)
    total = real(n, dp) + 2.0_dp * real(n_in, dp)
    w = 0.0_dp; tcut = 1
    p_cut = n; p_cut(0) = 0
    do p = 1, n
      w = w + (1 + (in_first(p + 1) - in_first(p)) + (j_first(p + 1) - j_first(p)))
      call advance_cuts(p, w, total, frac, tcut, p_cut)
    end do
    ! the new shares' weights per step, and their times from now on
    do q = 0, omp_threads - 1
      busy(1:2, q) = 0.0_dp
      busy(3, q) = 0.0_dp; busy(4, q) = 0.0_dp
      do p = in_cut(q) + 1, in_cut(q + 1)
        busy(3, q) = busy(3, q) + (1 + W_CONTACT * touch_q(p))
      end do
      busy(4, q) = real(p_cut(q + 1) - p_cut(q), dp) + real(in_first(p_cut(q + 1) + 1) - in_first(p_cut(q) + 1), dp) &
                   + real(j_first(p_cut(q + 1) + 1) - j_first(p_cut(q) + 1), dp)
    end do
    since_cut = 0
  end subroutine cut_shares

  !> frac(0: nt): the part of the weight of phase k (1: passes 1 and 2, 2: the sums) that each
  !> thread takes next, cumulated (frac(t): that of threads 0 .. t - 1), from the threads' speeds.
  subroutine speed_fractions(k, frac)
    integer, intent(in) :: k
    real(dp), intent(out) :: frac(0:MAX_THREADS)
    real(dp) :: r(0:MAX_THREADS - 1), eq
    integer(ip) :: t
    eq = 1.0_dp / omp_threads
    if (all(busy(k, 0:omp_threads - 1) > 0.0_dp .and. busy(k + 2, 0:omp_threads - 1) > 0.0_dp)) then
      r(0:omp_threads - 1) = busy(k + 2, 0:omp_threads - 1) / busy(k, 0:omp_threads - 1)
      r(0:omp_threads - 1) = r(0:omp_threads - 1) / sum(r(0:omp_threads - 1))
      r(0:omp_threads - 1) = min(max(r(0:omp_threads - 1), 0.5_dp * eq), 1.5_dp * eq)
      r(0:omp_threads - 1) = r(0:omp_threads - 1) / sum(r(0:omp_threads - 1))
    else
      r(0:omp_threads - 1) = eq
    end if
    frac(0) = 0.0_dp
    do t = 0, omp_threads - 1
      frac(t + 1) = frac(t) + r(t)
    end do
  end subroutine speed_fractions

  !> Items 1 .. i weigh w of the total: they end the shares of the threads before every cut
  !> tcut, tcut + 1, ... whose cumulated part frac of the total they reach (tcut: the next cut).
  pure subroutine advance_cuts(i, w, total, frac, tcut, cut)
    integer(ip), intent(in) :: i
    real(dp), intent(in) :: w, total, frac(0:MAX_THREADS)
    integer(ip), intent(inout) :: tcut, cut(0:MAX_THREADS)
    do while (tcut < omp_threads)
      if (w < frac(tcut) * total) exit
      cut(tcut) = i; tcut = tcut + 1
    end do
  end subroutine advance_cuts

  !> The share lo .. hi of 1 .. m that thread t (0-based) of nt takes: contiguous, in order, sizes
  !> differing by at most one (a static partition: the same for every step and every run).
  pure subroutine thread_range(m, nt, t, lo, hi)
    integer(ip), intent(in) :: m, nt, t
    integer(ip), intent(out) :: lo, hi
    integer(ip) :: base, extra
    base = m / nt; extra = mod(m, nt)
    lo = t * base + min(t, extra) + 1
    hi = lo + base - 1 + merge(1, 0, t < extra)
  end subroutine thread_range

  !> The Verlet table or the positions changed other than by a step: remake the inner list.
  subroutine invalidate_inner()
    inner_valid = .false.
  end subroutine invalidate_inner

  !> The largest displacement of a particle or boundary in the step just taken [m].
  subroutine note_step_displacement(dmax)
    real(dp), intent(in) :: dmax
    inner_acc = inner_acc + dmax
  end subroutine note_step_displacement

  !> Length of the inner list (-1: none in use) and how many lists have been made.
  subroutine inner_stats(length, made)
    integer(ip), intent(out) :: length
    integer(i8), intent(out) :: made
    length = merge(n_in, -1_ip, inner_valid)
    made = inner_made
  end subroutine inner_stats

  !> Pair indices of the inner list (for the audit); n_out = -1 when there is none.
  subroutine inner_pairs(list, n_out)
    integer(ip), allocatable, intent(out) :: list(:)
    integer(ip), intent(out) :: n_out
    if (.not. inner_valid) then
      n_out = -1; allocate(list(0)); return
    end if
    n_out = n_in
    allocate(list(n_in))
    list = in_pair(1:n_in)
  end subroutine inner_pairs

  !> Contact forces and torques of every pair in the table (f and tq are overwritten).
  !> Two passes: the first only measures gaps (over the inner list, or the whole table when that
  !> list is remade), listing the pairs in contact and those that have just separated without a
  !> branch on either; the second evaluates both laws over the contact list, with selects where a
  !> branch would go either way from step to step in a bed at rest (loading or unloading, the
  !> slip's sign, a reversal, sticking or sliding).
  subroutine pair_forces(n, m, first, partner, x, v, w, rad, f, tq, hd, hs, ht, hn, hdir, &
                         box, per, k1, unl, slope_mode, slope, kt0, mu, gexp, slip_dt, tang, skin_in, masked, aw, &
                         single)
    integer(ip), intent(in) :: n, m
    integer(ip), intent(in) :: first(n + 1), partner(m)
    real(dp), intent(in) :: x(3, n), v(3, n), w(3, n), rad(n)
    real(dp), intent(out) :: f(3, n)
    real(dp), intent(inout) :: tq(3, n)
    real(dp), intent(inout) :: hd(m), hs(3, m), ht(m), hn(m)
    integer(ip), intent(inout) :: hdir(m)
    real(dp), intent(in) :: box(3)
    logical, intent(in) :: per, slope_mode, tang
    real(dp), intent(in) :: k1, unl, slope, kt0, mu, gexp, slip_dt
    real(dp), intent(in) :: skin_in       !< inner skin [m]; 0: no inner list
    logical, intent(in) :: masked         !< sleeping spheres (tapdem_sleep): a pair of two is skipped
    integer(ip), intent(in) :: aw(n)      !< 1 awake, 0 asleep (read only when masked)
    logical, intent(in) :: single         !< the laws in single precision (contact_block_single)

    integer(ip) :: a, k, nc, ns
    real(dp) :: lx, lz
    logical :: third, threaded

    third = gexp == 1.0_dp / 3.0_dp
    call ensure_scratch(m)
    lx = merge(box(1), 0.0_dp, per); lz = merge(box(3), 0.0_dp, per)   ! periods (0: none)
    ! the threaded kernel works on the inner list; without one (a testing switch) one thread runs
    threaded = omp_threads > 1 .and. skin_in > 0.0_dp
    if (threaded) then
      call flush_histories(hd, hs, ht, hn, hdir)
      call invalidate_histories()
      call threaded_forces()
      return
    end if
    ! sleeping spheres: the table is kept current (pass 1 reads it for pairs that hc may hold);
    ! single precision: its block reads the table, as the threaded kernel does
    if (masked .or. single) call flush_histories(hd, hs, ht, hn, hdir)
    if (single) call invalidate_histories()
    f = 0.0_dp
    if (tang) tq = 0.0_dp

    ! ---- pass 1: gaps over the inner list, or over the whole table when the inner list is
    ! remade (then every pair of the table closer than the inner skin goes into it)
    if (skin_in > 0.0_dp .and. inner_valid .and. inner_acc < 0.5_dp * skin_in) then
      call gap_pass_inner(n, m, n_in, in_pair, in_row, partner, x, rad, hd, box, per, &
                          c_pair, c_row, s_pair, nc, ns, masked, aw)
    else
      call gap_pass(n, m, first, partner, x, rad, hd, box, per, max(skin_in, 0.0_dp), &
                    c_pair, c_row, s_pair, nc, ns, in_pair, in_row, n_in, masked, aw)
      inner_valid = skin_in > 0.0_dp
      inner_acc = 0.0_dp
      if (inner_valid) inner_made = inner_made + 1
    end if

    ! ---- geometric separation erases the history (D1)
    do k = 1, ns
      a = s_pair(k)
      hd(a) = 0.0_dp; hs(:, a) = 0.0_dp; ht(a) = 0.0_dp; hn(a) = 0.0_dp; hdir(a) = 0
    end do

    ! ---- the contacts' histories in contact order (the default block's)
    if (.not. single) call order_histories(m, nc, c_pair, hd, hs, ht, hn, hdir, .not. masked)

    ! ---- pass 2: the laws over the contacts, LB at a time
    if (single) then
      do k = 1, nc, LB
        call contact_block_single(k, min(LB, nc - k + 1), .false.)
      end do
    else
      do k = 1, nc, LB
        call contact_block(k, min(LB, nc - k + 1), .false.)
      end do
      hc_dirty = .not. masked
    end if

  contains

    !> pair_forces on omp_threads threads (see the module's header). The inner list is remade on
    !> one thread when needed (gap_pass over the table, separations erased); then each thread
    !> takes its share of the inner list for pass 1 and pass 2, and of the particles for the sums
    !> (cut_shares, again every RECUT_STEPS steps).
    subroutine threaded_forces()
      integer(ip) :: t, q0, q1, b0, nct, nst, kq, aq, p, e, q
      real(dp) :: s1, s2, s3, t1, t2, t3, rp
      logical :: on
      real(dp) :: tw
      if (.not. (inner_valid .and. inner_acc < 0.5_dp * skin_in)) then
        call gap_pass(n, m, first, partner, x, rad, hd, box, per, skin_in, &
                      c_pair, c_row, s_pair, nc, ns, in_pair, in_row, n_in, masked, aw)
        do k = 1, ns
          a = s_pair(k)
          hd(a) = 0.0_dp; hs(:, a) = 0.0_dp; ht(a) = 0.0_dp; hn(a) = 0.0_dp; hdir(a) = 0
        end do
        call index_inner(n, m, partner, nc)
        inner_valid = .true.
        inner_acc = 0.0_dp
        inner_made = inner_made + 1
      end if

      !$omp parallel num_threads(omp_threads) default(shared) &
      !$omp   private(t, q0, q1, b0, nct, nst, kq, aq, p, e, q, s1, s2, s3, t1, t2, t3, rp, on, tw)
      t = 0; tw = 0.0_dp
      !$ t = omp_get_thread_num()
      !$ tw = omp_get_wtime()
      !$ if (t == 0) last_team = omp_get_num_threads()
      q0 = in_cut(t) + 1; q1 = in_cut(t + 1)
      b0 = q0 + t                       ! this share's slots: b0 .. b0 + (q1 - q0) + 1, the last spare
      ! ---- pass 1 on this thread's share of the inner list: its contacts go to the slots
      ! c_pair(b0 ..), c_row, with their entries c_q, and every entry's contact flag to touch_q;
      ! its separations are erased at once (each pair is in one share only)
      call gap_pass_inner(n, m, q1 - q0 + 1, in_pair(q0:), in_row(q0:), partner, x, rad, hd, box, per, &
                          c_pair(b0:), c_row(b0:), s_pair(b0:), nct, nst, masked, aw, q0 - 1, c_q(b0:), touch_q(q0:))
      do kq = b0, b0 + nst - 1
        aq = s_pair(kq)
        hd(aq) = 0.0_dp; hs(:, aq) = 0.0_dp; ht(aq) = 0.0_dp; hn(aq) = 0.0_dp; hdir(aq) = 0
      end do
      ! ---- pass 2 on this thread's contacts: the results into their slots
      if (single) then
        do kq = b0, b0 + nct - 1, LB
          call contact_block_single(kq, min(LB, b0 + nct - kq), .true.)
        end do
      else
        do kq = b0, b0 + nct - 1, LB
          call contact_block(kq, min(LB, b0 + nct - kq), .true.)
        end do
      end if
      !$ busy(1, t) = busy(1, t) + (omp_get_wtime() - tw)
      !$omp barrier
      !$ tw = omp_get_wtime()
      ! ---- each particle's sums over its contacts' slots, in the order of the one-thread scatter.
      ! An entry not in contact adds +0 (a select, not a branch that goes either way at random):
      ! a sum that starts at +0 is left bit for bit as it is by +0, so these are the sums of the
      ! contacts alone
      q0 = p_cut(t) + 1; q1 = p_cut(t + 1)
      do p = q0, q1
        s1 = 0.0_dp; s2 = 0.0_dp; s3 = 0.0_dp; t1 = 0.0_dp; t2 = 0.0_dp; t3 = 0.0_dp
        rp = rad(p)
        do e = j_first(p), j_first(p + 1) - 1         ! p is the second sphere (rows before p)
          q = j_list(e)
          on = touch_q(q) /= 0
          s1 = s1 - merge(sl_q(1, q), 0.0_dp, on); s2 = s2 - merge(sl_q(2, q), 0.0_dp, on)
          s3 = s3 - merge(sl_q(3, q), 0.0_dp, on)
          t1 = t1 + rp * merge(sl_q(4, q), 0.0_dp, on); t2 = t2 + rp * merge(sl_q(5, q), 0.0_dp, on)
          t3 = t3 + rp * merge(sl_q(6, q), 0.0_dp, on)
        end do
        do q = in_first(p), in_first(p + 1) - 1       ! p's own row
          on = touch_q(q) /= 0
          s1 = s1 + merge(sl_q(1, q), 0.0_dp, on); s2 = s2 + merge(sl_q(2, q), 0.0_dp, on)
          s3 = s3 + merge(sl_q(3, q), 0.0_dp, on)
          t1 = t1 + rp * merge(sl_q(4, q), 0.0_dp, on); t2 = t2 + rp * merge(sl_q(5, q), 0.0_dp, on)
          t3 = t3 + rp * merge(sl_q(6, q), 0.0_dp, on)
        end do
        f(1, p) = s1; f(2, p) = s2; f(3, p) = s3
        if (tang) then
          tq(1, p) = t1; tq(2, p) = t2; tq(3, p) = t3
        end if
      end do
      !$ busy(2, t) = busy(2, t) + (omp_get_wtime() - tw)
      !$omp end parallel
      since_cut = since_cut + 1
      if (since_cut >= RECUT_STEPS) call cut_shares(n)
    end subroutine threaded_forces

    !> Contacts k0 .. k0+nl-1 of the list. The lanes are independent, so the compiler overlaps
    !> (and where it can, vectorises) their long chains of roots and divisions; lanes past nl
    !> repeat the last contact and are not written back.
    subroutine contact_block(k0, nl, slots)
      integer(ip), intent(in) :: k0, nl
      logical, intent(in) :: slots      !< threaded kernel: results into the contacts' slots (c_q)
      integer(ip) :: l, kk, i, j, a
      integer(ip) :: ia(LB), ja(LB), aa(LB)
      real(dp), dimension(LB) :: ri, rj, d1, d2, d3, delta, n1, n2, n3, fn, fu, dm
      real(dp), dimension(LB) :: l1, l2, l3, s1, s2, s3, smag, e1, e2, e3, tst, no, fmax, dpar
      real(dp), dimension(LB) :: q1, q2, q3, denom, base, kt, dr, hdn, fc1, fc2, fc3, cb, ok
      ! what lives within one loop's lane only: scalars, which the compiler keeps in registers
      ! (the lane arrays above carry what a later loop or the scatter reads)
      real(dp) :: r, rinv, k2, w1, w2, w3, c1, c2, c3, cn, ds1, ds2, ds3, ss, sn, p1, p2, p3, pp
      real(dp) :: sc, dsm2, uds, dn, spar, snew2, odd, a1, a2, a3, t1, t2, t3

      ! ---- the lanes' pairs; their data are read in the loops below (the compiler gathers them)
      do l = 1, LB
        kk = k0 + min(l, nl) - 1
        aa(l) = c_pair(kk); ia(l) = c_row(kk)
      end do
      do l = 1, LB
        ja(l) = partner(aa(l))
      end do
      do l = 1, LB
        ri(l) = rad(ia(l)); rj(l) = rad(ja(l))
        d1(l) = x(1, ja(l)) - x(1, ia(l)); d2(l) = x(2, ja(l)) - x(2, ia(l)); d3(l) = x(3, ja(l)) - x(3, ia(l))
      end do
      ! the pairs' histories: gathered from the table (threaded kernel), or read in contact order
      if (slots) then
        do l = 1, LB
          dm(l) = hd(aa(l))
          s1(l) = hs(1, aa(l)); s2(l) = hs(2, aa(l)); s3(l) = hs(3, aa(l))
          tst(l) = ht(aa(l)); no(l) = hn(aa(l)); dr(l) = real(hdir(aa(l)), dp)
        end do
      else                              ! (loops, not array sections: those become rep movsq)
        do l = 1, LB
          kk = k0 + l - 1
          dm(l) = hc(kk, 1)
          s1(l) = hc(kk, 2); s2(l) = hc(kk, 3); s3(l) = hc(kk, 4)
          tst(l) = hc(kk, 5); no(l) = hc(kk, 6); dr(l) = hc(kk, 7)
        end do
      end if
      do l = 1, LB
        d1(l) = nearest_image(d1(l), lx); d3(l) = nearest_image(d3(l), lz)
      end do

      ! ---- Walton-Braun normal force (docs/model.md sec. 2)
      do l = 1, LB
        r = sqrt(d1(l) * d1(l) + d2(l) * d2(l) + d3(l) * d3(l))
        rinv = 1.0_dp / r
        delta(l) = (ri(l) + rj(l)) - r
        n1(l) = d1(l) * rinv; n2(l) = d2(l) * rinv; n3(l) = d3(l) * rinv
      end do
      if (slope_mode) then
        do l = 1, LB
          k2 = k1 + slope * k1 * dm(l)
          fu(l) = max(0.0_dp, k2 * (delta(l) - dm(l) * (1.0_dp - k1 / k2)))
        end do
      else
        do l = 1, LB
          fu(l) = max(0.0_dp, k1 * (delta(l) - dm(l) * unl) / (1.0_dp - unl))
        end do
      end if
      do l = 1, LB
        fn(l) = merge(k1 * delta(l), fu(l), delta(l) >= dm(l))
        hdn(l) = max(delta(l), dm(l))
        fc1(l) = -fn(l) * n1(l); fc2(l) = -fn(l) * n2(l); fc3(l) = -fn(l) * n3(l)
      end do

      if (.not. tang) then
        if (slots) then
          do l = 1, nl
            kk = c_q(k0 + l - 1)
            hd(aa(l)) = hdn(l)
            sl_q(1, kk) = fc1(l); sl_q(2, kk) = fc2(l); sl_q(3, kk) = fc3(l)
          end do
          return
        end if
        do l = 1, nl
          i = ia(l); j = ja(l)
          f(1, i) = f(1, i) + fc1(l); f(2, i) = f(2, i) + fc2(l); f(3, i) = f(3, i) + fc3(l)
          f(1, j) = f(1, j) - fc1(l); f(2, j) = f(2, j) - fc2(l); f(3, j) = f(3, j) - fc3(l)
        end do
        do l = 1, LB                    ! as below: all lanes, the spare ones into the spare rows
          hc(k0 + l - 1, 1) = hdn(l)
        end do
        if (masked) then                ! the table kept current (see the module's header)
          do l = 1, nl
            hd(aa(l)) = hdn(l)
          end do
        end if
        return
      end if

      do l = 1, LB
        ! ---- slip of j's contact point relative to i's, lever arm R (D4; docs/model.md sec. 3.2 step 3)
        ! (the particles' data are read here, not staged: the compiler gathers them)
        w1 = rj(l) * w(1, ja(l)) + ri(l) * w(1, ia(l))
        w2 = rj(l) * w(2, ja(l)) + ri(l) * w(2, ia(l))
        w3 = rj(l) * w(3, ja(l)) + ri(l) * w(3, ia(l))
        c1 = (v(1, ja(l)) - v(1, ia(l))) - (w2 * n3(l) - w3 * n2(l))
        c2 = (v(2, ja(l)) - v(2, ia(l))) - (w3 * n1(l) - w1 * n3(l))
        c3 = (v(3, ja(l)) - v(3, ia(l))) - (w1 * n2(l) - w2 * n1(l))
        cn = c1 * n1(l) + c2 * n2(l) + c3 * n3(l)
        ds1 = (c1 - cn * n1(l)) * slip_dt
        ds2 = (c2 - cn * n2(l)) * slip_dt
        ds3 = (c3 - cn * n3(l)) * slip_dt
        ! ---- Walton's tangential law (steps 2-8)
        ! 2. into the tangent plane, magnitude kept: S = |S| e_S with e_S = S_proj/|S_proj|
        ss = s1(l) * s1(l) + s2(l) * s2(l) + s3(l) * s3(l)
        sn = s1(l) * n1(l) + s2(l) * n2(l) + s3(l) * n3(l)
        p1 = s1(l) - sn * n1(l); p2 = s2(l) - sn * n2(l); p3 = s3(l) - sn * n3(l)
        pp = p1 * p1 + p2 * p2 + p3 * p3
        smag(l) = merge(sqrt(ss), 0.0_dp, pp > 0.0_dp)
        sc = 1.0_dp / sqrt(merge(pp, 1.0_dp, pp > 0.0_dp))
        e1(l) = p1 * sc; e2(l) = p2 * sc; e3(l) = p3 * sc
        ! 4. T* follows N (D3)
        tst(l) = merge(tst(l) * (fn(l) / merge(no(l), 1.0_dp, no(l) > 0.0_dp)), tst(l), no(l) > 0.0_dp)
        fmax(l) = mu * fn(l)
        ! 5. no force yet: the slip sets the axis
        dsm2 = ds1 * ds1 + ds2 * ds2 + ds3 * ds3
        ! uds = 1: the axis comes from the slip; ok = 1: the contact carries a tangential force
        ! (nested selects: a vectorisable form of .and. and .or.)
        uds = merge(0.0_dp, merge(1.0_dp, 0.0_dp, dsm2 > 0.0_dp), pp > 0.0_dp)
        ok(l) = merge(merge(1.0_dp, uds, pp > 0.0_dp), 0.0_dp, fn(l) > 0.0_dp)
        sc = 1.0_dp / sqrt(merge(dsm2, 1.0_dp, uds > 0.0_dp))
        e1(l) = merge(ds1 * sc, e1(l), uds > 0.0_dp)
        e2(l) = merge(ds2 * sc, e2(l), uds > 0.0_dp)
        e3(l) = merge(ds3 * sc, e3(l), uds > 0.0_dp)
        tst(l) = merge(0.0_dp, tst(l), uds > 0.0_dp); dr(l) = merge(0.0_dp, dr(l), uds > 0.0_dp)
        dpar(l) = ds1 * e1(l) + ds2 * e2(l) + ds3 * e3(l)
        q1(l) = ds1 - dpar(l) * e1(l); q2(l) = ds2 - dpar(l) * e2(l); q3(l) = ds3 - dpar(l) * e3(l)
        ! 6. branch; a reversal sets T* = T
        dn = merge(1.0_dp, merge(-1.0_dp, dr(l), dpar(l) < 0.0_dp), dpar(l) > 0.0_dp)
        tst(l) = merge(smag(l), tst(l), dr(l) * dn < 0.0_dp)    ! dn = -dr /= 0
        dr(l) = dn
        denom(l) = fmax(l) - dn * tst(l)
        ! the base clipped to at most 1 (D3: k_t <= k_t0); below 0 is cut off by the selects below
        base(l) = min(1.0_dp - dn * (smag(l) - tst(l)) / merge(denom(l), 1.0_dp, denom(l) > 0.0_dp), 1.0_dp)
      end do

      if (third) then
        do l = 1, LB
          cb(l) = min(max(base(l), CB_LO), CB_HI)
        end do
        call cbrt_array(LB, cb, kt)
        do l = 1, LB
          kt(l) = merge(kt0 * kt(l), 0.0_dp, base(l) > 0.0_dp .and. denom(l) > 0.0_dp)
        end do
        ! bases the cube root does not cover (none seen): counted in a vectorised loop (cb /= base
        ! only outside its range), then, if any, taken with pow
        odd = 0.0_dp
        do l = 1, LB
          odd = odd + merge(merge(1.0_dp, 0.0_dp, cb(l) /= base(l)), 0.0_dp, base(l) > 0.0_dp .and. denom(l) > 0.0_dp)
        end do
        if (odd > 0.0_dp) then
          do l = 1, LB
            if (base(l) > 0.0_dp .and. denom(l) > 0.0_dp .and. (base(l) < CB_LO .or. base(l) > CB_HI)) &
              kt(l) = kt0 * base(l)**gexp
          end do
        end if
      else
        do l = 1, LB
          kt(l) = merge(kt0 * max(base(l), 0.0_dp)**gexp, 0.0_dp, denom(l) > 0.0_dp)
        end do
      end if

      do l = 1, LB
        ! 7. update; sideways with k_t0
        spar = smag(l) + kt(l) * dpar(l)
        s1(l) = spar * e1(l) + kt0 * q1(l)
        s2(l) = spar * e2(l) + kt0 * q2(l)
        s3(l) = spar * e3(l) + kt0 * q3(l)
        tst(l) = merge(-tst(l), tst(l), spar < 0.0_dp)
        dr(l) = merge(-dr(l), dr(l), spar < 0.0_dp)
        ! 8. Coulomb limit
        snew2 = s1(l) * s1(l) + s2(l) * s2(l) + s3(l) * s3(l)
        sc = merge(fmax(l) / sqrt(merge(snew2, 1.0_dp, snew2 > fmax(l) * fmax(l))), 1.0_dp, &
                   snew2 > fmax(l) * fmax(l))
        ! a force-separated contact keeps no tangential state (without an axis, ds = 0: T* and
        ! the branch are left as they were)
        sc = sc * ok(l)
        s1(l) = s1(l) * sc; s2(l) = s2(l) * sc; s3(l) = s3(l) * sc
        tst(l) = merge(tst(l), 0.0_dp, fn(l) > 0.0_dp); dr(l) = merge(dr(l), 0.0_dp, fn(l) > 0.0_dp)
        fc1(l) = fc1(l) + s1(l); fc2(l) = fc2(l) + s2(l); fc3(l) = fc3(l) + s3(l)
        ! tau_i = R_i n x S, tau_j = R_j n x S (step 9)
        l1(l) = n2(l) * s3(l) - n3(l) * s2(l)
        l2(l) = n3(l) * s1(l) - n1(l) * s3(l)
        l3(l) = n1(l) * s2(l) - n2(l) * s1(l)
      end do

      ! ---- scatter (threaded kernel: into the contacts' slots)
      if (slots) then
        do l = 1, nl
          kk = c_q(k0 + l - 1); a = aa(l)
          hd(a) = hdn(l)
          hs(1, a) = s1(l); hs(2, a) = s2(l); hs(3, a) = s3(l)
          ht(a) = tst(l); hdir(a) = nint(dr(l), ip); hn(a) = fn(l)
          sl_q(1, kk) = fc1(l); sl_q(2, kk) = fc2(l); sl_q(3, kk) = fc3(l)
          sl_q(4, kk) = l1(l); sl_q(5, kk) = l2(l); sl_q(6, kk) = l3(l)
        end do
        return
      end if
      ! the row's sphere i (contacts come row by row) sums in registers and is stored once per row,
      ! in the same order of additions; its partners j /= i are updated in memory
      i = ia(1)
      a1 = f(1, i); a2 = f(2, i); a3 = f(3, i); t1 = tq(1, i); t2 = tq(2, i); t3 = tq(3, i)
      do l = 1, nl
        if (ia(l) /= i) then
          f(1, i) = a1; f(2, i) = a2; f(3, i) = a3; tq(1, i) = t1; tq(2, i) = t2; tq(3, i) = t3
          i = ia(l)
          a1 = f(1, i); a2 = f(2, i); a3 = f(3, i); t1 = tq(1, i); t2 = tq(2, i); t3 = tq(3, i)
        end if
        j = ja(l)
        a1 = a1 + fc1(l); a2 = a2 + fc2(l); a3 = a3 + fc3(l)
        f(1, j) = f(1, j) - fc1(l); f(2, j) = f(2, j) - fc2(l); f(3, j) = f(3, j) - fc3(l)
        t1 = t1 + ri(l) * l1(l); t2 = t2 + ri(l) * l2(l); t3 = t3 + ri(l) * l3(l)
        tq(1, j) = tq(1, j) + rj(l) * l1(l); tq(2, j) = tq(2, j) + rj(l) * l2(l); tq(3, j) = tq(3, j) + rj(l) * l3(l)
      end do
      f(1, i) = a1; f(2, i) = a2; f(3, i) = a3; tq(1, i) = t1; tq(2, i) = t2; tq(3, i) = t3
      ! the histories, in contact order: all LB lanes, a loop of fixed length, which vectorises (in
      ! the last block the lanes past nl go to the spare rows past nc, which order_histories keeps
      ! and nothing reads as a history: the block's reads above take them for those lanes only)
      do l = 1, LB
        kk = k0 + l - 1
        hc(kk, 1) = hdn(l)
        hc(kk, 2) = s1(l); hc(kk, 3) = s2(l); hc(kk, 4) = s3(l)
        hc(kk, 5) = tst(l); hc(kk, 6) = fn(l); hc(kk, 7) = dr(l)
      end do
      if (masked) then                  ! and in the table, kept current (see the module's header)
        do l = 1, nl
          a = aa(l)
          hd(a) = hdn(l)
          hs(1, a) = s1(l); hs(2, a) = s2(l); hs(3, a) = s3(l)
          ht(a) = tst(l); hdir(a) = nint(dr(l), ip); hn(a) = fn(l)
        end do
      end if
    end subroutine contact_block

    !> contact_block with the law evaluated in single precision (law_precision = 'single';
    !> docs/model.md sec. 10.2): the gathered inputs are converted once, the lane arithmetic is
    !> real32, and what is carried from step to step stays double. Three quantities are formed so
    !> that single precision does not eat them: the overlap as delta = (R^2 - r^2)/(R + r), its
    !> numerator in double (delta is ~1e-5 of r); the relative velocity v_j - v_i in double; and
    !> the tangential force as S' = S + dS, with the increment dS (the turn into the tangent
    !> plane with |S| kept, k_t ds_par and k_t0 ds_perp) in single and the sum and the Coulomb
    !> scaling in double, so that the small increments of a contact at rest are not rounded away.
    subroutine contact_block_single(k0, nl, slots)
      integer(ip), intent(in) :: k0, nl
      logical, intent(in) :: slots      !< threaded kernel: results into the contacts' slots (c_q)
      integer(ip) :: l, kk, i, j, a
      integer(ip) :: ia(LB), ja(LB), aa(LB)
      real(dp), dimension(LB) :: xd1, xd2, xd3, rsd, hdn, so1, so2, so3
      real(sp), dimension(LB) :: ri, rj, r, rinv, delta, n1, n2, n3, fn, fu, dm, k2
      real(sp), dimension(LB) :: l1, l2, l3, c1, c2, c3, cn, ds1, ds2, ds3, s1, s2, s3, sn
      real(sp), dimension(LB) :: p1, p2, p3, pp, smag, e1, e2, e3, tst, no, fmax, dsm2, dpar, u, hm
      real(sp), dimension(LB) :: q1, q2, q3, denom, base, kt, spar, snew2, sc, dr, dn
      real(sp), dimension(LB) :: fc1, fc2, fc3, cb, ok, uds, keep
      real(sp) :: k1s, unls, slopes, kt0s, mus, gexps, odd
      real(dp) :: a1, a2, a3, t1, t2, t3

      k1s = real(k1, sp); unls = real(unl, sp); slopes = real(slope, sp)
      kt0s = real(kt0, sp); mus = real(mu, sp); gexps = real(gexp, sp)
      do l = 1, LB
        kk = k0 + min(l, nl) - 1
        aa(l) = c_pair(kk); ia(l) = c_row(kk)
      end do
      do l = 1, LB
        ja(l) = partner(aa(l))
      end do
      do l = 1, LB
        rsd(l) = rad(ia(l)) + rad(ja(l))
        ri(l) = real(rad(ia(l)), sp); rj(l) = real(rad(ja(l)), sp)
        xd1(l) = x(1, ja(l)) - x(1, ia(l)); xd2(l) = x(2, ja(l)) - x(2, ia(l)); xd3(l) = x(3, ja(l)) - x(3, ia(l))
        dm(l) = real(hd(aa(l)), sp)
      end do
      do l = 1, LB
        xd1(l) = nearest_image(xd1(l), lx); xd3(l) = nearest_image(xd3(l), lz)
      end do

      ! ---- Walton-Braun normal force (docs/model.md sec. 2)
      do l = 1, LB
        r(l) = real(xd1(l) * xd1(l) + xd2(l) * xd2(l) + xd3(l) * xd3(l), sp)
        delta(l) = real(rsd(l) * rsd(l) - (xd1(l) * xd1(l) + xd2(l) * xd2(l) + xd3(l) * xd3(l)), sp)
        r(l) = sqrt(r(l))
        delta(l) = delta(l) / (real(rsd(l), sp) + r(l))
        rinv(l) = 1.0_sp / r(l)
        n1(l) = real(xd1(l), sp) * rinv(l); n2(l) = real(xd2(l), sp) * rinv(l); n3(l) = real(xd3(l), sp) * rinv(l)
      end do
      if (slope_mode) then
        do l = 1, LB
          k2(l) = k1s + slopes * k1s * dm(l)
          fu(l) = max(0.0_sp, k2(l) * (delta(l) - dm(l) * (1.0_sp - k1s / k2(l))))
        end do
      else
        do l = 1, LB
          fu(l) = max(0.0_sp, k1s * (delta(l) - dm(l) * unls) / (1.0_sp - unls))
        end do
      end if
      do l = 1, LB
        fn(l) = merge(k1s * delta(l), fu(l), delta(l) >= dm(l))
        hdn(l) = real(max(delta(l), dm(l)), dp)
        fc1(l) = -fn(l) * n1(l); fc2(l) = -fn(l) * n2(l); fc3(l) = -fn(l) * n3(l)
      end do

      if (.not. tang) then
        if (slots) then
          do l = 1, nl
            kk = c_q(k0 + l - 1)
            hd(aa(l)) = hdn(l)
            sl_q(1, kk) = real(fc1(l), dp); sl_q(2, kk) = real(fc2(l), dp); sl_q(3, kk) = real(fc3(l), dp)
          end do
          return
        end if
        do l = 1, nl
          i = ia(l); j = ja(l)
          hd(aa(l)) = hdn(l)
          f(1, i) = f(1, i) + real(fc1(l), dp); f(2, i) = f(2, i) + real(fc2(l), dp)
          f(3, i) = f(3, i) + real(fc3(l), dp)
          f(1, j) = f(1, j) - real(fc1(l), dp); f(2, j) = f(2, j) - real(fc2(l), dp)
          f(3, j) = f(3, j) - real(fc3(l), dp)
        end do
        return
      end if

      do l = 1, LB
        ! ---- slip (D4; docs/model.md sec. 3.2 step 3), the velocity difference taken in double
        l1(l) = rj(l) * real(w(1, ja(l)), sp) + ri(l) * real(w(1, ia(l)), sp)
        l2(l) = rj(l) * real(w(2, ja(l)), sp) + ri(l) * real(w(2, ia(l)), sp)
        l3(l) = rj(l) * real(w(3, ja(l)), sp) + ri(l) * real(w(3, ia(l)), sp)
        c1(l) = real(v(1, ja(l)) - v(1, ia(l)), sp) - (l2(l) * n3(l) - l3(l) * n2(l))
        c2(l) = real(v(2, ja(l)) - v(2, ia(l)), sp) - (l3(l) * n1(l) - l1(l) * n3(l))
        c3(l) = real(v(3, ja(l)) - v(3, ia(l)), sp) - (l1(l) * n2(l) - l2(l) * n1(l))
        so1(l) = hs(1, aa(l)); so2(l) = hs(2, aa(l)); so3(l) = hs(3, aa(l))
        s1(l) = real(so1(l), sp); s2(l) = real(so2(l), sp); s3(l) = real(so3(l), sp)
        tst(l) = real(ht(aa(l)), sp); no(l) = real(hn(aa(l)), sp); dr(l) = real(hdir(aa(l)), sp)
        cn(l) = c1(l) * n1(l) + c2(l) * n2(l) + c3(l) * n3(l)
        ds1(l) = (c1(l) - cn(l) * n1(l)) * real(slip_dt, sp)
        ds2(l) = (c2(l) - cn(l) * n2(l)) * real(slip_dt, sp)
        ds3(l) = (c3(l) - cn(l) * n3(l)) * real(slip_dt, sp)
        ! ---- Walton's tangential law (steps 2-8)
        ! 2. into the tangent plane, magnitude kept: S -> (1 + hm) S_proj, S_proj = S - (S.n) n,
        ! hm = |S|/|S_proj| - 1 = u/(1 + sqrt(1 + u)) with u = (S.n)^2/|S_proj|^2 (small: no cancellation)
        sn(l) = s1(l) * n1(l) + s2(l) * n2(l) + s3(l) * n3(l)
        p1(l) = s1(l) - sn(l) * n1(l); p2(l) = s2(l) - sn(l) * n2(l); p3(l) = s3(l) - sn(l) * n3(l)
        pp(l) = p1(l) * p1(l) + p2(l) * p2(l) + p3(l) * p3(l)
        keep(l) = merge(1.0_sp, 0.0_sp, pp(l) > 0.0_sp)
        sc(l) = 1.0_sp / sqrt(merge(pp(l), 1.0_sp, pp(l) > 0.0_sp))
        u(l) = (sn(l) * sc(l)) * (sn(l) * sc(l))
        hm(l) = u(l) / (1.0_sp + sqrt(1.0_sp + u(l)))
        smag(l) = keep(l) * (pp(l) * sc(l)) * (1.0_sp + hm(l))
        e1(l) = p1(l) * sc(l); e2(l) = p2(l) * sc(l); e3(l) = p3(l) * sc(l)
        ! 4. T* follows N (D3)
        tst(l) = merge(tst(l) * (fn(l) / merge(no(l), 1.0_sp, no(l) > 0.0_sp)), tst(l), no(l) > 0.0_sp)
        fmax(l) = mus * fn(l)
        ! 5. no force yet: the slip sets the axis
        dsm2(l) = ds1(l) * ds1(l) + ds2(l) * ds2(l) + ds3(l) * ds3(l)
        uds(l) = merge(0.0_sp, merge(1.0_sp, 0.0_sp, dsm2(l) > 0.0_sp), pp(l) > 0.0_sp)
        ok(l) = merge(merge(1.0_sp, uds(l), pp(l) > 0.0_sp), 0.0_sp, fn(l) > 0.0_sp)
        sc(l) = 1.0_sp / sqrt(merge(dsm2(l), 1.0_sp, uds(l) > 0.0_sp))
        e1(l) = merge(ds1(l) * sc(l), e1(l), uds(l) > 0.0_sp)
        e2(l) = merge(ds2(l) * sc(l), e2(l), uds(l) > 0.0_sp)
        e3(l) = merge(ds3(l) * sc(l), e3(l), uds(l) > 0.0_sp)
        tst(l) = merge(0.0_sp, tst(l), uds(l) > 0.0_sp); dr(l) = merge(0.0_sp, dr(l), uds(l) > 0.0_sp)
        dpar(l) = ds1(l) * e1(l) + ds2(l) * e2(l) + ds3(l) * e3(l)
        q1(l) = ds1(l) - dpar(l) * e1(l); q2(l) = ds2(l) - dpar(l) * e2(l); q3(l) = ds3(l) - dpar(l) * e3(l)
        ! 6. branch; a reversal sets T* = T
        dn(l) = merge(1.0_sp, merge(-1.0_sp, dr(l), dpar(l) < 0.0_sp), dpar(l) > 0.0_sp)
        tst(l) = merge(smag(l), tst(l), dr(l) * dn(l) < 0.0_sp)
        dr(l) = dn(l)
        denom(l) = fmax(l) - dn(l) * tst(l)
        base(l) = min(1.0_sp - dn(l) * (smag(l) - tst(l)) / merge(denom(l), 1.0_sp, denom(l) > 0.0_sp), 1.0_sp)
      end do

      if (third) then
        do l = 1, LB
          cb(l) = max(base(l), tiny(1.0_sp))
        end do
        call cbrt_array_single(LB, cb, kt)
        do l = 1, LB
          kt(l) = merge(kt0s * kt(l), 0.0_sp, base(l) > 0.0_sp .and. denom(l) > 0.0_sp)
        end do
        ! bases below the cube root's range (none seen): counted in a vectorised loop, then taken
        odd = 0.0_sp
        do l = 1, LB
          odd = odd + merge(merge(1.0_sp, 0.0_sp, base(l) < tiny(1.0_sp)), 0.0_sp, base(l) > 0.0_sp .and. denom(l) > 0.0_sp)
        end do
        if (odd > 0.0_sp) then
          do l = 1, LB
            if (base(l) > 0.0_sp .and. denom(l) > 0.0_sp .and. base(l) < tiny(1.0_sp)) &
              kt(l) = kt0s * base(l)**gexps
          end do
        end if
      else
        do l = 1, LB
          kt(l) = merge(kt0s * max(base(l), 0.0_sp)**gexps, 0.0_sp, denom(l) > 0.0_sp)
        end do
      end if

      do l = 1, LB
        ! 7. update: S' = S + dS, dS = hm S_proj - (S.n) n + k_t ds_par e + k_t0 ds_perp, summed
        ! in double (keep = 0: no force yet, S' = dS without the turn)
        spar(l) = smag(l) + kt(l) * dpar(l)
        s1(l) = keep(l) * (hm(l) * p1(l) - sn(l) * n1(l)) + kt(l) * dpar(l) * e1(l) + kt0s * q1(l)
        s2(l) = keep(l) * (hm(l) * p2(l) - sn(l) * n2(l)) + kt(l) * dpar(l) * e2(l) + kt0s * q2(l)
        s3(l) = keep(l) * (hm(l) * p3(l) - sn(l) * n3(l)) + kt(l) * dpar(l) * e3(l) + kt0s * q3(l)
        so1(l) = real(keep(l), dp) * so1(l) + real(s1(l), dp)
        so2(l) = real(keep(l), dp) * so2(l) + real(s2(l), dp)
        so3(l) = real(keep(l), dp) * so3(l) + real(s3(l), dp)
        tst(l) = merge(-tst(l), tst(l), spar(l) < 0.0_sp)
        dr(l) = merge(-dr(l), dr(l), spar(l) < 0.0_sp)
        ! 8. Coulomb limit (the scaling applied in double)
        s1(l) = real(so1(l), sp); s2(l) = real(so2(l), sp); s3(l) = real(so3(l), sp)
        snew2(l) = s1(l) * s1(l) + s2(l) * s2(l) + s3(l) * s3(l)
        sc(l) = merge(fmax(l) / sqrt(merge(snew2(l), 1.0_sp, snew2(l) > fmax(l) * fmax(l))), 1.0_sp, &
                      snew2(l) > fmax(l) * fmax(l))
        sc(l) = sc(l) * ok(l)
        so1(l) = so1(l) * real(sc(l), dp); so2(l) = so2(l) * real(sc(l), dp); so3(l) = so3(l) * real(sc(l), dp)
        s1(l) = s1(l) * sc(l); s2(l) = s2(l) * sc(l); s3(l) = s3(l) * sc(l)
        tst(l) = merge(tst(l), 0.0_sp, fn(l) > 0.0_sp); dr(l) = merge(dr(l), 0.0_sp, fn(l) > 0.0_sp)
        fc1(l) = fc1(l) + s1(l); fc2(l) = fc2(l) + s2(l); fc3(l) = fc3(l) + s3(l)
        ! tau_i = R_i n x S, tau_j = R_j n x S (step 9)
        l1(l) = n2(l) * s3(l) - n3(l) * s2(l)
        l2(l) = n3(l) * s1(l) - n1(l) * s3(l)
        l3(l) = n1(l) * s2(l) - n2(l) * s1(l)
      end do

      ! ---- scatter (threaded kernel: into the contacts' slots)
      if (slots) then
        do l = 1, nl
          kk = c_q(k0 + l - 1); a = aa(l)
          hd(a) = hdn(l)
          hs(1, a) = so1(l); hs(2, a) = so2(l); hs(3, a) = so3(l)
          ht(a) = real(tst(l), dp); hdir(a) = nint(dr(l), ip); hn(a) = real(fn(l), dp)
          sl_q(1, kk) = real(fc1(l), dp); sl_q(2, kk) = real(fc2(l), dp); sl_q(3, kk) = real(fc3(l), dp)
          sl_q(4, kk) = real(l1(l), dp); sl_q(5, kk) = real(l2(l), dp); sl_q(6, kk) = real(l3(l), dp)
        end do
        return
      end if
      ! the row's sphere i summed in registers, stored once per row (as in contact_block)
      i = ia(1)
      a1 = f(1, i); a2 = f(2, i); a3 = f(3, i); t1 = tq(1, i); t2 = tq(2, i); t3 = tq(3, i)
      do l = 1, nl
        if (ia(l) /= i) then
          f(1, i) = a1; f(2, i) = a2; f(3, i) = a3; tq(1, i) = t1; tq(2, i) = t2; tq(3, i) = t3
          i = ia(l)
          a1 = f(1, i); a2 = f(2, i); a3 = f(3, i); t1 = tq(1, i); t2 = tq(2, i); t3 = tq(3, i)
        end if
        j = ja(l); a = aa(l)
        hd(a) = hdn(l)
        hs(1, a) = so1(l); hs(2, a) = so2(l); hs(3, a) = so3(l)
        ht(a) = real(tst(l), dp); hdir(a) = nint(dr(l), ip); hn(a) = real(fn(l), dp)
        a1 = a1 + real(fc1(l), dp); a2 = a2 + real(fc2(l), dp); a3 = a3 + real(fc3(l), dp)
        f(1, j) = f(1, j) - real(fc1(l), dp); f(2, j) = f(2, j) - real(fc2(l), dp); f(3, j) = f(3, j) - real(fc3(l), dp)
        ! the lever's radius in double, as the threaded sums take it
        t1 = t1 + rad(i) * real(l1(l), dp); t2 = t2 + rad(i) * real(l2(l), dp)
        t3 = t3 + rad(i) * real(l3(l), dp)
        tq(1, j) = tq(1, j) + rad(j) * real(l1(l), dp); tq(2, j) = tq(2, j) + rad(j) * real(l2(l), dp)
        tq(3, j) = tq(3, j) + rad(j) * real(l3(l), dp)
      end do
      f(1, i) = a1; f(2, i) = a2; f(3, i) = a3; tq(1, i) = t1; tq(2, i) = t2; tq(3, i) = t3
    end subroutine contact_block_single
  end subroutine pair_forces

  !> The histories of the contacts c_pair(1:nc) in contact order, in hc (see the module's header):
  !> kept as they are when the contacts are the last step's, else copied into hc_new and swapped
  !> in. A run of contacts that follow each other in both lists is one contiguous copy of the old
  !> rows; a contact that is not in the old list (new, or hc not valid) is read from the table.
  !> erase: a pair of the old list that is not in the new one has separated (no sleeping spheres),
  !> and its history is erased in the table, which hc stood in for.
  subroutine order_histories(m, nc, c_pair, hd, hs, ht, hn, hdir, erase)
    integer(ip), intent(in) :: m, nc, c_pair(nc)
    real(dp), intent(inout) :: hd(m), hs(3, m), ht(m), hn(m)
    integer(ip), intent(inout) :: hdir(m)
    logical, intent(in) :: erase
    integer(ip) :: k, k1, i, i1, a, need
    integer(ip), allocatable :: tp(:)
    real(dp), allocatable :: th(:,:)
    logical :: hit
    need = nc + LB
    if (.not. allocated(hc)) then
      allocate(hc(need + need / 4, NH), hc_new(need + need / 4, NH), hc_pair(need + need / 4))
      hc_valid = .false.; hc_dirty = .false.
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
        if (erase) call erase_pair(hc_pair(i))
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
    if (erase) then
      do i1 = i, hc_n
        call erase_pair(hc_pair(i1))
      end do
    end if
    hc_new(nc + 1:nc + LB - 1, :) = 0.0_dp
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

  !> Pass 1 of pair_forces over the whole table: the pairs in contact (c_pair, with their rows
  !> c_row; nc of them), those that have just separated with a history to erase (s_pair, ns of
  !> them), and the inner list (in_pair, in_row; ni of them: gap below skin_in). The lists are
  !> written without a branch: each pair is stored in the next free slot, which advances only if
  !> the pair belongs there. masked: a pair of two sleeping spheres (aw = 0 for both) is not listed
  !> as a contact, and, touching still, not as separated either: its history is kept.
  subroutine gap_pass(n, m, first, partner, x, rad, hd, box, per, skin_in, c_pair, c_row, s_pair, nc, ns, &
                      in_pair, in_row, ni, masked, aw)
    integer(ip), intent(in) :: n, m
    integer(ip), intent(in) :: first(n + 1), partner(m)
    real(dp), intent(in) :: x(3, n), rad(n), hd(m), box(3), skin_in
    logical, intent(in) :: per
    integer(ip), intent(inout) :: c_pair(m + 1), c_row(m + 1), s_pair(m + 1), in_pair(m + 1), in_row(m + 1)
    integer(ip), intent(out) :: nc, ns, ni
    logical, intent(in) :: masked
    integer(ip), intent(in) :: aw(n)
    integer(ip) :: i, j, a
    real(dp) :: xi1, xi2, xi3, ri, d1, d2, d3, r2, rs, ro, lx, lz
    logical :: touch
    lx = merge(box(1), 0.0_dp, per); lz = merge(box(3), 0.0_dp, per)   ! periods (0: none)
    nc = 0; ns = 0; ni = 0
    do i = 1, n
      xi1 = x(1, i); xi2 = x(2, i); xi3 = x(3, i)
      ri = rad(i)
      do a = first(i), first(i + 1) - 1
        j = partner(a)
        d1 = x(1, j) - xi1; d2 = x(2, j) - xi2; d3 = x(3, j) - xi3
        d1 = nearest_image(d1, lx); d3 = nearest_image(d3, lz)
        r2 = d1 * d1 + d2 * d2 + d3 * d3
        rs = ri + rad(j)
        ro = rs + skin_in
        touch = r2 < rs * rs
        c_pair(nc + 1) = a; c_row(nc + 1) = i
        if (masked) then
          nc = nc + merge(1, 0, touch) * max(aw(i), aw(j))
        else
          nc = nc + merge(1, 0, touch)
        end if
        s_pair(ns + 1) = a
        ns = ns + merge(1, 0, hd(a) /= 0.0_dp) * merge(0, 1, touch)
        in_pair(ni + 1) = a; in_row(ni + 1) = i
        ni = ni + merge(1, 0, r2 < ro * ro)
      end do
    end do
  end subroutine gap_pass

  !> Pass 1 of pair_forces over the inner list only (see gap_pass), in chunks: a loop that
  !> vectorises marks the chunk's contacts and separations, then a short loop lists them.
  !> masked: as in gap_pass, the contact flag becomes touch * max(aw_i, aw_j).
  !> The threaded kernel also passes ent and touch: each contact's entry in the whole inner list
  !> (its place in this share plus q_off) is listed in ent, beside c_pair, and every entry's
  !> contact flag (1 or 0) goes to touch.
  subroutine gap_pass_inner(n, m, ni, in_pair, in_row, partner, x, rad, hd, box, per, c_pair, c_row, s_pair, nc, ns, &
                            masked, aw, q_off, ent, touch)
    integer(ip), intent(in) :: n, m, ni
    integer(ip), intent(in) :: in_pair(ni), in_row(ni), partner(m)
    real(dp), intent(in) :: x(3, n), rad(n), hd(m), box(3)
    logical, intent(in) :: per
    integer(ip), intent(inout) :: c_pair(ni + 1), c_row(ni + 1), s_pair(ni + 1)
    integer(ip), intent(out) :: nc, ns
    logical, intent(in) :: masked
    integer(ip), intent(in) :: aw(n)
    integer(ip), intent(in), optional :: q_off
    integer(ip), intent(inout), optional :: ent(ni + 1), touch(ni)
    integer, parameter :: CH = 256
    integer(ip) :: q0, q, l, nq
    integer(ip) :: tf(CH), sf(CH), jq(CH), iq(CH)
    real(dp) :: tr(CH)
    real(dp) :: d1, d2, d3, r2, rs, lx, lz
    lx = merge(box(1), 0.0_dp, per); lz = merge(box(3), 0.0_dp, per)   ! periods (0: none)
    nc = 0; ns = 0
    do q0 = 1, ni, CH
      nq = min(CH, ni - q0 + 1)
      do l = 1, nq
        jq(l) = partner(in_pair(q0 + l - 1))
      end do
      do l = 1, nq
        iq(l) = in_row(q0 + l - 1)
      end do
      do l = 1, nq
        d1 = x(1, jq(l)) - x(1, iq(l)); d2 = x(2, jq(l)) - x(2, iq(l)); d3 = x(3, jq(l)) - x(3, iq(l))
        d1 = nearest_image(d1, lx); d3 = nearest_image(d3, lz)
        r2 = d1 * d1 + d2 * d2 + d3 * d3
        rs = rad(iq(l)) + rad(jq(l))
        tr(l) = merge(1.0_dp, 0.0_dp, r2 < rs * rs)
      end do
      do l = 1, nq
        tf(l) = int(tr(l), ip)
        sf(l) = merge(1, 0, hd(in_pair(q0 + l - 1)) /= 0.0_dp) * (1 - tf(l))
      end do
      if (masked) then                  ! after sf: a sleeping pair still touches, nothing to erase
        do l = 1, nq
          tf(l) = tf(l) * max(aw(iq(l)), aw(jq(l)))
        end do
      end if
      if (present(ent)) then            ! the threaded kernel's
        do l = 1, nq
          q = q0 + l - 1
          c_pair(nc + 1) = in_pair(q); c_row(nc + 1) = in_row(q); ent(nc + 1) = q + q_off
          touch(q) = tf(l)
          nc = nc + tf(l)
          s_pair(ns + 1) = in_pair(q)
          ns = ns + sf(l)
        end do
        cycle
      end if
      do l = 1, nq
        q = q0 + l - 1
        c_pair(nc + 1) = in_pair(q); c_row(nc + 1) = in_row(q)
        nc = nc + tf(l)
        s_pair(ns + 1) = in_pair(q)
        ns = ns + sf(l)
      end do
    end do
  end subroutine gap_pass_inner

  !> The separation d along a periodic direction of period l, brought to the nearest image
  !> (|d| < l: positions are wrapped into the box); l = 0 leaves d as it is. Written with selects,
  !> so that the loops calling it vectorise.
  elemental real(dp) function nearest_image(d, l)
    real(dp), intent(in) :: d, l
    nearest_image = d - merge(l, 0.0_dp, d > 0.5_dp * l) + merge(l, 0.0_dp, d < -0.5_dp * l)
  end function nearest_image

  !> cs = xs**(1/3) for xs in [2**-126, 2**127] (where a single-precision first guess exists),
  !> without a libm call and without a branch, so that the loop vectorises: a bit-level first
  !> guess of x**(-1/3) in single precision, two Newton steps with their second-order term for the
  !> inverse cube root (no division), and one Newton step on the cube root itself. Within 1 ulp of
  !> the correctly rounded value (tests/test_kernel.py checks it against libm's pow). Outside that
  !> range the caller uses pow.
  pure subroutine cbrt_array(m, xs, cs)
    integer(ip), intent(in) :: m
    real(dp), intent(in) :: xs(m)
    real(dp), intent(out) :: cs(m)
    ! bits(x**(-1/3)) ~ (4/3) bits(1) - bits(x)/3, the constant tuned over the mantissa: within
    ! 3.4 % of x**(-1/3); each step below cubes the error (2.0e-4, then 3.6e-11); the last step
    ! on the cube root brings it to rounding.
    integer(i4), parameter :: MAGIC = 1419915818_i4     ! z'54A2322A'
    integer(ip) :: l
    integer(i4) :: b
    real(dp) :: x, r, h, c
    do l = 1, m
      x = xs(l)
      b = transfer(real(x, sp), b)
      b = MAGIC - b / 3_i4
      r = real(transfer(b, 1.0_sp), dp)
      h = 1.0_dp - x * (r * r * r)
      r = r + r * h * (1.0_dp / 3.0_dp + h * (2.0_dp / 9.0_dp))
      h = 1.0_dp - x * (r * r * r)
      r = r + r * h * (1.0_dp / 3.0_dp + h * (2.0_dp / 9.0_dp))
      c = x * (r * r)
      cs(l) = c - (c * c * c - x) * (r * r) * (1.0_dp / 3.0_dp)
    end do
  end subroutine cbrt_array

  !> cs = xs**(1/3) in single precision for xs in [2**-126, 2**127] (law_precision = 'single'):
  !> cbrt_array's first guess and two Newton steps for the inverse cube root (3.4 %, 2.0e-4, then
  !> single precision's rounding), then one step on the cube root itself. Within 2 ulp of single
  !> precision (tests/test_kernel.py checks it against libm's pow).
  pure subroutine cbrt_array_single(m, xs, cs)
    integer(ip), intent(in) :: m
    real(sp), intent(in) :: xs(m)
    real(sp), intent(out) :: cs(m)
    integer(i4), parameter :: MAGIC = 1419915818_i4     ! z'54A2322A', as in cbrt_array
    integer(ip) :: l
    integer(i4) :: b
    real(sp) :: x, r, h, c
    do l = 1, m
      x = xs(l)
      b = transfer(x, b)
      b = MAGIC - b / 3_i4
      r = transfer(b, 1.0_sp)
      h = 1.0_sp - x * (r * r * r)
      r = r + r * h * (1.0_sp / 3.0_sp + h * (2.0_sp / 9.0_sp))
      h = 1.0_sp - x * (r * r * r)
      r = r + r * h * (1.0_sp / 3.0_sp + h * (2.0_sp / 9.0_sp))
      c = x * (r * r)
      cs(l) = c - (c * c * c - x) * (r * r) * (1.0_sp / 3.0_sp)
    end do
  end subroutine cbrt_array_single

  !> cbrt_array_single of xs rounded to single precision, widened to double (for its test).
  subroutine cbrt_single_of_double(m, xs, cs)
    integer(ip), intent(in) :: m
    real(dp), intent(in) :: xs(m)
    real(dp), intent(out) :: cs(m)
    real(sp) :: c(m)
    call cbrt_array_single(m, real(xs, sp), c)
    cs = real(c, dp)
  end subroutine cbrt_single_of_double

end module tapdem_pair_kernel
