"""Divergence cleaning as a physics module (issue 12; paper sec. 3.3): "none" and "poisson".

``physics.cleaning = "poisson"`` (needs ``physics.mhd = true`` and ``domain.dim = 3``; a box
periodic along all axes or along none) projects the magnetic field between steps:

    b_i <- b_i + grad Phi(x_i),   Phi(x) = sum_j q_j g(|x - x_j|) / (4 pi),   q_j = (div b)_j V_j,

with the scheme's fitted div b of the last force evaluation, V_j = m_j / rho_j, g the spline-
softened 1/r of gpmtree.gravity (support ``softening`` x h_j), the Barnes-Hut walk (opening
angle ``theta``) and, in a periodic box, the periodic Green's function (net charge removed
first; 27 nearest images on the tree plus a smooth Ewald remainder on a mesh: gpmtree/cleaning.py).
Keys in ``[cleaning]``: ``every`` (0: at each tree rebuild, the default; N: every N steps),
``theta``, ``order``, ``softening``, ``mesh``, ``ngroup``, ``passes``, ``discrete_iterations``,
``discrete_tol``.

Discrete projection (beyond the paper; ``discrete_iterations`` > 0, conservative GPM form
without the balance): the tree's Green's function is the continuum one, so it cannot see the
part of the fitted divergence at the kernel scale (on disordered particles the fitted div b of a
divergence-free field is not zero).  After the tree projection the field is then projected onto
the null space of the scheme's own divergence D (the conservative form's divb, D u_k = sum_j
G_kj.(u_j - u_k)): b <- b + D* mu with D D* mu = -D b, D* the adjoint of D in the volume-
weighted inner product <a, c> = sum_k V_k a_k.c_k (fortran/gpm.f90 gpm_pair_adjoint; on a
symmetric neighbourhood D* ~ -grad).  D D* is symmetric positive semi-definite in that inner
product and the system consistent, so conjugate residuals (``conjugate_residual``, reproducible
global sums; the residual falls monotonically) solve it, to ``discrete_tol`` of the V-norm of
D b or ``discrete_iterations`` iterations; each iteration costs two sweeps over the pairs and two
halo exchanges.  The
correction is V-orthogonal to every discretely divergence-free field, so it is the least
magnetic energy change that zeroes the fitted divergence (|b'|^2 = |b|^2 - |D* mu|^2 in the
V-norm).  The operators are remade from the current positions (the last evaluation's are stale
after a rebuild).  Monitors ``cleaning_iterations`` (the sum over the applications) and
``cleaning_residual`` (the largest final relative residual).

When: at the start of a step (after the tree rebuild of that step, if any), through the
driver's ``start_step`` hook: at that moment the positions are those of the last evaluation and
b differs from it only by the last half kick (kdk; O(dt) of the rate), so the stored ``divb``
is the fitted divergence of the current field up to that lag.  ``passes`` > 1 refits div b of
the projected field (the scheme's fit order and weight, first- or second-order GPM fit of b
alone) and projects again.  The rates of the step's first kick are those of the field before
the projection (the step's evaluation then sees the projected field).

Energy: the projection removes the curl-free part of b and with it magnetic energy; the
module keeps the energy removed per particle (field ``clean_de``, checkpointed) and reports it
as the conserved-energy term "cleaning" (so the total energy's conservation stays the
integrator's measure; the figure itself is the monitor ``cleaning_energy``), and the number of
applications (``cleanings``) and the share of the run's wall time (wall_breakdown_s
"cleaning").
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from gpmtree import cleaning as cl
from gpmtree import kernels
from gpmtree.diagnostics import Term
from gpmtree.gravity import DEFAULT_NGROUP, SPLINE_H_PER_EPS
from gpmtree.keys import Key
from gpmtree.particles import Field
from gpmtree.physics.base import PhysicsModule
from gpmtree.physics.mhd import FOUR_PI

if TYPE_CHECKING:
    from gpmtree.driver import Simulation

#: default relative residual of the discrete projection (``cleaning.discrete_tol``)
DISCRETE_TOL = 1.0e-3


def conjugate_residual(res: np.ndarray, apply, dots, tol: float, maxiter: int) -> tuple[np.ndarray, int, float]:
    """Conjugate residuals for A x = res from x = 0, A self-adjoint positive semi-definite in the
    inner product of ``dots`` (a list of (a, b) pairs -> their global dot products, one
    reduction), ``apply(x)`` = A x (collective).  Unlike conjugate gradients (which minimise the
    error's A-norm, so that the residual itself can jump by orders of magnitude when A has tiny
    eigenvalues: the lattice's near-null modes of D*), each iterate minimises |res - A x| over the
    Krylov space, so the residual falls monotonically.  Stops at |res - A x| <= tol |res| or
    after maxiter iterations; returns (x, iterations, final relative residual)."""
    x = np.zeros_like(res)
    r0 = np.sqrt(dots([(res, res)])[0])
    if r0 == 0.0:
        return x, 0, 0.0
    r = res.copy()
    ar = apply(r)
    d, ad = r.copy(), ar.copy()
    rar, rr = dots([(r, ar), (r, r)])
    it = 0
    while np.sqrt(rr) > tol * r0 and it < maxiter:
        adad = dots([(ad, ad)])[0]
        if not (adad > 0.0 and rar > 0.0):
            break
        alpha = rar / adad
        x += alpha * d
        r -= alpha * ad
        ar = apply(r)
        rar_new, rr = dots([(r, ar), (r, r)])
        beta = rar_new / rar
        d = r + beta * d
        ad = ar + beta * ad
        rar = rar_new
        it += 1
    return x, it, float(np.sqrt(rr) / r0)


class NoCleaning(PhysicsModule):
    kind: ClassVar[str] = "cleaning"
    SECTION: ClassVar[str] = "cleaning"


class PoissonCleaning(PhysicsModule):
    """The Poisson projection (module docstring)."""

    kind: ClassVar[str] = "cleaning"
    choice: ClassVar[str] = "poisson"
    SECTION: ClassVar[str] = "cleaning"
    MONITORS: ClassVar[tuple[str, ...]] = ("cleanings", "cleaning_energy", "cleaning_iterations",
                                           "cleaning_residual")
    SCHEMA: ClassVar[dict[str, Key]] = {
        "every": Key(int, 0, "apply the projection at each tree rebuild (0) or every N steps", lo=0),
        "theta": Key(float, 0.5, "opening angle of the tree walk (a node is accepted when l/d < theta; "
                     "0: direct summation)", lo=0.0),
        "order": Key(int, 2, "multipole order: 1 monopole + dipole, 2 quadrupole", lo=1, hi=2),
        "softening": Key(float, 1.0, "spline support of a charge in units of its kernel support h",
                         lo=0.0, lo_open=True),
        "mesh": Key(int, 4, "periodic boxes: cells of the Ewald-remainder mesh per smallest box side",
                    lo=2, hi=64),
        "ngroup": Key(int, DEFAULT_NGROUP, "targets per walk group (1: every target walks alone, "
                      "bit-identical for any number of ranks)", lo=1, hi=256),
        "passes": Key(int, 1, "projections per application, each with div b refitted", lo=1, hi=10),
        "discrete_iterations": Key(int, 0, "after the tree projection, at most this many conjugate-residual "
                                   "iterations of the discrete projection D(b + D* mu) = 0 onto the conservative "
                                   "form's divergence-free fields (0: the tree projection alone, sec. 3.3)",
                                   lo=0, hi=100000),
        "discrete_tol": Key(float, DISCRETE_TOL, "the discrete projection stops when the volume-weighted 2-norm "
                            "of the fitted div b is this fraction of its value after the tree projection",
                            lo=0.0, lo_open=True, hi=1.0),
    }

    @classmethod
    def scene_defect(cls, data) -> tuple[str, str] | None:
        if not data["physics"]["mhd"]:
            return ("physics.cleaning", "physics.cleaning = 'poisson' needs physics.mhd = true")
        if int(data["domain"]["dim"]) != 3:
            return ("physics.cleaning", f"physics.cleaning = 'poisson' needs domain.dim = 3, got "
                    f"{data['domain']['dim']}")
        per = list(data["domain"]["periodic"])
        if any(per) and not all(per):
            return ("physics.cleaning", "physics.cleaning = 'poisson' needs domain.periodic all true or "
                    "all false (no mixed boundaries)")
        if data["scheme"]["name"] != "gpm":
            return ("physics.cleaning", "physics.cleaning = 'poisson' needs scheme.name = 'gpm' (the "
                    "fitted div b)")
        c, sc = data["cleaning"], data["scheme"]
        if int(c["discrete_iterations"]) > 0 and (sc["form"] != "conservative" or sc["balance"]):
            return ("cleaning.discrete_iterations", f"cleaning.discrete_iterations = {c['discrete_iterations']} "
                    f"needs scheme.form = 'conservative' without scheme.balance (the projection is onto that "
                    f"form's fitted divergence), got form {sc['form']!r}, balance {sc['balance']}")
        if int(c["discrete_iterations"]) == 0 and float(c["discrete_tol"]) != DISCRETE_TOL:
            return ("cleaning.discrete_tol", f"cleaning.discrete_tol = {c['discrete_tol']} has no effect with "
                    f"cleaning.discrete_iterations = 0; leave it out or set discrete_iterations")
        return None

    def __init__(self, scene=None):
        super().__init__(scene)
        self._cache = cl.PeriodicGreen()

    def fields(self, ndim: int) -> list[Field]:
        return [Field("clean_de", ghost=False, doc="magnetic energy removed by the cleaning (cumulative)")]

    def terms(self, ndim: int, periodic: np.ndarray) -> list[Term]:
        return [Term("cleaning", "energy", lambda p: p.clean_de[: p.nloc])]

    # ---------------------------------------------------------------- schedule
    def due(self, sim: "Simulation", rebuilt: bool) -> bool:
        every = int(self.cfg["every"])
        if every == 0:
            return rebuilt
        return sim.counters.steps > 0 and sim.counters.steps % every == 0

    def start_step(self, sim: "Simulation", rebuilt: bool) -> None:
        if self.due(sim, rebuilt):
            self.apply(sim)

    # ---------------------------------------------------------------- the projection
    def sources(self, sim: "Simulation", q: np.ndarray, eps: np.ndarray):
        """(pos (3, N), q (N,), eps (N,)) of all particles sorted by ID (replicated on every rank)."""
        p, n, comm = sim.p, sim.p.nloc, sim.comm
        cols = np.vstack([p.pos[:, :n], q[None, :], eps[None, :], p.ids[:n].astype(np.float64)[None, :]])
        if comm.size > 1:
            cols = comm.allgatherv(cols)
        order = np.argsort(cols[5], kind="stable")
        cols = cols[:, order]
        return np.asfortranarray(cols[:3]), np.ascontiguousarray(cols[3]), np.ascontiguousarray(cols[4])

    def charges(self, sim: "Simulation", divb: np.ndarray) -> np.ndarray:
        """q = div b V, less V times the mean divergence in a periodic box (zero net charge)."""
        from gpmtree.parallel.reduce import exact_sum

        p, n = sim.p, sim.p.nloc
        vol = p.mass[:n] / p.rho[:n]
        q = divb * vol
        if np.any(sim.periodic):
            q = q - vol * (exact_sum(sim.comm, q) / exact_sum(sim.comm, vol))
        return q

    def project(self, sim: "Simulation", divb: np.ndarray) -> np.ndarray:
        """grad Phi (3, nloc) at the local particles for the local fitted divergence divb."""
        c = self.cfg
        p, n = sim.p, sim.p.nloc
        eps = float(c["softening"]) * p.h[:n] / SPLINE_H_PER_EPS
        q = self.charges(sim, divb)
        src, qs, es = self.sources(sim, q, eps)
        periodic = bool(np.all(sim.periodic))
        return cl.grad_phi(src, qs, es, np.asfortranarray(p.pos[:, :n]), np.ascontiguousarray(eps),
                           box=sim.box if periodic else None, origin=sim.origin if periodic else None,
                           theta=float(c["theta"]), order=int(c["order"]), ngroup=int(c["ngroup"]),
                           mesh=int(c["mesh"]), cache=self._cache)

    def fitted_divb(self, sim: "Simulation") -> np.ndarray:
        """The GPM fit's div b of the current field (scheme's order and weight; ghosts refreshed)."""
        from gpmtree import kernels

        p = sim.p
        p.refresh_ghosts(("b",))
        fit = kernels.gpm_fit(int(sim.scheme.order), p.pos, p.mass, p.h, np.asfortranarray(p.b),
                              sim.nl.offsets, sim.nl.indices, weight=sim.scene["scheme"]["weight"])
        grad = np.asarray(fit.grad)          # (ndim, nf = ndim, nloc): d_d b_e
        return np.einsum("ddi->i", grad[:, : p.ndim, :])

    def apply(self, sim: "Simulation") -> None:
        """One application: ``passes`` projections of the local b (collective)."""
        t0 = time.perf_counter()
        p, n = sim.p, sim.p.nloc
        vol = p.mass[:n] / p.rho[:n]
        e0 = vol * np.sum(p.b[:, :n] ** 2, axis=0) / (2.0 * FOUR_PI)
        # the last evaluation's div b; with individual time steps most particles were not
        # evaluated at the current state: the divergence of the current field, fitted now
        divb = np.array(p.divb, dtype=np.float64) if sim.bins is None else self.fitted_divb(sim)
        for k in range(int(self.cfg["passes"])):
            if k > 0:
                divb = self.fitted_divb(sim)
            self._shift(sim, self.project(sim, divb))
        if int(self.cfg["discrete_iterations"]) > 0:
            self._shift(sim, self.discrete_correction(sim))
        p.clean_de[:n] += e0 - vol * np.sum(p.b[:, :n] ** 2, axis=0) / (2.0 * FOUR_PI)
        sim.counters.cleanings += 1
        w = sim.counters.wall
        w["cleaning"] = w.get("cleaning", 0.0) + time.perf_counter() - t0

    @staticmethod
    def _shift(sim: "Simulation", delta: np.ndarray) -> None:
        """b += delta at the local particles; with individual time steps the field at the start
        of each particle's step jumps too, so that its prediction b_0 + (t - t0) db stays the new
        field."""
        n = sim.p.nloc
        sim.p.b[:, :n] += delta
        if sim.bins is not None:
            sim.p.b_0[:, :n] += delta

    def discrete_correction(self, sim: "Simulation") -> np.ndarray:
        """D* mu (ndim, nloc) with D D* mu = -D b (module docstring), from the current positions,
        lists and field (collective)."""
        from gpmtree.parallel.reduce import exact_sums

        p, nl, n, comm = sim.p, sim.nl, sim.p.nloc, sim.comm
        scheme = sim.scheme
        scheme.make_operators(p, nl, refresh=("b",))   # the last evaluation's are stale after a rebuild
        gkj, ajk, gsum = kernels.gpm_pair_vectors(int(scheme.order), p.pos, p.mass, p.rho, p.h, scheme.operators(p),
                                                  nl.offsets, nl.indices, weight=scheme.weight)
        vol = p.mass[:n] / p.rho[:n]

        def full(a: np.ndarray) -> np.ndarray:
            """a (c, nloc) or (nloc,) with its ghosts' values appended (c, ntot) / (ntot,)."""
            if p.halo is None:
                return np.asfortranarray(a)
            got = p.halo.exchange([a])
            return np.asfortranarray(np.concatenate([a, got[0] if a.ndim == 1 else got], axis=-1))

        def dots(pairs):
            return [float(x) for x in exact_sums(comm, [np.ascontiguousarray((vol * np.sum(
                np.atleast_2d(a) * np.atleast_2d(b), axis=0))) for a, b in pairs])]

        def apply(x: np.ndarray) -> np.ndarray:
            w = kernels.gpm_pair_adjoint(ajk, gsum, full(x), nl.offsets, nl.indices)
            return kernels.gpm_pair_divergence(gkj, full(w), nl.offsets, nl.indices)

        res = -kernels.gpm_pair_divergence(gkj, np.asfortranarray(p.b), nl.offsets, nl.indices)
        mu, it, rel = conjugate_residual(res, apply, dots, tol=float(self.cfg["discrete_tol"]),
                                         maxiter=int(self.cfg["discrete_iterations"]))
        sim.counters.cleaning_iterations += it
        sim.counters.cleaning_residual = max(sim.counters.cleaning_residual, float(rel))
        return kernels.gpm_pair_adjoint(ajk, gsum, full(mu), nl.offsets, nl.indices)

    def monitor(self, sim: "Simulation") -> dict[str, float]:
        from gpmtree.parallel.reduce import exact_sum

        p, c = sim.p, sim.counters   # the counters are the run state's: a restart continues them
        return {"cleanings": float(c.cleanings), "cleaning_energy": exact_sum(sim.comm, p.clean_de[: p.nloc]),
                "cleaning_iterations": float(c.cleaning_iterations), "cleaning_residual": c.cleaning_residual}

