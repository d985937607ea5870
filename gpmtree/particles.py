"""Particle storage: one store, structure of arrays, every field declared once in a registry.

Layout: the first ``nloc`` entries of every field with ghost storage are this rank's particles,
followed by ``ntot - nloc`` ghost copies (periodic images and particles of other ranks, filled
by the halo of gpmtree.parallel.domain).  Fields without ghost storage (the rates, the
neighbour lists' reference state) hold the ``nloc`` local entries only.  Vectors are
(ncomp, n), Fortran-ordered (column i = particle i), so they pass to the kernels without
copies; a "vector" field has ``ndim`` components (two in 2-D).  Fields of physics a scene does
not model (the magnetic field without MHD) are not declared, hence not allocated.

A :class:`Field` says, once, everything the code does with a per-particle quantity: its
components and dtype; which rate evolves it (the integrators advance every evolved field);
whether ghosts hold it (and whether the default refresh before every force evaluation sends
it, and whether positions get the periodic shift on the way); whether it moves with the
particle when particles are reordered or migrate between ranks; whether checkpoints carry it;
and under which GADGET name snapshots write it.  Permute, migrate, resize, refresh, snapshot,
checkpoint and gather all iterate over the registry, so adding a field is one declaration.

Evolved per particle (GPM): position, velocity, density (a particle property evolved by the
continuity equation, sec. 3.1 of Maron & Howes 2003; SPH sums it instead), specific internal
energy e; fixed: mass, ID; smoothing length h (kernel support radius) is reset at tree
rebuilds.  Pressure and sound speed follow from P = (gamma - 1) rho e (eq. 10).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

#: ``Field.ncomp`` of a vector with one component per spatial dimension
VECTOR = -1


@dataclass(frozen=True)
class Field:
    """Declaration of one per-particle quantity (see the module docstring)."""

    name: str
    ncomp: int = 1  # components; VECTOR: ndim; 1: a scalar stored as (n,)
    dtype: type = np.float64
    evolved_by: str | None = None  # the rate field that advances it (integrators)
    ghost: bool = True  # storage for ghost entries nloc..ntot
    refresh: bool = False  # sent to the ghosts by the default refresh before every evaluation
    shifted: bool = False  # gets the periodic image shift when sent to a ghost (positions)
    migrate: bool = True  # follows the particle when reordered or moved to another rank
    checkpoint: bool = True  # written to and read from checkpoints
    snapshot: str | None = None  # GADGET dataset name in snapshots (None: not written)
    record: bool = False  # copied into the output records (errors, plots)
    doc: str = ""

    def components(self, ndim: int) -> int:
        return ndim if self.ncomp == VECTOR else int(self.ncomp)

    def is_vector(self) -> bool:
        return self.ncomp != 1


def core_fields(evolves_density: bool = True) -> list[Field]:
    """The hydrodynamic fields every run has; ``evolves_density``: density is integrated from
    the continuity equation (GPM) rather than summed (SPH)."""
    return [
        Field("pos", VECTOR, evolved_by="vel", refresh=True, shifted=True, snapshot="Coordinates", record=True,
              doc="position"),
        Field("vel", VECTOR, evolved_by="acc", refresh=True, snapshot="Velocities", record=True, doc="velocity"),
        Field("mass", snapshot="Masses", record=True, doc="mass"),
        Field("rho", evolved_by="drho" if evolves_density else None, refresh=True, snapshot="Density",
              record=True, doc="density"),
        Field("u", evolved_by="du", refresh=True, snapshot="InternalEnergy", record=True,
              doc="specific internal energy e"),
        Field("h", snapshot="SmoothingLength", record=True, doc="kernel support radius"),
        Field("ids", dtype=np.uint64, snapshot="ParticleIDs", record=True, doc="unique particle ID, from 1"),
        # the equation of state at the last force evaluation (kdk's predicted state), which the
        # next time step reads: carried by the particle and the checkpoint like the rates
        Field("pres", snapshot="Pressure", record=True, doc="pressure (equation of state, all entries)"),
        Field("cs", doc="sound speed (equation of state, all entries)"),
        # right-hand sides at the current state (local only); kept across steps by kdk/euler
        Field("acc", VECTOR, ghost=False, doc="dv/dt"),
        *([Field("drho", ghost=False, doc="drho/dt")] if evolves_density else []),
        Field("du", ghost=False, doc="de/dt"),
        Field("snn", ghost=False, doc="distance to the nearest other particle (time step)"),
        Field("vrel", ghost=False, doc="speed relative to that particle (time step)"),
        Field("nneigh", dtype=np.int32, ghost=False, doc="neighbours inside h_i, self excluded"),
        # the neighbour lists' reference state (gpmtree.neighbours): positions and search radii
        # at the build, so that a restart can decide list validity exactly as the run would
        Field("list_pos0", VECTOR, ghost=False, doc="position at the last list build"),
        Field("list_radius", ghost=False, doc="search radius of the last list build"),
    ]


#: boundary particles that keep their initial state (declared only when a problem has them;
#: ``Setup.fixed``): 1 = fixed, 0 = evolved.  Moves with the particle; checkpointed.
FIXED = Field("fixed", dtype=np.int32, ghost=False, doc="1: a boundary particle held in its initial state")


class Registry:
    """The fields of one run, in declaration order."""

    def __init__(self, fields: Iterable[Field] = ()):
        self._fields: dict[str, Field] = {}
        for f in fields:
            self.declare(f)

    def declare(self, f: Field) -> Field:
        if f.name in self._fields:
            if self._fields[f.name] == f:
                return f
            raise ValueError(f"field {f.name!r} declared twice, differently")
        if f.shifted and not f.is_vector():
            raise ValueError(f"field {f.name!r}: only a vector can be shifted")
        self._fields[f.name] = f
        return f

    def __iter__(self) -> Iterator[Field]:
        return iter(self._fields.values())

    def __contains__(self, name: str) -> bool:
        return name in self._fields

    def __getitem__(self, name: str) -> Field:
        return self._fields[name]

    def names(self, **flags) -> tuple[str, ...]:
        """Names of the fields whose attributes equal ``flags`` (e.g. migrate=True)."""
        return tuple(f.name for f in self if all(getattr(f, k) == v for k, v in flags.items()))

    def evolved(self) -> tuple[tuple[str, str], ...]:
        """(field, rate) pairs advanced by the integrators, positions first."""
        return tuple((f.name, f.evolved_by) for f in self if f.evolved_by is not None)


class Particles:
    """The particle store: arrays of the registry's fields, local entries first, then ghosts.

    Fields are attributes (``p.pos``, ``p.rho``) and items (``p["pos"]``).  ``halo`` is the
    exchange (gpmtree.parallel.domain.Domain) that fills the ghost entries; None: no ghosts.
    """

    def __init__(self, ndim: int, registry: Registry, nloc: int, halo=None):
        object.__setattr__(self, "_arrays", {})
        self.ndim = int(ndim)
        self.registry = registry
        self.nloc = int(nloc)
        self._ntot = int(nloc)
        self.halo = halo
        for f in registry:
            self._arrays[f.name] = self._empty(f, nloc)

    # -------------------------------------------------------------- access
    def __getattr__(self, name: str) -> np.ndarray:
        arrays = self.__dict__.get("_arrays")
        if arrays is not None and name in arrays:
            return arrays[name]
        raise AttributeError(name)

    def __setattr__(self, name: str, value) -> None:
        if name in self.__dict__.get("_arrays", {}):
            self.set(name, value)
        else:
            object.__setattr__(self, name, value)

    def __getitem__(self, name: str) -> np.ndarray:
        return self._arrays[name]

    def set(self, name: str, value: np.ndarray) -> None:
        """Replace a field's array (checked for shape and dtype; made contiguous)."""
        f = self.registry[name]
        a = np.asarray(value)
        want = self._shape(f, self.length(f))
        if a.shape != want:
            raise ValueError(f"field {name!r}: shape {a.shape}, expected {want}")
        self._arrays[name] = np.asfortranarray(a, dtype=f.dtype) if f.is_vector() else \
            np.ascontiguousarray(a, dtype=f.dtype)

    def declare(self, f: Field) -> None:
        """Add a field to a live store (zero-filled)."""
        self.registry.declare(f)
        self._arrays[f.name] = self._empty(f, self.length(f))

    @property
    def ntot(self) -> int:
        return self._ntot

    @property
    def nghost(self) -> int:
        return self.ntot - self.nloc

    def length(self, f: Field) -> int:
        return self.ntot if f.ghost else self.nloc

    def _shape(self, f: Field, n: int) -> tuple[int, ...]:
        return (f.components(self.ndim), n) if f.is_vector() else (n,)

    def _empty(self, f: Field, n: int) -> np.ndarray:
        return np.zeros(self._shape(f, n), dtype=f.dtype, order="F")

    def local(self, name: str) -> np.ndarray:
        """View of a field restricted to the local particles."""
        a = self._arrays[name]
        return a[:, : self.nloc] if a.ndim == 2 else a[: self.nloc]

    # -------------------------------------------------------------- construction
    @classmethod
    def from_arrays(cls, pos, vel, mass, rho, u, h, ids=None, registry: Registry | None = None) -> Particles:
        pos = np.asfortranarray(pos, dtype=np.float64)
        ndim, n = pos.shape
        if ids is None:
            ids = np.arange(1, n + 1, dtype=np.uint64)
        p = cls(ndim, registry if registry is not None else Registry(core_fields()), n)
        for name, a in (("pos", pos), ("vel", vel), ("mass", mass), ("rho", rho), ("u", u), ("h", h),
                        ("ids", ids)):
            p.set(name, a)
        return p

    # -------------------------------------------------------------- reorder, migrate, ghosts
    def permute_local(self, perm: np.ndarray) -> None:
        """Reorder the local particles (ghosts are dropped; rebuild them afterwards); fields
        that do not migrate are left undefined (zero) and recomputed by their owners."""
        n = self.nloc
        for f in self.registry:
            if f.migrate:
                a = self.local(f.name)
                self._arrays[f.name] = np.asfortranarray(a[:, perm]) if a.ndim == 2 \
                    else np.ascontiguousarray(a[perm])
            else:
                self._arrays[f.name] = self._empty(f, n)
        self._ntot = n

    def local_columns(self) -> dict[str, np.ndarray]:
        """The local entries of every migrating field (views)."""
        return {name: self.local(name) for name in self.registry.names(migrate=True)}

    def replace_local(self, cols: dict[str, np.ndarray]) -> None:
        """New set of local particles (after migration or a restart); ghosts are dropped and
        fields that do not migrate are zeroed.  cols holds every migrating field."""
        n = int(cols["ids"].shape[-1])
        self.nloc = self._ntot = n
        for f in self.registry:
            if f.migrate and f.name in cols:
                self.set(f.name, cols[f.name])
            else:
                self._arrays[f.name] = self._empty(f, n)

    def resize_ghosts(self, nghost: int) -> None:
        """Make room for nghost ghosts after the local particles (their values undefined)."""
        n = self.nloc
        self._ntot = n + int(nghost)
        for f in self.registry:
            if not f.ghost:
                continue
            a = self.local(f.name)
            b = np.empty(self._shape(f, self._ntot), dtype=f.dtype, order="F")
            if b.ndim == 2:
                b[:, :n] = a
            else:
                b[:n] = a
            self._arrays[f.name] = b

    def refresh_ghosts(self, names: tuple[str, ...] | None = None) -> None:
        """Fill the ghosts' entries of the named fields (default: those with ``refresh``)
        from their owners; shifted fields get the periodic image shift."""
        if self.halo is None:  # the exchange is collective: every rank calls it
            return
        if names is None:
            names = self.registry.names(refresh=True)
        n = self.nloc
        fields = [self.registry[x] for x in names]
        if any(not f.ghost for f in fields):
            raise ValueError(f"fields without ghost storage cannot be refreshed: {names}")
        # the shifted field first (one exchange for all float fields), integer fields apart
        floats = sorted((f for f in fields if np.dtype(f.dtype) == np.float64), key=lambda f: not f.shifted)
        if sum(f.shifted for f in floats) > 1:
            raise ValueError("at most one shifted field per refresh")
        if floats:
            got = self.halo.exchange([self.local(f.name) for f in floats], shift_first=floats[0].shifted)
            row = 0
            for f in floats:
                a = self._arrays[f.name]
                k = f.components(self.ndim)
                if a.ndim == 2:
                    a[:, n:] = got[row: row + k]
                else:
                    a[n:] = got[row]
                row += k
        for f in fields:
            if np.dtype(f.dtype) != np.float64:
                self._arrays[f.name][n:] = self.halo.exchange([self.local(f.name)])[0]

    def eos(self, gamma: float, isothermal: bool = False) -> None:
        """P = (gamma - 1) rho e and c_s = sqrt(gamma P / rho) for all particles (eq. 10);
        isothermal (u = c^2/(gamma - 1) held by the driver, so P = rho c^2): c_s = sqrt(P / rho)."""
        self._arrays["pres"] = (gamma - 1.0) * self.rho * self.u
        self._arrays["cs"] = np.sqrt((1.0 if isothermal else gamma) * self.pres / self.rho)
