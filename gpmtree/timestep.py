"""Global time step from the CFL condition, loose or strict (Maron & Howes 2003 appendix D).

dt = f_CFL * dx / |v|, with
* loose:  dx = mean(s) - std(s) of the nearest-neighbour separations s_i and
          |v| = max(v_f, max_i |v_i|), v_f the fastest wave speed (c_s for hydro);
* strict: min over particles of s_i / max(v_f,i, v_rel,i), v_rel the speed relative to the
          nearest neighbour.
As the paper notes, the "loose" form can be the tighter one on ordered particles (it uses the
absolute particle speed, which is not Galilean invariant).
"""

from __future__ import annotations

import numpy as np

from gpmtree.kernels import HydroRates
from gpmtree.parallel import Comm


def cfl_timestep(mode: str, cfl: float, rates: HydroRates, cs: np.ndarray, vel: np.ndarray,
                 comm: Comm) -> float:
    s = rates.snn
    if mode == "loose":
        # mean and std from global sums, so ranks agree
        n = comm_sum(comm, float(s.size))
        mean = comm_sum(comm, float(np.sum(s))) / n
        var = max(comm_sum(comm, float(np.sum((s - mean) ** 2))) / n, 0.0)
        dx = mean - np.sqrt(var)
        if dx <= 0.0:
            dx = comm.allreduce_min(float(np.min(s)))
        vmax = max(comm.allreduce_max(float(np.max(cs))),
                   comm.allreduce_max(float(np.sqrt(np.max(np.sum(vel * vel, axis=0))))))
        return cfl * dx / vmax
    if mode == "strict":
        local = float(np.min(s / np.maximum(cs, rates.vrel)))
        return cfl * comm.allreduce_min(local)
    raise ValueError(f"unknown CFL mode {mode!r}")


def comm_sum(comm: Comm, x: float) -> float:
    if comm.mpi is None:
        return x
    from mpi4py import MPI

    return float(comm.mpi.allreduce(x, op=MPI.SUM))
