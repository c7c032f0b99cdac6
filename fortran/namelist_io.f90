!> The legacy input reader: two free-text title lines, then `&var name = value /comment` records
!> (thesis Appendix B). Every variable of the thesis file is known; the ones tapdem does not use
!> are accepted and reported as ignored. tapdem's own additions (walls, tapdir, gamma, ...) use the
!> same record syntax. Errors name the line and the variable; nothing here stops the process.
!> The known names, their kinds and roles, the legacy variables of the namelist group with their
!> defaults and the direct copies into params_t come from the table of scene parameters
!> (python/tapdem/_parameters.py, generated into tapdem_param_table); this module reads the text,
!> checks each value's kind, and resolves what the table marks as derived.
module tapdem_namelist_io
  use tapdem_kinds, only: dp, ip
  use tapdem_errors, only: TAPDEM_OK, TAPDEM_ERR_PARSE, TAPDEM_ERR_VALUE, TAPDEM_ERR_IO, set_error, last_error, &
                           MSG_LEN
  use tapdem_params
  use tapdem_param_table
  implicit none
  private
  public :: parse_namelist_text, read_namelist_file, param_real, param_int, param_str, known_names, &
            ignored_present

  ! ---- the state of the text being read (one text at a time)
  integer(ip), save :: st = TAPDEM_OK           !< status of the text being read
  integer, save :: given_line(N_KNOWN) = 0      !< line of the last assignment to each name (0 = not given;
                                                !< < 0: an override)
  integer, save :: group_line(MAX_GROUPS, 2) = 0   !< like given_line, per group index: 1 number(k), 2 radius(k)
  character(len=MSG_LEN), save :: ignored_list = ''
  character(len=16), save :: where_ = 'line'     !< 'line' (the file) or 'override'
  logical, save :: in_record = .false., done = .false.
  integer, save :: rec_line = 0
  character(len=:), allocatable, save :: rec
  logical, save :: check_count = .true.          !< resolve also runs check_fit

