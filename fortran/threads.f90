!> The core's thread count, which every parallel loop of the core asks here: the pair kernel's
!> threaded form (tapdem_pair_kernel), the kick and drift of integ2 and the rows of a Verlet-table
!> rebuild (tapdem_neighbours). It is a run setting (`threads=`, `--threads`, default 1;
!> docs/performance.md, "Threads"), never a build one: without OpenMP in the build only 1 is
!> accepted. A loop that keeps data sized for a thread count (the pair kernel's shares) compares
!> the count it was made for with this one.
module tapdem_threads
  use tapdem_kinds, only: ip
  implicit none
  private
  public :: MAX_THREADS, omp_threads, set_threads, thread_range

  integer, parameter :: MAX_THREADS = 1024       !< the largest thread count accepted
  !> threads of the core's parallel loops; 1 runs the one-thread code, unchanged (set_threads)
  integer(ip), protected, save :: omp_threads = 1

contains

  !> The number of threads of the core's parallel loops (1 .. MAX_THREADS). Without OpenMP in the
  !> build only 1 is accepted. ok = .false.: refused, nothing changed.
  subroutine set_threads(nt, ok)
    integer(ip), intent(in) :: nt
    logical, intent(out) :: ok
    logical :: have_omp
    have_omp = .false.
    !$ have_omp = .true.
    ok = nt >= 1 .and. nt <= MAX_THREADS .and. (have_omp .or. nt == 1)
    if (ok) omp_threads = nt
  end subroutine set_threads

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
end module tapdem_threads
