!> Microbenchmarks of one core, for the roofline of the pair kernel (docs/performance-history.md, "Where
!> the time of a contact goes"). Each line prints the median of 7 repetitions, in ns per operation:
!>   - add+mul and FMA throughput in double precision (many independent chains: throughput, not latency);
!>   - sqrt and division throughput (the kernel has five square roots and six divisions per contact);
!>   - loads from L1 (a 4 KB array summed over and over) and stores to L1;
!>   - gathered loads: x(3, j) at random j in arrays the size of the thesis bed's per-sphere data
!>     (3456 spheres: positions, velocities, spins, radii, 450 kB, in L2) and of its pair histories
!>     (21,432 table pairs x 7 values, 1.2 MB, past L2), as the kernel reads them.
!> Build and run: gfortran -O3 -march=x86-64-v3 tools/roofline.f90 -o roofline && ./roofline
program roofline
  use, intrinsic :: iso_fortran_env, only: dp => real64, i8 => int64
  implicit none
  integer, parameter :: NR = 7, LANES = 64
  real(dp) :: t(NR), acc(LANES), b, c, s
  real(dp), allocatable :: a(:), xs(:,:), hs(:,:)
  integer, allocatable :: idx(:), hidx(:)
  integer(i8) :: k, nit, c0, c1, rate
  integer :: r, l, i, n
  real(dp) :: sink

  call system_clock(count_rate=rate)
  sink = 0.0_dp
  b = 0.999999_dp; c = 1.0e-7_dp
  nit = 2000000

  ! ---- add + mul: acc = acc * b + c, written so that it is two operations (no contraction across statements)
  do r = 1, NR
    acc = [(1.0_dp + 1.0e-3_dp * l, l = 1, LANES)]
    call system_clock(c0)
    do k = 1, nit
      acc = acc * b
      acc = acc + c
    end do
    call system_clock(c1)
    t(r) = real(c1 - c0, dp) / rate
    sink = sink + sum(acc)
  end do
  call report('add or mul (each), ns per lane-op', t, 2.0_dp * LANES * nit)

  ! ---- FMA
  do r = 1, NR
    acc = [(1.0_dp + 1.0e-3_dp * l, l = 1, LANES)]
    call system_clock(c0)
    do k = 1, nit
      acc = acc * b + c
    end do
    call system_clock(c1)
    t(r) = real(c1 - c0, dp) / rate
    sink = sink + sum(acc)
  end do
  call report('FMA, ns per lane-FMA (2 flops)', t, real(LANES, dp) * nit)

  ! ---- sqrt
  do r = 1, NR
    acc = [(1.0_dp + 1.0e-3_dp * l, l = 1, LANES)]
    call system_clock(c0)
    do k = 1, nit / 8
      acc = sqrt(acc) + c
    end do
    call system_clock(c1)
    t(r) = real(c1 - c0, dp) / rate
    sink = sink + sum(acc)
  end do
  call report('sqrt (+ add), ns per lane', t, real(LANES, dp) * (nit / 8))

  ! ---- division
  do r = 1, NR
    acc = [(1.0_dp + 1.0e-3_dp * l, l = 1, LANES)]
    call system_clock(c0)
    do k = 1, nit / 8
      acc = b / acc + c
    end do
    call system_clock(c1)
    t(r) = real(c1 - c0, dp) / rate
    sink = sink + sum(acc)
  end do
  call report('division (+ add), ns per lane', t, real(LANES, dp) * (nit / 8))

  ! ---- L1 loads and stores: a 4 KB array
  n = 512
  allocate(a(n)); a = 1.0e-9_dp
  do r = 1, NR
    s = 0.0_dp
    call system_clock(c0)
    do k = 1, nit / 16
      s = s + sum(a)
    end do
    call system_clock(c1)
    t(r) = real(c1 - c0, dp) / rate
    sink = sink + s
  end do
  call report('L1 load (summed), ns per double', t, real(n, dp) * (nit / 16))
  ! ---- the pair kernel's own unit: one line of a loop over 64-lane arrays in L1, c(l) = c(l) + a(l)
  ! (two loads, one add, one store per lane; 64-lane arrays are not kept in registers)
  do r = 1, NR
    acc = 0.0_dp
    call system_clock(c0)
    do k = 1, nit / 2
      do i = 1, n, LANES
        acc = acc + a(i:i + LANES - 1)
      end do
    end do
    call system_clock(c1)
    t(r) = real(c1 - c0, dp) / rate
    sink = sink + sum(acc)
  end do
  call report('lane-array line c = c + a (2 loads, 1 add, 1 store), ns per lane', t, real(n, dp) * (nit / 2))
  do r = 1, NR
    call system_clock(c0)
    do k = 1, nit / 16
      a = real(k, dp)
      sink = sink + a(1 + mod(int(k), n))
    end do
    call system_clock(c1)
    t(r) = real(c1 - c0, dp) / rate
  end do
  call report('L1 store, ns per double', t, real(n, dp) * (nit / 16))

  ! ---- gathers: x(1:3, j) at random j, as the kernel reads a partner's data
  call gather_test(3456, 'gathered x(1:3,j), 3456 spheres (in L2), ns per sphere')
  call gather_test(21432 * 7 / 3, 'gathered h(1:3,a), 1.2 MB of pair histories, ns per pair')
  call gather_test(4 * 1000000, 'gathered x(1:3,j), 10^6 spheres x 4 arrays (96 MB), ns per sphere')

  print '(a, es10.3)', '# (checksum, ignore) ', sink

contains

  subroutine gather_test(np, label)
    integer, intent(in) :: np
    character(*), intent(in) :: label
    integer, parameter :: NG = 8192
    real(dp), allocatable :: x(:,:)
    integer :: jj(NG), q, rr
    real(dp) :: u, s1, s2, s3, tt(NR)
    integer(i8) :: kk, m0, m1, reps
    allocate(x(3, np))
    x = 1.0e-9_dp
    do q = 1, NG
      call random_number(u)
      jj(q) = 1 + int(u * (np - 1))
    end do
    reps = max(1_i8, 40000000_i8 / NG)
    do rr = 1, NR
      s1 = 0; s2 = 0; s3 = 0
      call system_clock(m0)
      do kk = 1, reps
        do q = 1, NG
          s1 = s1 + x(1, jj(q)); s2 = s2 + x(2, jj(q)); s3 = s3 + x(3, jj(q))
        end do
      end do
      call system_clock(m1)
      tt(rr) = real(m1 - m0, dp) / rate
      sink = sink + s1 + s2 + s3
    end do
    call report(label, tt, real(NG, dp) * reps)
  end subroutine gather_test

  subroutine report(label, times, ops)
    character(*), intent(in) :: label
    real(dp), intent(in) :: times(NR), ops
    real(dp) :: s(NR), tmp
    integer :: i1, j1
    s = times
    do i1 = 1, NR
      do j1 = i1 + 1, NR
        if (s(j1) < s(i1)) then
          tmp = s(i1); s(i1) = s(j1); s(j1) = tmp
        end if
      end do
    end do
    print '(a, ": ", f8.4)', label, 1.0e9_dp * s((NR + 1) / 2) / ops
  end subroutine report
end program roofline
