"""Gradient Particle Hydrodynamics (Maron & Howes 2003 sec. 2.2, 3.1-3.2); fortran/gpm.f90.

Two forms of the same fits (``scheme.form``), for hydrodynamics and, with ``physics.mhd``, MHD
(the field's components are more right-hand sides of the same factorisation):

* ``"gradient"`` (the paper's): dv/dt = -grad(P + q)/rho with the fitted gradient, density
  and energy from the fitted divergence.  Exact gradients on disordered particles; momentum
  and energy are conserved only to the accuracy of the fits.
* ``"conservative"``: the same fitted divergence in the continuity and energy equations, and
  the pressure force (and the Maxwell stress) as its negative adjoint, pair by pair
  (gpm_hydro_conservative), so that momentum and total energy are conserved to round-off.  It needs the gradient operators of
  the neighbours too: prepare() computes them for the local particles and refreshes the
  ghosts' copies (one more halo exchange per evaluation), and the list is the symmetric one.
  With ``physics.viscosity_switch = "reconstruct"`` prepare() also makes the fitted velocity
  gradients through the same operators (one more exchange), and the viscosity sees each pair's
  approach with both velocities reconstructed to the midpoint, van Leer limited: none in a
  linear flow (fortran/gpm.f90 reconstructed_approach).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from gpmtree import balance, kernels
from gpmtree.kernels import HydroRates
from gpmtree.neighbours import NeighbourList
from gpmtree.particles import VECTOR, Field, Particles
from gpmtree.tree import rows_min_within
from gpmtree.schemes.base import Physics, Scheme


@dataclass
class GPM(Scheme):
    weight: str = "gaussian"  # the fit weight, kernels.WEIGHTS
    fit_damping: float = 0.0  # scheme.fit_damping (gradient form): relaxation toward the fitted values
    name: ClassVar[str] = "gpm"
    list_mode: ClassVar[str] = "gather"
    evolves_density: ClassVar[bool] = True

    def rates(self, p: Particles, nl: NeighbourList, phys: Physics, rows=None) -> HydroRates:
        return kernels.gpm_hydro(self.order, p.pos, p.vel, p.mass, p.rho, p.pres, p.cs, p.h,
                                 nl.offsets, nl.indices, phys.alpha, phys.beta, phys.epsilon,
                                 weight=self.weight, b=p.b if phys.mhd else None, nu=phys.nu, eta=phys.eta,
                                 balsara=phys.viscosity_switch == "balsara", fit_damping=self.fit_damping,
                                 residual_rate=phys.residual_rate, rows=rows)


@dataclass
class GPMConservative(GPM):
    list_mode: ClassVar[str] = "symmetric"
    balance: bool = False  # scheme.balance: pair vectors balanced (gpmtree.balance)
    reconstruct: bool = False  # physics.viscosity_switch = "reconstruct": q from the reconstructed approach

    def fields(self, ndim: int) -> list[Field]:
        # the gradient operators B (nb, ndim) of every particle, ghosts' copies refreshed per
        # evaluation; recomputed from the positions each time, so neither migrated nor saved
        nb = kernels.nbasis(ndim, self.order)
        out = [Field("bop", nb * ndim, ghost=True, migrate=False, checkpoint=False,
                     doc="GPM gradient operator rows B_i (conservative form)"),
               Field("idle", dtype=np.int64, migrate=False, checkpoint=False,
                     doc="0: evaluated now (individual time steps), the operators it reads are made")]
        if self.balance:
            # the balance's solution: the next solve starts from it, so it moves with the particle
            # and is checkpointed (a restart then takes the same iterations)
            out += [Field("lam", VECTOR, ghost=True, doc="balance potential lambda (gpmtree.balance)"),
                    Field("lam_prev", VECTOR, ghost=False, doc="the balance's lambda one evaluation "
                          "earlier (the solve starts from the extrapolation 2 lam - lam_prev)"),
                    Field("lam_dir", VECTOR, ghost=True, migrate=False, checkpoint=False,
                          doc="conjugate-gradient direction of the balance solve")]
        if self.reconstruct:
            out.append(Field("gradv", ndim * ndim, ghost=True, migrate=False, checkpoint=False,
                             doc="fitted velocity gradient d v_e/d x_d at row d + ndim e (the reconstructed "
                                 "viscosity's slopes), ghosts' copies refreshed per evaluation"))
        return out

    def prepare(self, p: Particles, nl: NeighbourList, phys: Physics, rows=None) -> None:
        p.eos(phys.gamma, phys.isothermal)
        need = None
        if rows is not None:
            # the operators the pair sums of rows read (individual time steps): of every particle
            # within whose h an evaluated particle lies (its own row holds it: the list is
            # symmetric), ghosts too; with the reconstructed viscosity also the slopes of every
            # pair of an evaluated row, so of every particle within max(h_k, h_j) of one;
            # rows=None: all (the balance needs them all)
            idle = p.local("idle")
            idle[...] = 1
            idle[rows] = 0
            p.refresh_ghosts(("idle",))
            need = np.flatnonzero(rows_min_within(p.pos, p.h, p.idle, nl.offsets, nl.indices,
                                                  pair=self.reconstruct) == 0).astype(np.int32)
        # the reconstructed viscosity's velocity gradients come from the same fits
        bloc, self._nfall, self._nfail, g = kernels.gpm_operators_and_gradients(
            self.order, p.pos, p.mass, p.h, nl.offsets, nl.indices, p.vel if self.reconstruct else None,
            weight=self.weight, rows=need)
        nb, ndim, n = bloc.shape
        p.bop[:, slice(0, n) if need is None else need] = bloc.reshape(nb * ndim, n, order="F")
        if self.reconstruct:
            p.gradv[:, slice(0, n) if need is None else need] = g.reshape(ndim * ndim, n, order="F")
        # collective: every rank exchanges, ghosts or not
        p.refresh_ghosts(("bop", "gradv") if self.reconstruct else ("bop",))
        if self.balance:
            st = balance.solve(p, nl, self.order, self.operators(p), self.weight, getattr(p.halo, "comm", None))
            self.balance_solves = getattr(self, "balance_solves", 0) + 1
            self.balance_iterations = getattr(self, "balance_iterations", 0) + st.iterations
            self.balance_residual_max = max(getattr(self, "balance_residual_max", 0.0), st.residual)

    def make_operators(self, p: Particles, nl: NeighbourList, refresh: tuple[str, ...] = ()) -> None:
        """Every local particle's operator rows from the current positions and lists into the
        store's ``bop``, the ghosts' copies refreshed together with the fields ``refresh`` (one
        exchange; collective).  For a consumer between evaluations (the discrete cleaning):
        ``prepare`` makes them for an evaluation, with its extras (the reconstructed viscosity's
        slopes, the rows of individual steps, the balance)."""
        bloc, _, _ = kernels.gpm_operators(self.order, p.pos, p.mass, p.h, nl.offsets, nl.indices,
                                           weight=self.weight)
        nb, ndim, n = bloc.shape
        p.bop[:, :n] = bloc.reshape(nb * ndim, n, order="F")
        p.refresh_ghosts(("bop", *refresh))

    @staticmethod
    def operators(p: Particles) -> np.ndarray:
        """The store's operator rows as (nb, ndim, ntot) (a view)."""
        return p.bop.reshape(p.bop.shape[0] // p.ndim, p.ndim, p.ntot, order="F")

    def rates(self, p: Particles, nl: NeighbourList, phys: Physics, rows=None) -> HydroRates:
        assert rows is None or not self.balance, "the balanced form evaluates every particle"
        r = kernels.gpm_hydro_conservative(self.order, p.pos, p.vel, p.mass, p.rho, p.pres, p.cs, p.h,
                                           self.operators(p), nl.offsets, nl.indices, phys.alpha, phys.beta,
                                           phys.epsilon, weight=self.weight, b=p.b if phys.mhd else None,
                                           lam=p.lam if self.balance else None, rows=rows,
                                           gradv=p.gradv if self.reconstruct else None)
        return replace(r, nfall=self._nfall, nfail=self._nfail)
