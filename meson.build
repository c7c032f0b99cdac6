project('tapdem', 'c', 'fortran',
  version: '0.1.0',
  meson_version: '>=1.4.0',
  default_options: ['warning_level=1', 'buildtype=release', 'b_lto=true'])

# -march (docs/performance.md, "Build choices"). 'auto', the default: on x86-64, x86-64-v3 (AVX2 +
# FMA) when a program built with it runs on the build machine, else the baseline x86-64; on any
# other CPU (aarch64, ...) the compiler's default. 'none' or '': the compiler's default. Any other
# value is passed as -march=VALUE (an x86-64* value is dropped off x86-64). The value chosen is
# recorded as _buildinfo.MARCH, and the stored reference runs name the one they hold for.
march = get_option('march')
if march == 'auto'
  march = ''
  if host_machine.cpu_family() == 'x86_64'
    march = 'x86-64'
    v3_probe = '''
#include <stdio.h>
int main(void) {
  volatile double a = 1.5, b = 2.0, c = 0.25;
  __builtin_cpu_init();
  if (!(__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") && __builtin_cpu_supports("bmi2")))
    return 1;
  printf("%g", __builtin_fma(a, b, c));
  return 0;
}
'''
    if meson.can_run_host_binaries() and meson.get_compiler('fortran').has_argument('-march=x86-64-v3')
      v3_run = meson.get_compiler('c').run(v3_probe, args: ['-march=x86-64-v3'],
                                           name: 'x86-64-v3 (AVX2, FMA, BMI2) code runs on the build machine')
      if v3_run.compiled() and v3_run.returncode() == 0 and v3_run.stdout().strip() == '3.25'
        march = 'x86-64-v3'
      endif
    endif
  endif
elif march == 'none'
  march = ''
elif march.startswith('x86-64') and host_machine.cpu_family() != 'x86_64'
  march = ''
endif
if march != ''
  add_project_arguments('-march=' + march, language: ['c', 'fortran'])
endif
message('-march: ' + (march == '' ? 'the compiler default' : march))

# The core is linked into a shared object (the f2py extension): let the compiler inline calls
# between its modules (the contact laws of fortran/contact_law.f90 into the fused pair kernel and
# the wall contacts, minimum image) instead of assuming they may be interposed. With b_lto
# (default_options) this inlines across files.
add_project_arguments('-fno-semantic-interposition', language: 'fortran')
# Floating-point operations never trap in tapdem (no FP exceptions are enabled), so the compiler
# may evaluate both sides of a select: this lets gfortran vectorise the branch-free contact laws
# (fortran/contact_law.f90) in the pair kernel's lanes. Rounding is unchanged.
add_project_arguments('-fno-trapping-math', language: 'fortran')

py = import('python').find_installation(pure: false)
py_dep = py.dependency()

# numpy and f2py headers of *this* interpreter, as relative paths (docs/architecture.md, "Build and f2py facts" 7)
incdir_numpy = run_command(py,
  ['-c', 'import os, numpy; print(os.path.relpath(numpy.get_include()))'], check: true).stdout().strip()
incdir_f2py = run_command(py,
  ['-c', 'import os, numpy.f2py; print(os.path.relpath(numpy.f2py.get_include()))'], check: true).stdout().strip()
np_dep = declare_dependency(include_directories: include_directories(incdir_numpy))
inc_f2py = include_directories(incdir_f2py)
fortranobject_lib = static_library('_fortranobject', incdir_f2py / 'fortranobject.c',
  dependencies: [py_dep, np_dep], include_directories: inc_f2py)
fortranobject_dep = declare_dependency(link_with: fortranobject_lib, include_directories: inc_f2py)

omp = dependency('openmp', required: get_option('openmp'))

# The table of scene parameters (python/tapdem/_parameters.py) generates the Fortran side of every
# parameter: params_t, the namelist group and its defaults, the known names, the getters
# (param_table.f90) and the simple range checks of validate_params (param_checks.inc).
param_table = custom_target('param_table',
  input: ['tools/gen_param_table.py', 'python/tapdem/_parameters.py'],
  output: ['param_table.f90', 'param_checks.inc'],
  command: [py, '@INPUT0@', '@INPUT1@', '@OUTDIR@'])

