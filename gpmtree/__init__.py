"""gpmtree: Gradient Particle Magnetohydrodynamics (Maron & Howes 2003) on a Barnes-Hut tree.

Python orchestrates (scenes, initial conditions, the step loop, ghosts, output); the compiled
extension ``gpmtree._kernels`` (Fortran, wrapped by f2py) does all per-particle work.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
