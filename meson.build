# gpmtree build: Fortran kernels (static library of internal modules) + one thin f2py API file
# wrapped as the extension module gpmtree._kernels, after SciPy's meson recipe.
project('gpmtree', 'c', 'fortran',
  version: '0.1.0',
  meson_version: '>= 1.4.0',
  default_options: ['buildtype=release', 'optimization=3', 'b_ndebug=if-release', 'c_std=c99'])

py = import('python').find_installation(pure: false)
py_dep = py.dependency()

# numpy/f2py include dirs, relative to the source dir when they live inside it (a .venv in the
# repository): meson refuses absolute include paths that point into the source tree.
incdir_cmd = '''
import os, sys, numpy, numpy.f2py
src = os.path.realpath(sys.argv[1])
for d in (numpy.get_include(), numpy.f2py.get_include()):
    d = os.path.realpath(d)
    print(os.path.relpath(d, src) if d.startswith(src + os.sep) else d)
'''
incdirs = run_command(py, ['-c', incdir_cmd, meson.project_source_root()], check: true).stdout().strip().split('\n')
inc_np = include_directories(incdirs[0], incdirs[1])
fortranobject_c = incdirs[1] / 'fortranobject.c'

fc = meson.get_compiler('fortran')
fflags = fc.get_supported_arguments('-fno-trapping-math', '-fimplicit-none', '-ffree-line-length-none')
if get_option('native')
  fflags += fc.get_supported_arguments('-march=native')
endif
add_project_arguments(fflags, language: 'fortran')

fortranobject_lib = static_library('_fortranobject', fortranobject_c,
  dependencies: py_dep, include_directories: inc_np, c_args: ['-DNPY_NO_DEPRECATED_API=0'])
fortranobject_dep = declare_dependency(link_with: fortranobject_lib, include_directories: inc_np)

subdir('fortran')

kernels_module = custom_target('_kernelsmodule',
  input: api_sources,
  output: ['_kernelsmodule.c', '_kernels-f2pywrappers.f'],
  command: [py, '-m', 'numpy.f2py', '@INPUT@', '-m', '_kernels', '--lower',
            '--f2cmap', meson.project_source_root() / '.f2py_f2cmap', '--build-dir', '@OUTDIR@'])

py.extension_module('_kernels',
  [kernels_module, api_sources],
  link_with: core_lib,
  dependencies: [fortranobject_dep, py_dep],
  link_language: 'fortran',
  install: true,
  subdir: 'gpmtree')

subdir('gpmtree')