# One static library: the whole Fortran core.
core_sources = files(
  'fortran/kinds.f90', 'fortran/errors.f90', 'fortran/params.f90', 'fortran/namelist_io.f90',
  'fortran/state.f90', 'fortran/container.f90', 'fortran/threads.f90', 'fortran/contact_law.f90',
  'fortran/contacts.f90', 'fortran/pair_kernel.f90', 'fortran/neighbours.f90',
  'fortran/sleep.f90', 'fortran/forces.f90', 'fortran/boundaries.f90', 'fortran/integ2.f90',
  'fortran/observables.f90', 'fortran/protocol.f90',
  'fortran/cycle.f90', 'fortran/driver.f90', 'fortran/checkpoint.f90', 'fortran/scene_store.f90', 'fortran/api.f90')
core_lib = static_library('tapdemcore', core_sources, param_table, dependencies: omp)
core_dep = declare_dependency(link_with: core_lib, dependencies: omp)

# The f2py extension tapdem._core, generated from the thin API module only.
f2py_src = custom_target('_core_f2py',
  input: ['fortran/api.f90'],
  output: ['_coremodule.c', '_core-f2pywrappers2.f90'],
  command: [py, '-m', 'numpy.f2py', '@INPUT@', '-m', '_core', '--lower',
            '--build-dir', '@OUTDIR@', '--f2cmap', meson.current_source_dir() / '.f2py_f2cmap'],
  depend_files: '.f2py_f2cmap')
py.extension_module('_core', f2py_src,
  dependencies: [core_dep, fortranobject_dep, np_dep, py_dep],
  install: true, subdir: 'tapdem')

# The standalone executable, linked against the same library.
executable('tapdem-sim', 'fortran/main.f90', dependencies: core_dep, install: true)

py.install_sources(
  'python/tapdem/__init__.py', 'python/tapdem/_backend.py', 'python/tapdem/errors.py',
  'python/tapdem/scene.py', 'python/tapdem/simulation.py', 'python/tapdem/cli.py',
  'python/tapdem/runfile.py', 'python/tapdem/experiment.py',
  'python/tapdem/figures.py', 'python/tapdem/export.py',
  'python/tapdem/ensemble.py', 'python/tapdem/_parameters.py',
  'python/tapdem/rundata.py', 'python/tapdem/seriesfile.py',
  subdir: 'tapdem')
# the thesis application, apart from the library: it uses only the library's public API
# (tests/test_layers.py keeps it so)
py.install_sources(
  'python/tapdem/studies/__init__.py', 'python/tapdem/studies/reproduce.py',
  'python/tapdem/studies/study.py', 'python/tapdem/studies/study_thesis.py',
  'python/tapdem/studies/bench.py', 'python/tapdem/studies/census.py', 'python/tapdem/studies/probe.py',
  'python/tapdem/studies/tube.py', 'python/tapdem/studies/fig31.py',
  subdir: 'tapdem/studies')
py.install_sources('python/tapdem/studies/data/thesis_claims.json', subdir: 'tapdem/studies/data')
py.install_sources(
  'python/tapdem/analysis/__init__.py', 'python/tapdem/analysis/packing.py',
  'python/tapdem/analysis/msd.py', 'python/tapdem/analysis/lattices.py',
  'python/tapdem/analysis/fits.py', 'python/tapdem/analysis/data.py',
  'python/tapdem/analysis/order.py', 'python/tapdem/analysis/plateaus.py',
  subdir: 'tapdem/analysis')

# Build provenance, recorded in every run file (tapdem/_buildinfo.py).
git = find_program('git', required: false)
git_commit = 'unknown'
if git.found()
  r = run_command(git, '-C', meson.project_source_root(), 'describe', '--always', '--dirty', '--abbrev=40',
                  check: false)
  if r.returncode() == 0
    git_commit = r.stdout().strip()
  endif
endif
fc = meson.get_compiler('fortran')
buildinfo = configuration_data()
buildinfo.set_quoted('VERSION', meson.project_version())
buildinfo.set_quoted('GIT_COMMIT', git_commit)
buildinfo.set_quoted('FORTRAN_COMPILER', fc.get_id() + ' ' + fc.version())
buildinfo.set_quoted('BUILD_TYPE', get_option('buildtype'))
buildinfo.set_quoted('MARCH', march)
buildinfo.set_quoted('OPENMP', omp.found() ? 'enabled' : 'disabled')
buildinfo_py = configure_file(input: 'python/tapdem/_buildinfo.py.in', output: '_buildinfo.py',
                              configuration: buildinfo)
py.install_sources(buildinfo_py, subdir: 'tapdem')