contains

  !> Names of one role as a space-separated list: role 'u' used, 'g' ignored, 'z' ignored (must be 0),
  !> 'x' tapdem extensions; kind is appended as name:kind.
  function known_names(which) result(s)
    character(len=1), intent(in) :: which
    character(len=MSG_LEN) :: s
    integer :: k
    s = ''
    do k = 1, N_KNOWN
      if (ROLE(k) == which) s = trim(s) // ' ' // trim(KNOWN(k)) // ':' // KIND_OF(k)
    end do
    s = adjustl(s)
  end function known_names

  !> Ignored legacy names that the last parsed text assigned.
  function ignored_present() result(s)
    character(len=MSG_LEN) :: s
    s = adjustl(ignored_list)
  end function ignored_present

  !> Read a namelist file into p (defaults first). ierr /= 0 with a message naming the line on failure.
  subroutine read_namelist_file(path, overrides, p, ierr)
    character(len=*), intent(in) :: path, overrides
    type(params_t), intent(out) :: p
    integer(ip), intent(out) :: ierr
    integer :: u, ios, fsize
    integer(ip) :: code
    character(len=:), allocatable :: text
    character(len=256) :: iom
    open(newunit=u, file=path, status='old', access='stream', form='unformatted', action='read', &
         iostat=ios, iomsg=iom)
    if (ios /= 0) then
      call set_error(ierr, TAPDEM_ERR_IO, 'cannot open input file ' // trim(path) // ': ' // trim(iom)); return
    end if
    inquire(unit=u, size=fsize)
    allocate(character(len=max(fsize, 0)) :: text)
    if (fsize > 0) read(u, iostat=ios, iomsg=iom) text
    close(u)
    if (ios /= 0) then
      call set_error(ierr, TAPDEM_ERR_IO, 'cannot read input file ' // trim(path) // ': ' // trim(iom)); return
    end if
    call parse_namelist_text(text, p, ierr, overrides)
    if (ierr /= TAPDEM_OK) then
      code = ierr
      call set_error(ierr, code, trim(path) // ': ' // trim(last_error()))
    end if
  end subroutine read_namelist_file

  !> Parse a whole input text: lines 1-2 are titles; then records. Defaults for everything not given.
  !> fit (default .true.): also check that the scene's spheres fit in its box (check_fit), as a
  !> file whose count is poured needs; a Scene given its positions does not.
  subroutine parse_namelist_text(text, p, ierr, overrides, fit)
    character(len=*), intent(in) :: text
    character(len=*), intent(in), optional :: overrides   !< extra records applied after the file
    type(params_t), intent(out) :: p
    integer(ip), intent(out) :: ierr
    logical, intent(in), optional :: fit
    st = TAPDEM_OK
    check_count = .true.
    if (present(fit)) check_count = fit
    given_line = 0; group_line = 0; ignored_list = ''
    call set_legacy_defaults()
    ! records, line by line; the overrides come after the file (and after its finis)
    done = .false.; where_ = 'line'
    call take_text(text, 2)
    if (st == TAPDEM_OK .and. present(overrides)) then
      done = .false.; where_ = 'override'
      call take_text(overrides, 0)
    end if
    if (st == TAPDEM_OK) call resolve(p)
    ierr = st
  end subroutine parse_namelist_text

  !> Feed the lines of t to take_line, skipping the first `ntitle` lines.
  subroutine take_text(t, ntitle)
    character(len=*), intent(in) :: t
    integer, intent(in) :: ntitle
    integer :: pos, lineno, line_start
    character(len=:), allocatable :: line
    character(len=MSG_LEN) :: buf
    pos = 1; lineno = 0; in_record = .false.
    rec = ''; rec_line = 0
    do while (pos <= len(t) .and. .not. done)
      line_start = pos
      do while (pos <= len(t))
        if (t(pos:pos) == achar(10)) exit
        pos = pos + 1
      end do
      line = t(line_start:pos-1)
      pos = pos + 1
      lineno = lineno + 1
      if (len(line) > 0) then
        if (line(len(line):len(line)) == achar(13)) line = line(1:len(line)-1)
      end if
      if (lineno <= ntitle) cycle                  ! the two free-text title lines
      call take_line(line, lineno)
      if (st /= TAPDEM_OK) return
    end do
    if (in_record) then
      write(buf, '(a,i0,a)') trim(where_) // ' ', rec_line, ': record is not closed by "/"'
      call set_error(st, TAPDEM_ERR_PARSE, trim(buf)); return
    end if
  end subroutine take_text

  subroutine take_line(ln, lno)
    character(len=*), intent(in) :: ln
    integer, intent(in) :: lno
    character(len=:), allocatable :: s
    integer :: slash
    character(len=MSG_LEN) :: buf
    s = trim(adjustl(ln))
    if (.not. in_record) then
      if (len(s) == 0) return
      if (s(1:1) == '!' .or. s(1:1) == '#') return
      if (s(1:1) /= '&') then
        write(buf, '(a,i0,a,a,a)') trim(where_) // ' ', lno, ': expected a record "&var name = value /", got "', &
             trim(s(1:min(len(s), 60))), '"'
        call set_error(st, TAPDEM_ERR_PARSE, trim(buf)); return
      end if
      if (len(s) < 4) then
        write(buf, '(a,i0,a)') trim(where_) // ' ', lno, ': only the group &var is known'
        call set_error(st, TAPDEM_ERR_PARSE, trim(buf)); return
      end if
      if (lower(s(2:4)) /= 'var' .or. (len(s) > 4 .and. is_ident_char(s(5:5)))) then
        write(buf, '(a,i0,a,a,a)') trim(where_) // ' ', lno, ': unknown group "', trim(s(1:min(len(s), 20))), &
             '"; only &var is known'
        call set_error(st, TAPDEM_ERR_PARSE, trim(buf)); return
      end if
      in_record = .true.; rec_line = lno
      s = s(5:)
      rec = ''
    end if
    if (in_record .and. rec_line /= lno .and. len(s) > 0) then
      if (s(1:1) == '&') then
        write(buf, '(a,i0,a,a,i0)') trim(where_) // ' ', rec_line, ': record is not closed by "/" before ', &
             'the next record starts on line ', lno
        call set_error(st, TAPDEM_ERR_PARSE, trim(buf)); return
      end if
    end if
    slash = find_unquoted(s, '/')
    if (slash == 0) then
      rec = rec // ' ' // s
      return
    end if
    rec = rec // ' ' // s(1:slash-1)
    in_record = .false.
    call take_record(rec, rec_line)
  end subroutine take_line

  !> One record body (between "&var" and "/"): check names and value types, then let the Fortran
  !> namelist reader assign them.
  subroutine take_record(body, lno)
    character(len=*), intent(in) :: body
    integer, intent(in) :: lno
    integer :: eqs(64), neq, i, k, j, nstart(64), nend(64), idx(64), kn
    character(len=NAME_LEN) :: nm
    character(len=:), allocatable :: val, recbuf
    character(len=MSG_LEN) :: buf
    character(len=512) :: iom
    integer :: ios
    neq = 0
    i = 1
    do while (i <= len(body))
      if (body(i:i) == "'" .or. body(i:i) == '"') then
        i = skip_quote(body, i)
      else if (body(i:i) == '=') then
        if (neq == size(eqs)) then
          write(buf, '(a,i0,a)') trim(where_) // ' ', lno, ': too many assignments in one record'
          call set_error(st, TAPDEM_ERR_PARSE, trim(buf)); return
        end if
        neq = neq + 1; eqs(neq) = i
      end if
      i = i + 1
    end do
    if (neq == 0) then
      if (len_trim(body) == 0) return
      write(buf, '(a,i0,a,a,a)') trim(where_) // ' ', lno, ': no "name = value" in record "', trim(adjustl(body)), '"'
      call set_error(st, TAPDEM_ERR_PARSE, trim(buf)); return
    end if
    do k = 1, neq
      call name_before(body, eqs(k), nstart(k), nend(k), nm, idx(k), lno, where_, st)
      if (st /= TAPDEM_OK) return
      kn = find_known(nm)
      if (kn == 0) then
        write(buf, '(a,i0,a,a,a)') trim(where_) // ' ', lno, ': unknown variable "', trim(nm), &
             '" (docs/inputs.md lists every known name)'
        call set_error(st, TAPDEM_ERR_PARSE, trim(buf)); return
      end if
      if (idx(k) /= 0) then
        if (KNOWN(kn) /= 'number' .and. KNOWN(kn) /= 'radius') then
          write(buf, '(a,i0,a,a,a)') trim(where_) // ' ', lno, ': "', trim(nm), '" is a scalar and takes no index'
          call set_error(st, TAPDEM_ERR_PARSE, trim(buf)); return
        end if
        if (idx(k) < 1 .or. idx(k) > MAX_GROUPS) then
          write(buf, '(a,i0,a,a,a,i0,a,i0)') trim(where_) // ' ', lno, ': ', trim(nm), '(', idx(k), &
               '): group index must be in 1..', MAX_GROUPS
          call set_error(st, TAPDEM_ERR_PARSE, trim(buf)); return
        end if
      end if
      given_line(kn) = merge(lno, -lno, where_ == 'line')
      if (where_ == 'override') call drop_file_partner(KNOWN(kn))
      if (KNOWN(kn) == 'number' .or. KNOWN(kn) == 'radius') then
        j = merge(1, 2, KNOWN(kn) == 'number')
        if (idx(k) /= 0) then
          group_line(idx(k), j) = given_line(kn)
        else
          group_line(:, j) = given_line(kn)          ! whole-array assignment
        end if
      end if
      if (ROLE(kn) == 'g' .or. ROLE(kn) == 'z') then
        if (index(' ' // trim(ignored_list) // ' ', ' ' // trim(KNOWN(kn)) // ' ') == 0) &
          ignored_list = trim(ignored_list) // ' ' // trim(KNOWN(kn))
      end if
    end do
    ! value of assignment k runs from eqs(k)+1 to the start of the next name
    do k = 1, neq
      if (k < neq) then
        j = nstart(k+1) - 1
      else
        j = len(body)
      end if
      val = trim(adjustl(body(eqs(k)+1:j)))
      do while (len(val) > 0)
        if (val(len(val):len(val)) /= ',') exit
        val = trim(val(1:len(val)-1))
      end do
      kn = find_known(lower(body(nstart(k):nend(k))))
      call check_value(KNOWN(kn), KIND_OF(kn), val, lno)
      if (st /= TAPDEM_OK) return
    end do
    recbuf = '&var ' // body // ' /'
    read(recbuf, nml=var, iostat=ios, iomsg=iom)
    if (ios /= 0) then
      write(buf, '(a,i0,a,a)') trim(where_) // ' ', lno, ': cannot read this record: ', trim(iom)
      call set_error(st, TAPDEM_ERR_PARSE, trim(buf)); return
    end if
    if (given_line(find_known('finis')) == lno .and. where_ == 'line' .and. finis /= 0.0_dp) done = .true.
  end subroutine take_record



  subroutine check_value(nm, knd, val, lno)
    character(len=*), intent(in) :: nm, knd, val
    integer, intent(in) :: lno
    logical :: ok
    character(len=16) :: what
    character(len=MSG_LEN) :: buf
    select case (knd)
    case ('i')
      ok = is_integer_list(val); what = 'an integer'
    case ('r')
      ok = is_real_list(val); what = 'a number'
    case default
      ok = len(val) >= 2
      if (ok) ok = (val(1:1) == "'" .and. val(len(val):len(val)) == "'") .or. &
                   (val(1:1) == '"' .and. val(len(val):len(val)) == '"')
      what = 'a quoted string'
    end select
    if (.not. ok) then
      write(buf, '(a,i0,a,a,a,a,a,a,a)') trim(where_) // ' ', lno, ': ', trim(nm), ' must be ', trim(what), ', got "', &
           val, '"'
      call set_error(st, TAPDEM_ERR_PARSE, trim(buf))
    end if
  end subroutine check_value

  !> The legacy variables into the scene p: the direct values by the table, the derived ones
  !> (groups, exclusive pairs, vamp, tbump) here; then the scene is validated.
  subroutine resolve(p)
    type(params_t), intent(inout) :: p
    integer :: kk, nb, acc, g
    character(len=NAME_LEN) :: bad
    character(len=MSG_LEN) :: buf
    ! unsupported legacy features must be off
    call first_nonzero(bad, buf)
    if (len_trim(bad) > 0) then
      call set_error(st, TAPDEM_ERR_VALUE, with_line(trim(buf), bad)); return
    end if

    ! particle groups: the first groups hold the free particles, the last nb are legacy boundary particles
    nb = nxby0*nzby0 + nxby1*nzby1 + nxbz0*nybz0 + nxbz1*nybz1 + nybx0*nzbx0 + nybx1*nzbx1
    if (np < 0) np = sum(number)
    if (any(number < 0)) then
      call set_error(st, TAPDEM_ERR_VALUE, with_line('number(k) (n_particles, extra_groups): group counts ' // &
           'must be >= 0', 'number'))
      return
    end if
    ! group 1 is always free (validate_params then reports a count < 1 by its name)
    acc = number(1); g = 1
    do kk = 2, MAX_GROUPS
      if (acc >= np - nb) exit
      acc = acc + number(kk); g = kk
    end do
    if (acc /= np - nb .or. sum(number) /= np) then
      write(buf, '(a,i0,a,i0,a,i0,a)') 'np = ', np, ' must equal the free particles (the first groups number(k)) ' // &
           'plus the nb = ', nb, ' legacy boundary particles (nxby0*nzby0 + ...); the groups sum to ', &
           sum(number), ' and no leading groups add up to np - nb'
      call set_error(st, TAPDEM_ERR_VALUE, with_line(trim(buf), 'np')); return
    end if
    p%n_groups = g
    p%group_count = 0; p%group_radius = 0.0_dp
    p%group_count(1:g) = number(1:g)
    p%group_radius(1:g) = radius(1:g)

    call exclusive('xcell', 'xyrat'); call exclusive('zcell', 'zyrat')
    call exclusive('rho', 'rmassz'); call exclusive('gamma', 'vamp')
    if (st /= TAPDEM_OK) return
    call copy_direct_values(p)
    p%box(1) = merge(xcell, xyrat*ycell, given('xcell'))
    p%box(3) = merge(zcell, zyrat*ycell, given('zcell'))
    p%density = merge(rho, rmassz / (4.0_dp/3.0_dp*PI), given('rho') .or. .not. given('rmassz'))
    if (given('vamp')) then
      if (.not. (frq > 0.0_dp) .or. norm2(p%gravity) <= 0.0_dp) then
        call set_error(st, TAPDEM_ERR_VALUE, with_line('vamp: converting vamp to gamma = vamp*2*pi*frq/|g| ' // &
             'needs frq > 0 and nonzero gravity', 'vamp'))
        return
      end if
      p%gamma = vamp * 2.0_dp * PI * frq / norm2(p%gravity)
    else
      p%gamma = gamma
    end if
    if (given('tbump')) then
      p%tap_duration = tbump
    else if (frq > 0.0_dp) then
      p%tap_duration = 0.5_dp / frq
    else
      p%tap_duration = 0.0_dp
    end if
    call convert_choices(p, bad, buf)
    if (len_trim(bad) > 0) then
      call set_error(st, TAPDEM_ERR_VALUE, with_line(trim(buf), bad)); return
    end if

    call validate_params(p, st)
    if (st == TAPDEM_OK .and. check_count) call check_fit(p, st)
    if (st /= TAPDEM_OK) call add_line_of_culprit()
  end subroutine resolve

  !> Append the line where the parameter named in the validation message was set.
  subroutine add_line_of_culprit()
    character(len=MSG_LEN) :: m
    integer :: i1, i2, kk, ig, ios2, l
    m = last_error()
    if (m(1:6) == 'box[0]') then
      call append_line_of(m, 'xcell', 'xyrat'); return
    else if (m(1:6) == 'box[2]') then
      call append_line_of(m, 'zcell', 'zyrat'); return
    else if (m(1:6) == 'box[1]') then
      call append_line_of(m, 'ycell', 'ycell'); return
    end if
    i1 = index(m, '(')
    if (i1 == 0) return
    i2 = i1 + 1
    do while (i2 <= len_trim(m))
      if (.not. is_ident_char(m(i2:i2))) exit
      i2 = i2 + 1
    end do
    kk = find_known(lower(m(i1+1:i2-1)))
    if (kk == 0) return
    if (KNOWN(kk) == 'number' .or. KNOWN(kk) == 'radius') then
      ! "radius(k)": the line of that group; "number(k)" (all groups): the line of group 1
      ig = 1
      if (m(i2:i2) == '(') then
        read(m(i2+1:index(m(i2:), ')')+i2-2), *, iostat=ios2) ig
        if (ios2 /= 0 .or. ig < 1 .or. ig > MAX_GROUPS) ig = 1
      end if
      l = group_line(ig, merge(1, 2, KNOWN(kk) == 'number'))
      if (l /= 0) then
        call append_line_no(m, l); return
      end if
    end if
    select case (KNOWN(kk))
    case ('rho'); call append_line_of(m, 'rho', 'rmassz')     ! "density (rho, or rmassz ...)"
    case ('gamma'); call append_line_of(m, 'gamma', 'vamp')   ! "gamma (gamma, or vamp ...)"
    case default; call append_line_of(m, KNOWN(kk), KNOWN(kk))
    end select
  end subroutine add_line_of_culprit

  subroutine append_line_of(m, n1, n2)
    character(len=*), intent(in) :: m, n1, n2
    integer :: l
    l = given_line(find_known(n1))
    if (l == 0) l = given_line(find_known(n2))
    call append_line_no(m, l)
  end subroutine append_line_of

  subroutine append_line_no(m, l)
    character(len=*), intent(in) :: m
    integer, intent(in) :: l
    integer(ip) :: code
    character(len=MSG_LEN) :: buf
    if (l /= 0) then
      if (l > 0) then
        write(buf, '(a,a,i0,a)') trim(m), ' (line ', l, ')'
      else
        write(buf, '(a,a,i0,a)') trim(m), ' (override ', -l, ')'
      end if
      code = st
      call set_error(st, code, trim(buf))
    end if
  end subroutine append_line_no

  function with_line(m, nm) result(r)
    character(len=*), intent(in) :: m, nm
    character(len=MSG_LEN) :: r
    integer :: l
    l = given_line(find_known(nm))
    if (l > 0) then
      write(r, '(a,i0,a,a)') 'line ', l, ': ', m
    else if (l < 0) then
      write(r, '(a,i0,a,a)') 'override ', -l, ': ', m
    else
      r = m
    end if
  end function with_line

  logical function given(nm)
    character(len=*), intent(in) :: nm
    given = given_line(find_known(nm)) /= 0
  end function given

  subroutine exclusive(a, b)
    character(len=*), intent(in) :: a, b
    integer :: la, lb
    character(len=MSG_LEN) :: buf
    if (st /= TAPDEM_OK) return
    if (given(a) .and. given(b)) then
      la = given_line(find_known(a)); lb = given_line(find_known(b))
      write(buf, '(a,a,a,a,a,a,a,a,a)') 'give either ', a, ' (', trim(source_of(la)), ') or ', b, ' (', &
           trim(source_of(lb)), '), not both'
      call set_error(st, TAPDEM_ERR_VALUE, trim(buf))
    end if
  end subroutine exclusive

  !> "line N" for a line of the file (l > 0), "override N" for a command-line override (l < 0).
  function source_of(l) result(r)
    integer, intent(in) :: l
    character(len=32) :: r
    if (l >= 0) then
      write(r, '(a,i0)') 'line ', l
    else
      write(r, '(a,i0)') 'override ', -l
    end if
  end function source_of

  !> An override of one name of an exclusive pair replaces the other name's value from the file
  !> (e.g. gamma=3 on a file that gives vamp).
  subroutine drop_file_partner(nm)
    character(len=*), intent(in) :: nm
    character(len=NAME_LEN) :: partner
    integer :: kp
    select case (trim(nm))
    case ('xcell'); partner = 'xyrat'
    case ('xyrat'); partner = 'xcell'
    case ('zcell'); partner = 'zyrat'
    case ('zyrat'); partner = 'zcell'
    case ('rho'); partner = 'rmassz'
    case ('rmassz'); partner = 'rho'
    case ('gamma'); partner = 'vamp'
    case ('vamp'); partner = 'gamma'
    case default; return
    end select
    kp = find_known(partner)
    if (given_line(kp) > 0) given_line(kp) = 0
  end subroutine drop_file_partner


  !> The variable name (and optional index) just before the '=' at position ieq of a record body.
  subroutine name_before(body, ieq, ns, ne, nm, ix, lno, where_, ierr)
    character(len=*), intent(in) :: body
    integer, intent(in) :: ieq, lno
    character(len=*), intent(in) :: where_
    integer, intent(out) :: ns, ne, ix
    character(len=NAME_LEN), intent(out) :: nm
    integer(ip), intent(out) :: ierr
    character(len=MSG_LEN) :: buf
    integer :: j, close_paren, io
    ix = 0
    ierr = TAPDEM_OK
    j = ieq - 1
    do while (j >= 1)
      if (body(j:j) /= ' ') exit
      j = j - 1
    end do
    if (j >= 1) then
      if (body(j:j) == ')') then
        close_paren = j
        do while (j >= 1)
          if (body(j:j) == '(') exit
          j = j - 1
        end do
        if (j < 1) then
          call bad_name(); return
        end if
        read(body(j+1:close_paren-1), *, iostat=io) ix
        if (io /= 0) then
          call bad_name(); return
        end if
        j = j - 1
        do while (j >= 1)
          if (body(j:j) /= ' ') exit
          j = j - 1
        end do
      end if
    end if
    ne = j
    do while (j >= 1)
      if (.not. is_ident_char(body(j:j))) exit
      j = j - 1
    end do
    ns = j + 1
    if (ne < ns) then
      call bad_name(); return
    end if
    if (ne - ns + 1 > NAME_LEN) then
      write(buf, '(a,i0,a,a,a)') trim(where_) // ' ', lno, ': unknown variable "', body(ns:ne), &
           '" (docs/inputs.md lists every known name)'
      call set_error(ierr, TAPDEM_ERR_PARSE, trim(buf)); return
    end if
    nm = lower(body(ns:ne))
  contains
    subroutine bad_name()
      write(buf, '(a,i0,a,a,a)') trim(where_) // ' ', lno, ': cannot find the variable name before "=" in "', &
           trim(adjustl(body)), '"'
      call set_error(ierr, TAPDEM_ERR_PARSE, trim(buf))
      ns = 1; ne = 0; nm = ''
    end subroutine bad_name
  end subroutine name_before

  ! ------------------------------------------------------------------ getters by namelist name

  !> Real parameter by its namelist name (resolved values: xcell and rho exist even if the file gave
  !> xyrat or rmassz). radius(k) is `radius` with index k.
  subroutine param_real(p, name, k, v, ok)
    type(params_t), intent(in) :: p
    character(len=*), intent(in) :: name
    integer, intent(in) :: k
    real(dp), intent(out) :: v
    logical, intent(out) :: ok
    ok = .true.
    select case (lower(trim(name)))
    case ('rmassz'); v = p%density * 4.0_dp/3.0_dp*PI
    case ('vamp'); v = p%gamma * norm2(p%gravity) / (2.0_dp*PI*p%tap_frequency)
    case ('radius')
      ok = k >= 1 .and. k <= p%n_groups
      v = 0.0_dp
      if (ok) v = p%group_radius(k)
    case default
      call table_real(p, lower(trim(name)), v, ok)
    end select
  end subroutine param_real

  subroutine param_int(p, name, k, v, ok)
    type(params_t), intent(in) :: p
    character(len=*), intent(in) :: name
    integer, intent(in) :: k
    integer(ip), intent(out) :: v
    logical, intent(out) :: ok
    ok = .true.
    select case (lower(trim(name)))
    case ('np'); v = n_free(p)
    case ('ngroups'); v = p%n_groups
    case ('number')
      ok = k >= 1 .and. k <= p%n_groups
      v = 0
      if (ok) v = p%group_count(k)
    case default
      call table_int(p, lower(trim(name)), v, ok)
    end select
  end subroutine param_int

  subroutine param_str(p, name, v, ok)
    type(params_t), intent(in) :: p
    character(len=*), intent(in) :: name
    character(len=*), intent(out) :: v
    logical, intent(out) :: ok
    call table_str(p, lower(trim(name)), v, ok)
  end subroutine param_str

  ! ------------------------------------------------------------------ small text helpers

  pure logical function is_ident_char(c)
    character(len=1), intent(in) :: c
    is_ident_char = (c >= 'a' .and. c <= 'z') .or. (c >= 'A' .and. c <= 'Z') .or. (c >= '0' .and. c <= '9') &
                    .or. c == '_'
  end function is_ident_char

  pure integer function find_known(nm)
    character(len=*), intent(in) :: nm
    integer :: k
    find_known = 0
    if (len_trim(nm) > NAME_LEN) return
    do k = 1, N_KNOWN
      if (KNOWN(k) == nm) then
        find_known = k; return
      end if
    end do
  end function find_known

  pure integer function skip_quote(s, i) result(j)
    character(len=*), intent(in) :: s
    integer, intent(in) :: i
    j = i + 1
    do while (j <= len(s))
      if (s(j:j) == s(i:i)) return
      j = j + 1
    end do
  end function skip_quote

  pure integer function find_unquoted(s, c) result(pos)
    character(len=*), intent(in) :: s
    character(len=1), intent(in) :: c
    integer :: i
    pos = 0
    i = 1
    do while (i <= len(s))
      if (s(i:i) == "'" .or. s(i:i) == '"') then
        i = skip_quote(s, i)
      else if (s(i:i) == c) then
        pos = i; return
      end if
      i = i + 1
    end do
  end function find_unquoted

  !> Comma/space separated items, each an optionally signed integer, with optional repeat "r*".
  pure logical function is_integer_list(v) result(ok)
    character(len=*), intent(in) :: v
    integer :: i, ndig
    ok = len_trim(v) > 0
    ndig = 0
    do i = 1, len_trim(v)
      select case (v(i:i))
      case ('0':'9'); ndig = ndig + 1
      case ('+', '-')
        if (i > 1) then
          if (index(' ,*', v(i-1:i-1)) == 0) ok = .false.
        end if
      case (',', ' ')
        ndig = 0
      case ('*')
        if (ndig == 0) ok = .false.
      case default
        ok = .false.
      end select
    end do
  end function is_integer_list

  !> Items made of the characters of Fortran real literals (the Fortran reader does the rest).
  pure logical function is_real_list(v) result(ok)
    character(len=*), intent(in) :: v
    integer :: i
    ok = len_trim(v) > 0
    do i = 1, len_trim(v)
      if (index('0123456789+-.eEdD, *', v(i:i)) == 0) ok = .false.
    end do
    if (ok) ok = scan(v, '0123456789') > 0
  end function is_real_list
end module tapdem_namelist_io
