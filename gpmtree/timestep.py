"""Global time step from the CFL condition, loose or strict (Maron & Howes 2003 appendix D).

dt = f_CFL * dx / |v|, with
* loose:  dx = mean(s) - std(s) of the nearest-neighbour separations s_i (at least min(s)) and
          |v| = max(v_f, max_i |v_i|), v_f the fastest wave speed (c_s for hydro);
* strict: min over particles of s_i / max(v_f,i, v_rel,i), v_rel the speed relative to the
          nearest neighbour.
As the paper notes, the "loose" form can be the tighter one on ordered particles (it uses the
absolute particle speed, which is not Galilean invariant).
"""

from __future__ import annotations

import numpy as np

from gpmtree.parallel import Comm
from gpmtree.parallel.reduce import exact_sum


def cfl_timestep(mode: str, cfl: float, snn: np.ndarray, vrel: np.ndarray, cs: np.ndarray, vel: np.ndarray,
                 comm: Comm) -> float:
    """The global step over all ranks (collective); sums are reproducible (the same bits for
    any rank count), minima and maxima exact."""
    s = snn
    if mode == "loose":
        n = float(comm.allreduce_sum_int(np.array([s.size]))[0])
        mean = exact_sum(comm, s) / n
        var = max(exact_sum(comm, (s - mean) ** 2) / n, 0.0)
        dx = mean - np.sqrt(var)
        # mean - std falls to 0+ when the spread of the separations reaches their mean (centrally
        # concentrated particles: a collapse): the smallest separation bounds it from below
        smin = comm.allreduce_min(float(np.min(s, initial=np.inf)))
        if dx < smin:
            dx = smin
        vmax = max(comm.allreduce_max(float(np.max(cs, initial=0.0))),
                   comm.allreduce_max(float(np.sqrt(np.max(np.sum(vel * vel, axis=0), initial=0.0)))))
        return cfl * dx / vmax
    if mode == "strict":
        local = float(np.min(s / np.maximum(cs, vrel), initial=np.inf))
        return cfl * comm.allreduce_min(local)
    raise ValueError(f"unknown CFL mode {mode!r}")
