# Internal Fortran modules (never seen by f2py), compiled into one static library.
core_lib = static_library('gpmcore',
  'kinds.f90',
  'kernels.f90',
  'tree.f90',
  'gravity.f90',
  'ewald.f90',
  'linalg.f90',
  'gpm.f90',
  'sph.f90',
  'reduce.f90',
  pic: true)
# The only files f2py reads: thin wrappers with explicit-shape arrays and plain types.
api_sources = files('api/gpmtree_api.f90', 'api/tree_api.f90', 'api/gravity_api.f90', 'api/ewald_api.f90', 'api/spmhd_api.f90')
