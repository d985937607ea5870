"""Particle storage: structure of arrays, owned in one place.

Layout: the first ``nloc`` entries of every array are this rank's particles, followed by
``ntot - nloc`` ghost copies (periodic images and particles of other ranks, filled by the halo
of gpmtree.parallel.domain).  Vectors are (ndim, n), Fortran-ordered (column i = particle i), so they pass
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
    # the halo (gpmtree.parallel.domain.Domain) that fills the ghost entries; None: no ghosts
    halo: object | None = None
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

    def replace_local(self, cols: dict[str, np.ndarray]) -> None:
        """New set of local particles (after migration); ghosts are dropped."""
        self.pos = np.asfortranarray(cols["pos"])
        self.vel = np.asfortranarray(cols["vel"])
        for name in ("mass", "rho", "u", "h", "ids"):
            setattr(self, name, np.ascontiguousarray(cols[name]))
        self.nloc = int(self.pos.shape[1])

    def local_columns(self) -> dict[str, np.ndarray]:
        n = self.nloc
        return {"pos": self.pos[:, :n], "vel": self.vel[:, :n], "mass": self.mass[:n], "rho": self.rho[:n],
                "u": self.u[:n], "h": self.h[:n], "ids": self.ids[:n]}

    def resize_ghosts(self, nghost: int) -> None:
        """Make room for nghost ghosts after the local particles (their values undefined)."""
        n = self.nloc
        for name in ("pos", "vel"):
            a = getattr(self, name)[:, :n]
            b = np.empty((self.ndim, n + nghost), dtype=np.float64, order="F")
            b[:, :n] = a
            setattr(self, name, b)
        for name in ("mass", "rho", "u", "h", "ids"):
            a = getattr(self, name)[:n]
            b = np.empty(n + nghost, dtype=a.dtype)
            b[:n] = a
            setattr(self, name, b)

    def refresh_ghosts(self, names: tuple[str, ...] = ("pos", "vel", "rho", "u")) -> None:
        """Fill the ghosts' fields from their owners (positions shifted by periodic images)."""
        if self.halo is None:  # the exchange is collective: every rank calls it
            return
        n = self.nloc
        names = tuple(sorted(names, key=lambda x: x != "pos"))  # positions first (shifted)
        floats = [x for x in names if x != "ids"]
        if floats:
            got = self.halo.exchange([getattr(self, x)[..., :n] for x in floats], shift_first=floats[0] == "pos")
            row = 0
            for x in floats:
                a = getattr(self, x)
                if a.ndim == 2:
                    a[:, n:] = got[row: row + self.ndim]
                    row += self.ndim
                else:
                    a[n:] = got[row]
                    row += 1
        if "ids" in names:
            self.ids[n:] = self.halo.exchange([self.ids[:n]])[0]

    def eos(self, gamma: float) -> None:
        """P = (gamma - 1) rho e and c_s = sqrt(gamma P / rho) for all particles (eq. 10)."""
        self.pres = (gamma - 1.0) * self.rho * self.u
        self.cs = np.sqrt(gamma * self.pres / self.rho)
