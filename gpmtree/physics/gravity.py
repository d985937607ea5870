"""Gravity as a physics module (issue "Gravity and collapse"): "none", "external", "self".

``physics.gravity`` selects the implementation; its keys live in the scene section
``[gravity]``.  Both active implementations

* add the gravitational acceleration to the store's ``acc`` in ``add_rates`` (after the
  scheme's rates), and keep the gravitational part alone in the field ``gacc`` (snapshot
  ``/PartType0/Acceleration``, ndim components) and the potential in ``pot`` (snapshot
  ``/PartType0/Potential``), both of the last force evaluation (kdk: at the drifted positions,
  which are the step's final ones);
* add a potential-energy term (kind "energy", so it joins the total energy of
  gpmtree.diagnostics): ``m Phi`` for an external field, ``m Phi / 2`` for self-gravity (every
  pair counted once);
* limit the step as GADGET-2 does (Springel 2005 eq. 34): dt_i = sqrt(2 eta eps_i / |g_i|),
  with g the gravitational acceleration alone (the hydrodynamics has its CFL) and eps_i the
  particle's kernel support h_i for an external field, its softening length for self-gravity.

External potentials (gpmtree.gravity, fortran/gravity.f90), G from ``gravity.G`` (code units,
default 1): ``point_mass`` the smoothed point mass of Maron & Howes (2003) eq. 19,
a = -G M / r^2 (1 - exp(-(r/r0)^3)) r_hat with Phi(inf) = 0; ``uniform`` a = g (a constant
vector, Phi = -g.x); ``harmonic`` a = -omega^2 (x - centre), Phi = omega^2 |x - centre|^2 / 2
(G does not enter the last two).  No tree walk.  In 1-D and 2-D the positions are the plane
z = 0 (y = 0) of the 3-D field, so ``centre`` and ``g`` have domain.dim components.  In a
periodic box the centred potentials use the minimum image of x - centre along the periodic axes
(Phi is then periodic and continuous; its gradient turns at the faces half a box from the
centre, where it is weakest); ``uniform`` is the same force everywhere, but its Phi = -g.x
jumps by g.L when a particle wraps along g (the potential energy term then jumps too).

Self-gravity (:class:`SelfGravity`): Barnes-Hut on an octree of all particles (quadrupole
order, geometric or GADGET-2 relative opening, spline softening fixed or from h; 3-D only).
Across ranks the sources are *replicated*: every evaluation allgathers each particle's position,
mass and softening (5 numbers), every rank builds the tree of all N particles (its own first)
and walks it for its own particles only.  So a rank sees all the remote mass exactly: the only
error is the opening criterion's, and -n 2 differs from -n 1 only because the walk groups a
rank's own targets (the accepted nodes differ by the grouping; with theta -> 0 both are the
direct sum, equal to round-off).  Cost: O(N) memory and communication per rank per evaluation
and an O(N log N) tree build per rank (the walk, the expensive part, is divided among the
ranks); fine to ~1e6-1e7 particles, beyond which a locally essential tree (remote top nodes
as pseudo-particles) is the scalable replacement.  No variable-softening correction term (it
needs dh/drho, which the neighbour-count h of gpmtree does not define smoothly).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from gpmtree import gravity as grav
from gpmtree.diagnostics import Term
from gpmtree.errors import InputError
from gpmtree.ghosts import minimum_image
from gpmtree.keys import LIST_FLOAT, Key, PerDim
from gpmtree.particles import VECTOR, Field
from gpmtree.physics.base import PhysicsModule

if TYPE_CHECKING:
    from gpmtree.driver import Simulation
    from gpmtree.particles import Particles

#: the keys every active implementation has
_COMMON: dict[str, Key] = {
    "G": Key(float, 1.0, "gravitational constant in code units", lo=0.0, lo_open=True),
    "eta": Key(float, 0.025, "accuracy of the gravitational step dt = sqrt(2 eta eps / |g|) "
               "(GADGET-2's ErrTolIntAccuracy)", lo=0.0, lo_open=True),
}


def pad3(pos: np.ndarray) -> np.ndarray:
    """Positions (ndim, n) as (3, n) Fortran-ordered, zero beyond ndim (the plane z = 0)."""
    ndim, n = pos.shape
    if ndim == 3:
        return np.asfortranarray(pos, dtype=np.float64)
    out = np.zeros((3, n), dtype=np.float64, order="F")
    out[:ndim] = pos
    return out


def step_limit(sim: "Simulation", length: np.ndarray, eta: float) -> float:
    """min_i sqrt(2 eta length_i / |g_i|) over all ranks (inf where g = 0)."""
    p, n = sim.p, sim.p.nloc
    g = np.sqrt(np.sum(p.gacc[:, :n] ** 2, axis=0))
    with np.errstate(divide="ignore"):
        dt = np.sqrt(2.0 * eta * length[:n] / g)
    return -sim.comm.allreduce_max(-float(np.min(dt, initial=np.inf)))


class NoGravity(PhysicsModule):
    kind: ClassVar[str] = "gravity"
    SECTION: ClassVar[str] = "gravity"


class _Gravity(PhysicsModule, ABC):
    """What the external and the self-gravity share: fields, rates, step limit."""

    kind: ClassVar[str] = "gravity"
    SECTION: ClassVar[str] = "gravity"
    #: factor of the potential-energy term: 1 (external), 1/2 (self: pairs counted once)
    energy_factor: ClassVar[float] = 1.0
    per_particle_step: ClassVar[bool] = True

    def fields(self, ndim: int) -> list[Field]:
        # local only (ghosts never need them); checkpointed, so that a restart's energy term
        # and the relative opening criterion's |a_old| are those of the run
        return [
            Field("gacc", VECTOR, ghost=False, snapshot="Acceleration", record=True,
                  doc="gravitational acceleration (part of acc), last evaluation"),
            Field("pot", ghost=False, snapshot="Potential", record=True,
                  doc="gravitational potential Phi per unit mass, last evaluation"),
            # |acc| / |gacc|: at rest, |grad P / rho + grad Phi| / |grad Phi|, 0 in hydrostatic
            # equilibrium (problems read it from the output records)
            Field("gbalance", ghost=False, record=True,
                  doc="hydrostatic imbalance |a_total| / |a_grav| at the last evaluation"),
        ]

    def terms(self, ndim: int, periodic: np.ndarray) -> list[Term]:
        f = self.energy_factor
        return [Term("potential", "energy", lambda p: f * p.mass[: p.nloc] * p.pot[: p.nloc])]

    @abstractmethod
    def field(self, sim: "Simulation", rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Gravitational acceleration (ndim, m) and potential (m,) of the local particles (m =
        nloc) or of the local particles rows (m = rows.size)."""

    def add_rates(self, sim: "Simulation") -> None:
        import time

        t0 = time.perf_counter()
        p, rows, sel = sim.p, sim.eval_rows, sim.evaluated
        acc, pot = self.field(sim, rows)
        p.gacc[:, sel] = acc
        p.pot[sel] = pot
        p.acc[:, sel] += acc
        g = np.sqrt(np.sum(acc * acc, axis=0))
        a = np.sqrt(np.sum(p.acc[:, sel] ** 2, axis=0))
        p.gbalance[sel] = np.divide(a, g, out=np.zeros_like(a), where=g > 0.0)
        w = sim.counters.wall   # metrics.json wall_breakdown_s["gravity"] (part of "rates")
        w["gravity"] = w.get("gravity", 0.0) + time.perf_counter() - t0

    def softening_length(self, p: "Particles") -> np.ndarray:
        return p.h

    def timestep(self, sim: "Simulation") -> float:
        return step_limit(sim, self.softening_length(sim.p), float(self.cfg["eta"]))

    def particle_timestep(self, sim: "Simulation", rows: np.ndarray) -> np.ndarray:
        p = sim.p
        g = np.sqrt(np.sum(p.gacc[:, rows] ** 2, axis=0))
        with np.errstate(divide="ignore"):
            return np.sqrt(2.0 * float(self.cfg["eta"]) * self.softening_length(p)[rows] / g)


