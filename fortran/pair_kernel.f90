!> The pair loop over the Verlet table, written for speed (docs/performance-history.md, "The second
!> speed step" onwards).
!>
!> The laws are tapdem_contact_law's (docs/model.md sec. 2 and sec. 3.2), called lane by lane in
!> the fused rounding of that module's header; `tapdem_forces` runs the reference, a scalar loop
!> through the same laws, when it is selected, and tests/test_kernel.py checks the two against
!> each other. What the kernel adds is only how the work is arranged:
!>   - pass 1 measures the gaps and lists the contacts and the separations without a branch; it
!>     runs over an inner list (the table pairs closer than an inner skin), remade over the whole
!>     table whenever a pair outside it could have closed its gap;
!>   - pass 2 evaluates both laws over the contact list, 32 contacts at a time, with selects in
!>     place of the branches that go either way from step to step in a bed at rest, so that
!>     gfortran vectorises the lanes;
!>   - every array is an explicit-shape dummy argument, so the compiler knows they are contiguous
!>     and distinct (module allocatables are reloaded through their descriptors at every access);
!>   - with gamma = 1/3 the power is a cube root evaluated without libm (walton_stiffness_third,
!>     within 1 ulp), for all the lanes of a block between the two halves of the tangential law;
!>   - on one thread pass 2 reads the contacts' histories from a copy kept in contact order (hc of
!>     tapdem_contacts), so that it loads them contiguously instead of gathering them from the table;
!>   - on one thread the scatter keeps the sums of the row's sphere in registers while its row
!>     lasts (the same additions in the same order) and stores them once; lane copies are loops,
!>     not array sections, which gfortran turns into rep movsq (docs/performance-history.md,
!>     "The eighth step").
!> These change the last bits of a force, not the model.
!>
!> With more than one OpenMP thread (tapdem_threads; docs/performance.md, "Threads") the same two
!> passes run on contiguous shares of the inner list (cut by the threads' measured speeds:
!> cut_shares; the results do not depend on the cuts), and pass 2 writes each contact's
!> force and lever (n x S) into a slot of its own instead of adding them to the particles. A third
!> pass over the particles then sums, for each one, the slots of its contacts in the order of the
!> one-thread scatter (those where it is the second sphere, then those of its own row, each in
!> table order). No two threads write the same word, nothing is an atomic or a reduction, and
!> every sum is taken in one order that depends on neither the thread count nor the schedule.
module tapdem_pair_kernel
  use tapdem_kinds, only: dp, ip, i8
  use tapdem_threads, only: MAX_THREADS, omp_threads
  use tapdem_contacts, only: hc, order_histories, flush_histories, forget_contact_order
  use tapdem_contact_law, only: normal_force, slip_increment, tangential_axis, walton_stiffness, &
                                walton_stiffness_third, tangential_update, lever, CB_LO, CB_HI
  !$ use omp_lib, only: omp_get_thread_num, omp_get_num_threads, omp_get_wtime
  implicit none
  private
  public :: pair_forces, free_scratch, note_step_displacement, inner_pairs, inner_stats, last_team

  integer, parameter :: LB = 32          !< contacts evaluated together in pass 2

  ! ---- scratch of the pair kernel: the pairs in contact (and their rows), the pairs just separated
  integer(ip), allocatable, save :: c_pair(:), c_row(:), s_pair(:)

  ! ---- the inner list: the pairs of the Verlet table closer than the inner skin when it was
  ! made (in table order, with their rows). No pair outside it can touch while the accumulated
  ! largest displacement since then stays below half the inner skin.
  integer(ip), allocatable, save :: in_pair(:), in_row(:)
  integer(ip), save :: n_in = 0
  logical, save :: inner_valid = .false.
  integer(i8), save :: inner_table = -1       !< the table_serial of the table the list was made from
  real(dp), save :: inner_acc = 0.0_dp        !< sum of the steps' largest displacements since [m]
  integer(i8), save :: inner_made = 0         !< inner lists made (diagnostic)

  ! ---- the threaded kernel (omp_threads of tapdem_threads > 1)
  integer(ip), save :: last_team = 0             !< threads that ran the last threaded pair kernel (diagnostic)
  integer(ip), save :: made_for = 1              !< the thread count the shares and speeds below are for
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
    call free_thread_scratch()
    inner_valid = .false.
  end subroutine free_scratch

  subroutine free_thread_scratch()
    if (allocated(c_q)) deallocate(c_q, touch_q, sl_q)
    if (allocated(in_first)) deallocate(in_first, j_first, j_list)
  end subroutine free_thread_scratch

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

  !> The largest displacement of a particle or boundary in the step just taken [m].
  subroutine note_step_displacement(dmax)
    real(dp), intent(in) :: dmax
    inner_acc = inner_acc + dmax
  end subroutine note_step_displacement

  !> Length of the inner list (-1: none in use for the table table_id) and how many lists have been made.
  subroutine inner_stats(table_id, length, made)
    integer(i8), intent(in) :: table_id   !< table_serial of tapdem_neighbours
    integer(ip), intent(out) :: length
    integer(i8), intent(out) :: made
    length = merge(n_in, -1_ip, inner_valid .and. table_id == inner_table)
    made = inner_made
  end subroutine inner_stats

  !> Pair indices of the inner list (for the audit); n_out = -1 when there is none for the table table_id.
  subroutine inner_pairs(table_id, list, n_out)
    integer(i8), intent(in) :: table_id   !< table_serial of tapdem_neighbours
    integer(ip), allocatable, intent(out) :: list(:)
    integer(ip), intent(out) :: n_out
    if (.not. (inner_valid .and. table_id == inner_table)) then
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
  subroutine pair_forces(n, m, first, partner, table_id, x, v, w, rad, f, tq, hd, hs, ht, hn, hdir, &
                         box, per, k1, unl, slope_mode, slope, kt0, mu, gexp, slip_dt, tang, skin_in, masked, aw)
    integer(ip), intent(in) :: n, m
    integer(ip), intent(in) :: first(n + 1), partner(m)
    integer(i8), intent(in) :: table_id   !< table_serial of tapdem_neighbours: changes when the table does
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

    integer(ip) :: a, k, nc, ns
    real(dp) :: lx, lz
    logical :: third, threaded

    third = gexp == 1.0_dp / 3.0_dp
    call ensure_scratch(m)
    ! the inner list holds pair indices of the table it was made from, and the threaded kernel's
    ! shares and speeds are for one thread count
    if (table_id /= inner_table) inner_valid = .false.
    if (omp_threads /= made_for) then
      busy = 0.0_dp
      inner_valid = .false.
      made_for = omp_threads
    end if
    lx = merge(box(1), 0.0_dp, per); lz = merge(box(3), 0.0_dp, per)   ! periods (0: none)
    ! the threaded kernel works on the inner list; without one (a testing switch) one thread runs
    threaded = omp_threads > 1 .and. skin_in > 0.0_dp
    if (threaded) then
      call flush_histories(hd, hs, ht, hn, hdir)
      call forget_contact_order()
      call threaded_forces()
      return
    end if
    ! sleeping spheres: the table is kept current (pass 1 reads it for pairs that hc may hold)
    if (masked) call flush_histories(hd, hs, ht, hn, hdir)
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
      inner_table = table_id
      if (inner_valid) inner_made = inner_made + 1
    end if

    ! ---- geometric separation erases the history (D1)
    do k = 1, ns
      a = s_pair(k)
      hd(a) = 0.0_dp; hs(:, a) = 0.0_dp; ht(a) = 0.0_dp; hn(a) = 0.0_dp; hdir(a) = 0
    end do

    ! ---- the contacts' histories in contact order
    call order_histories(m, nc, c_pair, LB - 1, hd, hs, ht, hn, hdir, masked)

    ! ---- pass 2: the laws over the contacts, LB at a time
    do k = 1, nc, LB
      call contact_block(k, min(LB, nc - k + 1), .false.)
    end do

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
        inner_table = table_id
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
      do kq = b0, b0 + nct - 1, LB
        call contact_block(kq, min(LB, b0 + nct - kq), .true.)
      end do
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
      real(dp), dimension(LB) :: ri, rj, d1, d2, d3, delta, n1, n2, n3, fn, hdn
      real(dp), dimension(LB) :: l1, l2, l3, s1, s2, s3, smag, e1, e2, e3, tst, no, fmax, dpar
      real(dp), dimension(LB) :: q1, q2, q3, denom, base, kt, dr, fc1, fc2, fc3, ok, ds1, ds2, ds3
      ! what lives within one loop's lane only: scalars, which the compiler keeps in registers
      ! (the lane arrays above carry what a later loop or the scatter reads)
      real(dp) :: r, rinv, w1, w2, w3, odd, a1, a2, a3, t1, t2, t3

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
          hdn(l) = hd(aa(l))
          s1(l) = hs(1, aa(l)); s2(l) = hs(2, aa(l)); s3(l) = hs(3, aa(l))
          tst(l) = ht(aa(l)); no(l) = hn(aa(l)); dr(l) = real(hdir(aa(l)), dp)
        end do
      else                              ! (loops, not array sections: those become rep movsq)
        do l = 1, LB
          kk = k0 + l - 1
          hdn(l) = hc(kk, 1)
          s1(l) = hc(kk, 2); s2(l) = hc(kk, 3); s3(l) = hc(kk, 4)
          tst(l) = hc(kk, 5); no(l) = hc(kk, 6); dr(l) = hc(kk, 7)
        end do
      end if
      do l = 1, LB
        d1(l) = nearest_image(d1(l), lx); d3(l) = nearest_image(d3(l), lz)
      end do

      ! ---- the Walton-Braun normal force (hdn: delta_max, updated)
      do l = 1, LB
        r = sqrt(d1(l) * d1(l) + d2(l) * d2(l) + d3(l) * d3(l))
        rinv = 1.0_dp / r
        delta(l) = (ri(l) + rj(l)) - r
        n1(l) = d1(l) * rinv; n2(l) = d2(l) * rinv; n3(l) = d3(l) * rinv
      end do
      do l = 1, LB
        call normal_force(delta(l), k1, unl, slope_mode, slope, hdn(l), fn(l))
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

      ! ---- the slip of j's contact point relative to i's (the particles' data are read here, not
      ! staged: the compiler gathers them), then Walton's tangential law up to its stiffness
      do l = 1, LB
        w1 = rj(l) * w(1, ja(l)) + ri(l) * w(1, ia(l))
        w2 = rj(l) * w(2, ja(l)) + ri(l) * w(2, ia(l))
        w3 = rj(l) * w(3, ja(l)) + ri(l) * w(3, ia(l))
        call slip_increment(v(1, ja(l)) - v(1, ia(l)), v(2, ja(l)) - v(2, ia(l)), v(3, ja(l)) - v(3, ia(l)), &
                            w1, w2, w3, n1(l), n2(l), n3(l), slip_dt, ds1(l), ds2(l), ds3(l))
      end do
      ! (on the whole lane arrays, a loop of its own: called lane by lane in the slip's loop it took
      ! 1.43 times the instructions with gfortran 12, by the count no longer vectorised, and it
      ! rounded otherwise; 2026-12-24, docs/performance.md, "Contact law stated once")
      call tangential_axis(.true., n1, n2, n3, ds1, ds2, ds3, fn, mu, s1, s2, s3, no, tst, dr, &
                           smag, e1, e2, e3, dpar, q1, q2, q3, fmax, ok, denom, base)

      ! ---- the stiffness, for all the lanes at once
      if (third) then
        do l = 1, LB
          kt(l) = walton_stiffness_third(base(l), denom(l), kt0)
        end do
        ! bases the cube root does not cover (none seen): counted in a vectorised loop, then, if
        ! any, taken with pow
        odd = 0.0_dp
        do l = 1, LB
          odd = odd + merge(merge(1.0_dp, 0.0_dp, min(max(base(l), CB_LO), CB_HI) /= base(l)), 0.0_dp, &
                            base(l) > 0.0_dp .and. denom(l) > 0.0_dp)
        end do
        if (odd > 0.0_dp) then
          do l = 1, LB
            if (base(l) > 0.0_dp .and. denom(l) > 0.0_dp .and. (base(l) < CB_LO .or. base(l) > CB_HI)) &
              kt(l) = walton_stiffness(base(l), denom(l), kt0, gexp)
          end do
        end if
      else
        do l = 1, LB
          kt(l) = walton_stiffness(base(l), denom(l), kt0, gexp)
        end do
      end if

      ! ---- the rest of the tangential law, the force on i and the lever of the torques
      call tangential_update(.true., smag, kt, dpar, e1, e2, e3, q1, q2, q3, kt0, fmax, ok, fn, s1, s2, s3, tst, dr)
      do l = 1, LB
        fc1(l) = fc1(l) + s1(l); fc2(l) = fc2(l) + s2(l); fc3(l) = fc3(l) + s3(l)
        call lever(n1(l), n2(l), n3(l), s1(l), s2(l), s3(l), l1(l), l2(l), l3(l))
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

  end subroutine pair_forces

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

end module tapdem_pair_kernel
