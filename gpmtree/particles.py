"""Particle storage: structure of arrays, owned in one place.

Layout: the first ``nloc`` entries of every array are this rank's particles, followed by
``ntot - nloc`` ghost copies (periodic images now; particles of other ranks with the MPI
decomposition).  Vectors are (ndim, n), Fortran-ordered (column i = particle i), so they pass
to the kernels without copies.  A 2-D run stores two components; fields of physics a scene
does not model (the magnetic field without MHD) are not allocated.

Evolved per particle (GPM): position, velocity, density (a particle property evolved by the
continuity equation, sec. 3.1 of Maron & Howes 2003), specific internal energy e; fixed: mass,
ID; smoothing length h (kernel support radius) is reset at tree rebuilds.  Pressure and sound
speed follow from the equation of state P = (gamma - 1) rho e (eq. 10).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def fvec(ndim: int, n: int) -> np.ndarray:
    return np.zeros((ndim, n), dtype=np.float64, order="F")


@dataclass
class Particles:
    ndim: int
    pos: np.ndarray  # (ndim, ntot)
    vel: np.ndarray  # (ndim, ntot)
    mass: np.ndarray  # (ntot,)
    rho: np.ndarray
    u: np.ndarray  # specific internal energy e
    h: np.ndarray  # kernel support radius
    ids: np.ndarray  # uint64, unique, from 1
    nloc: int
    # ghost bookkeeping: ghost k (stored at nloc + k) copies local ghost_src[k], shifted
    ghost_src: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    ghost_shift: np.ndarray | None = None  # (ndim, nghost)
    pres: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cs: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def ntot(self) -> int:
        return int(self.pos.shape[1])

    @property
    def nghost(self) -> int:
        return self.ntot - self.nloc

    @classmethod
    def from_arrays(cls, pos, vel, mass, rho, u, h, ids=None) -> "Particles":
        pos = np.asfortranarray(pos, dtype=np.float64)
        ndim, n = pos.shape
        if ids is None:
            ids = np.arange(1, n + 1, dtype=np.uint64)
        p = cls(ndim=ndim, pos=pos, vel=np.asfortranarray(vel, dtype=np.float64),
                mass=np.ascontiguousarray(mass, dtype=np.float64),
                rho=np.ascontiguousarray(rho, dtype=np.float64),
                u=np.ascontiguousarray(u, dtype=np.float64), h=np.ascontiguousarray(h, dtype=np.float64),
                ids=np.ascontiguousarray(ids, dtype=np.uint64), nloc=n)
        return p

    def local(self, name: str) -> np.ndarray:
        """View of a field restricted to the local particles."""
        a = getattr(self, name)
        return a[:, : self.nloc] if a.ndim == 2 else a[: self.nloc]

    def permute_local(self, perm: np.ndarray) -> None:
        """Reorder the local particles (ghosts are dropped; rebuild them afterwards)."""
        n = self.nloc
        self.pos = np.asfortranarray(self.pos[:, :n][:, perm])
        self.vel = np.asfortranarray(self.vel[:, :n][:, perm])
        for name in ("mass", "rho", "u", "h", "ids"):
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[:n][perm]))
        self.ghost_src = np.zeros(0, dtype=np.int64)
        self.ghost_shift = None

    def set_ghosts(self, src: np.ndarray, shift: np.ndarray) -> None:
        """Append ghost copies of local particles src, displaced by shift (ndim, nghost)."""
        n = self.nloc
        self.ghost_src = np.ascontiguousarray(src, dtype=np.int64)
        self.ghost_shift = np.asfortranarray(shift, dtype=np.float64)
        ng = src.size
        for name in ("pos", "vel"):
            a = getattr(self, name)[:, :n]
            b = np.empty((self.ndim, n + ng), dtype=np.float64, order="F")
            b[:, :n] = a
            setattr(self, name, b)
        for name in ("mass", "rho", "u", "h", "ids"):
            a = getattr(self, name)[:n]
            b = np.empty(n + ng, dtype=a.dtype)
            b[:n] = a
            setattr(self, name, b)
        self.refresh_ghosts()

    def refresh_ghosts(self, names: tuple[str, ...] = ("pos", "vel", "mass", "rho", "u", "h", "ids")) -> None:
        """Copy the fields of each ghost's source particle (positions shifted)."""
        n, src = self.nloc, self.ghost_src
        if src.size == 0:
            return
        for name in names:
            a = getattr(self, name)
            if a.ndim == 2:
                a[:, n:] = a[:, src]
                if name == "pos":
                    a[:, n:] += self.ghost_shift
            else:
                a[n:] = a[src]

    def eos(self, gamma: float) -> None:
        """P = (gamma - 1) rho e and c_s = sqrt(gamma P / rho) for all particles (eq. 10)."""
        self.pres = (gamma - 1.0) * self.rho * self.u
        self.cs = np.sqrt(gamma * self.pres / self.rho)