class ExternalGravity(_Gravity):
    """A fixed external potential (module docstring); no tree walk."""

    choice: ClassVar[str] = "external"
    SCHEMA: ClassVar[dict[str, Key]] = {
        **_COMMON,
        "potential": Key(str, "point_mass", "external potential: eq. 19's smoothed point mass, a "
                         "uniform field or a harmonic well",
                         choices=("point_mass", "uniform", "harmonic")),
        "mass": Key(float, 1.0, "point_mass: the mass M of eq. 19", lo=0.0),
        "r0": Key(float, 0.1, "point_mass: the smoothing radius r0 of eq. 19", lo=0.0, lo_open=True),
        "centre": Key(LIST_FLOAT, PerDim(0.0), "point_mass, harmonic: the centre", length="dim"),
        "g": Key(LIST_FLOAT, PerDim(0.0), "uniform: the acceleration vector g", length="dim"),
        "omega": Key(float, 1.0, "harmonic: the angular frequency omega", lo=0.0),
    }

    def __init__(self, scene=None):
        super().__init__(scene)
        self._box: np.ndarray | None = None     # the periodic lengths (0: open axis)
        if scene is None:
            return
        per = np.asarray(scene["domain"]["periodic"], dtype=bool)
        if per.any() and self.cfg["potential"] != "uniform":
            self._box = np.where(per, np.asarray(scene["domain"]["box"], dtype=float), 0.0)

    def minimum_image(self, pos: np.ndarray) -> np.ndarray:
        """Positions (ndim, n) with x - centre replaced by its minimum image along the periodic
        axes (the positions themselves in an open domain)."""
        if self._box is None:
            return pos
        c = np.reshape(np.asarray(self.cfg["centre"], dtype=float), (-1, 1))
        return c + minimum_image(pos - c, self._box)

    def potential_at(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(acc (ndim, n), Phi (n,)) of the scene's potential at positions pos (ndim, n)
        (minimum images in a periodic box)."""
        c = self.cfg
        ndim = pos.shape[0]
        x = pad3(self.minimum_image(pos))
        kind = c["potential"]
        if kind == "point_mass":
            acc, pot = grav.external_point_mass(x, float(c["G"]) * float(c["mass"]), float(c["r0"]),
                                                pad3(np.reshape(c["centre"], (ndim, 1)))[:, 0])
        elif kind == "uniform":
            acc, pot = grav.external_uniform(x, pad3(np.reshape(c["g"], (ndim, 1)))[:, 0])
        else:
            acc, pot = grav.external_harmonic(x, float(c["omega"]),
                                              pad3(np.reshape(c["centre"], (ndim, 1)))[:, 0])
        return acc[:ndim], pot

    def field(self, sim: "Simulation", rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        p = sim.p
        return self.potential_at(p.pos[:, : p.nloc] if rows is None else p.pos[:, rows])


class SelfGravity(_Gravity):
    """Barnes-Hut self-gravity with replicated sources (module docstring)."""

    choice: ClassVar[str] = "self"
    energy_factor: ClassVar[float] = 0.5
    MONITORS: ClassVar[tuple[str, ...]] = ("interactions_mean",)
    SCHEMA: ClassVar[dict[str, Key]] = {
        **_COMMON,
        "theta": Key(float, 0.5, "geometric opening angle (a node is accepted when l/d < theta; "
                     "0: direct summation)", lo=0.0),
        "criterion": Key(str, "geometric", "node opening: geometric (theta) or GADGET-2's relative "
                         "criterion G M l^2 / d^4 <= alpha |a_old| (geometric on the first step)",
                         choices=("geometric", "relative")),
        "alpha": Key(float, 0.005, "relative criterion's force accuracy alpha", lo=0.0, lo_open=True),
        "order": Key(int, 2, "multipole order: 1 monopole (+ dipole), 2 quadrupole", lo=1, hi=2),
        "softening": Key(str, "fixed", "spline softening: a fixed Plummer-equivalent eps, or "
                         "eps_i = h_i / 2.8 (the spline's support equals the kernel support h)",
                         choices=("fixed", "h")),
        "eps": Key(float, 0.01, "fixed Plummer-equivalent softening length eps", lo=0.0),
        "walk": Key(str, "separate", "neighbour lists at tree rebuilds: from the hydro's own tree search "
                    "(separate) or from the gravity walk of that step (combined: sec. 3.4's one walk; "
                    "the same lists and forces bit for bit; global time steps only)",
                    choices=("separate", "combined")),
    }

    def __init__(self, scene=None):
        super().__init__(scene)
        self._tree = None
        self._built = -1                  # the run's rebuild count when the tree was built
        self._mp = None
        self._interactions = np.zeros(0)  # per local particle, of the last walk
        #: the combined walk's gravity, for the evaluation at the rebuild's positions:
        #: (rebuild count, this rank's positions then, GravityResult)
        self._cached: tuple | None = None
        self.combined_walks = 0            # rebuilds whose lists came from the gravity walk (this session)
        if scene is not None and self.cfg["walk"] == "combined" and scene["time"]["stepping"] != "global":
            raise InputError(f"{scene.path}: gravity.walk = 'combined' needs time.stepping = 'global' (the "
                             f"walk at a rebuild makes every particle's lists and gravity; with individual "
                             f"steps only the active ones' gravity is wanted), got "
                             f"{scene['time']['stepping']!r}")
        if scene is not None and int(scene["domain"]["dim"]) != 3:
            raise InputError(f"{scene.path}: physics.gravity = 'self' needs domain.dim = 3, got "
                             f"{scene['domain']['dim']}")
        if scene is not None and any(scene["domain"]["periodic"]):
            raise InputError(f"{scene.path}: physics.gravity = 'self' needs an open domain "
                             f"(domain.periodic all false): no Ewald summation")

    def softening_length(self, p: "Particles") -> np.ndarray:
        if self.cfg["softening"] == "h":
            return p.h[: p.nloc] / grav.SPLINE_H_PER_EPS
        return np.full(p.nloc, float(self.cfg["eps"]))

    def sources(self, sim: "Simulation", with_build: bool = False,
                extra: tuple[np.ndarray, ...] = ()) -> tuple[np.ndarray, ...]:
        """(pos (3, N), mass (N,), eps (N,)) of all particles, this rank's first (in storage
        order), then the other ranks' in rank order; with_build: and their positions at the
        run's last tree rebuild (3, N), the gravity tree's build positions; extra: more (nloc,)
        rows of the local particles, gathered in the same exchange, as (len(extra), N)."""
        p, n, comm = sim.p, sim.p.nloc, sim.comm
        rows = [p.pos[:, :n], p.mass[:n][None, :], self.softening_length(p)[None, :]]
        if with_build:
            rows.append(p.list_pos0)
        rows += [np.asarray(x, dtype=np.float64)[None, :] for x in extra]
        cols = np.vstack(rows)
        if comm.size > 1:
            every = comm.allgatherv(cols)
            off = np.concatenate([[0], np.cumsum(comm.allgather_counts(n))])
            r = comm.rank
            cols = np.hstack([every[:, off[r]:off[r + 1]], every[:, :off[r]], every[:, off[r + 1]:]])
        out = (np.asfortranarray(cols[:3]), np.ascontiguousarray(cols[3]), np.ascontiguousarray(cols[4]))
        nx = 8 if with_build else 5
        return out + ((np.asfortranarray(cols[5:8]),) if with_build else ()) + ((cols[nx:],) if extra else ())

    def _prepare_walk(self, sim: "Simulation", rebuilds: int,
                      extra: tuple[np.ndarray, ...] = ()) -> tuple[dict, np.ndarray | None]:
        """Sources, tree (built at the run's rebuild count `rebuilds` from that rebuild's
        positions, refitted between) and multipoles; returns the walk's keyword arguments and
        the sources' extra rows (sources(), None without)."""
        from gpmtree.tree import build_tree, refit_tree

        c = self.cfg
        n = sim.p.nloc
        # the tree is built at the run's tree rebuilds, from the positions of that rebuild (the
        # lists' reference positions, which checkpoints keep: a restart builds the same tree),
        # and between rebuilds its node boxes and multipoles follow the particles (sec. 3.4):
        # every node keeps its particles, the opening criterion uses their current extent
        fresh = self._tree is None or self._built != rebuilds
        got = self.sources(sim, with_build=fresh, extra=extra)
        pos, m, eps = got[:3]
        if fresh:
            self._tree = build_tree(got[3], np.zeros(pos.shape[1]), reuse=self._tree)
            self._built = rebuilds
        refit_tree(self._tree, pos)
        self._mp = grav.multipoles(self._tree, m, eps, reuse=self._mp)
        aold = None
        if c["criterion"] == "relative":
            aold = np.ascontiguousarray(np.sqrt(np.sum(sim.p.gacc[:, :n] ** 2, axis=0)))
        kw = {"G": float(c["G"]), "theta": float(c["theta"]), "criterion": str(c["criterion"]),
              "alpha": float(c["alpha"]), "aold": aold, "order": int(c["order"])}
        return kw, (got[-1] if extra else None)

    def walk_with_lists(self, sim: "Simulation", mode: str, skin: float):
        """Sec. 3.4's one walk, at a tree rebuild (gravity.walk = "combined"): the gravity tree of
        this rebuild, its walk for every local particle, and from the same walk their neighbour
        lists (search radius h (1 + skin), rows in the global-key order of
        gpmtree.neighbours.row_order) -- the lists build_neighbour_list makes, entry for entry.
        The gravity is kept for the evaluation at these positions.  Returns the NeighbourList
        (and records the build's positions and radii for the validity check, as that does)."""
        from gpmtree.neighbours import NeighbourList, row_order

        p = sim.p
        n = p.nloc
        rad = np.ascontiguousarray(p.h * (1.0 + skin))
        rebuilds = sim.counters.rebuilds + 1       # the count once this rebuild is done
        p.list_pos0 = p.pos[:, :n].copy(order="F")   # the tree's build positions (sources())
        # with the sources, every source's search radius and ID (IDs as float64: exact below 2^53)
        kw, cols = self._prepare_walk(sim, rebuilds, extra=(rad[:n], p.ids[:n].astype(np.float64)))
        srad = np.ascontiguousarray(cols[0])
        sids = cols[1].astype(np.int64)
        # the store index of each source (its own particles first; remote ones among the ghosts)
        store = np.full(sids.size, -1, dtype=np.int32)
        store[:n] = np.arange(n, dtype=np.int32)
        if p.nghost and sids.size > n:
            gid = p.ids[n:p.ntot].astype(np.int64)
            order = np.argsort(gid)
            at = np.clip(np.searchsorted(gid[order], sids[n:]), 0, max(gid.size - 1, 0))
            hit = gid[order][at] == sids[n:]
            store[n:][hit] = (n + order[at[hit]]).astype(np.int32)
        res, offsets, indices = grav.accelerations_and_lists(self._tree, self._mp, n, srad, mode, store,
                                                             row_order(p), **kw)
        self._cached = (rebuilds, p.pos[:, :n].copy(), res)
        self.combined_walks += 1
        p.list_radius = rad[:n].copy()
        return NeighbourList(offsets, indices.copy(), mode)

    def field(self, sim: "Simulation", rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        n = sim.p.nloc
        cached, self._cached = self._cached, None
        hit = (cached is not None and rows is None and cached[0] == sim.counters.rebuilds
               and np.array_equal(cached[1], sim.p.pos[:, :n]))
        # collective (the walk's allgather): every rank's own particles where they were walked
        if sim.comm.allreduce_min(float(hit)) > 0.0:
            res = cached[2]     # the combined walk of this rebuild, at these positions
        else:
            kw, _ = self._prepare_walk(sim, sim.counters.rebuilds)
            res = grav.accelerations(self._tree, self._mp, n, rows=rows, **kw)
        if self._interactions.size != n:
            self._interactions = np.zeros(n)
        sel = slice(None) if rows is None else rows      # the walk's targets (the others: zeros)
        self._interactions[sel] = res.interactions[sel]
        return (res.acc, res.pot) if rows is None else (res.acc[:, rows], res.pot[rows])

    def monitor(self, sim: "Simulation") -> dict[str, float]:
        """Mean interactions (particle-node + particle-particle) per particle of the last walk."""
        if self._interactions.size != sim.p.nloc:   # no walk yet in this session (a restart)
            return {"interactions_mean": float("nan")}
        return {"interactions_mean": sim.reducer.mean(self._interactions)}
