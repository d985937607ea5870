"""Poisson divergence cleaning of the magnetic field on the Barnes-Hut tree (issue 12; paper
sec. 3.3): the projection b <- b + grad Phi with lap Phi = -div b.

Method
    * Charges q_j = (div b)_j V_j, V_j = m_j / rho_j (div b the scheme's fitted divergence),
      smeared by the spline softening of gpmtree.gravity with support ``softening * h_j``.
    * Phi(x) = sum_j q_j g(|x - x_j|) / (4 pi) (g = 1/r beyond the softening, so lap Phi =
      -sum q_j delta_j, the discrete form of lap Phi = -div b), and grad Phi at the particles.
      In gravity's conventions (Phi_grav = -G sum w g, a = -grad Phi_grav) this is the
      acceleration of weights w = q with G = 1/(4 pi):  grad Phi = a  (tested).
    * Open boxes: the Barnes-Hut walk of gpmtree.gravity over the N charges (quadrupole order,
      dipole carried: signed weights; geometric opening angle theta).
    * Periodic boxes (all axes periodic): the periodic Green's function G_p (Ewald, with the
      k = 0 mode removed; fortran/ewald.f90) is split as
          G_p(r) = sum_{|n_d| <= k_d} g(|r + n L|) + K(r),
      the nearest images by the tree walk (k_d = 1, or more along a side thinner than the largest
      softening support s: k_d = ceil(s / L_d); the N charges and their shifted copies, 27 N
      sources for k = 1; targets the N originals) and the remainder K, which is smooth for
      |r_d| <= (k_d + 1) L_d (its singularities are the images |n_d| > k_d), by a mesh: the charges are assigned to the
      nodes of a grid of the box (cloud-in-cell, M_d cells per side, ``mesh`` cells per smallest
      side), convolved with grad K sampled at the node offsets (zero-padded FFT: a non-periodic
      convolution, since K is not periodic) and interpolated back (cloud-in-cell).  K is
      unsoftened: its images are all beyond every softening support (by the choice of k).
      The net charge is removed first (q_j -= V_j sum q / sum V; exact in the continuum, where
      the integral of div b over a periodic box vanishes), as G_p assumes a neutral box.
      Accuracy against a direct Ewald sum: tests/unit/test_cleaning.py.
    * MPI: the sources are replicated (all ranks gather position, charge, softening and ID of
      every particle, sort them by ID, build the same tree and mesh) and each rank evaluates its
      own particles.  With ``ngroup = 1`` every target walks the tree alone, so its result does
      not depend on the other targets: -n 2 gives the same bits as -n 1.  With larger groups
      (the default, as gravity) the accepted nodes depend on the grouping: -n 2 differs from
      -n 1 within the opening error (as gravity).

Units: b Gaussian (any units: the projection is linear), positions code units; Phi has units of
b times length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gpmtree import _kernels
from gpmtree import gravity as grav
from gpmtree.tree import _check, build_tree

__all__ = ["EwaldParameters", "FarMesh", "PeriodicGreen", "ewald_green", "ewald_parameters",
           "grad_phi", "grad_phi_direct_ewald", "image_depth", "image_shifts"]

FOUR_PI = 4.0 * math.pi
#: Ewald truncation: erfc(a r_c) and exp(-k_c^2 / 4 a^2) both below ~1e-12
_EWALD_X = 5.3


@dataclass(frozen=True)
class EwaldParameters:
    a: float
    nr: np.ndarray   # (3,) int32 real-space images per axis
    nk: np.ndarray   # (3,) int32 reciprocal modes per axis


def ewald_parameters(box, nsub=-1) -> EwaldParameters:
    """Splitting a and truncations for box (3,) with terms below ~1e-12 relative, the a of a
    geometric ladder that costs the fewest terms (real images x reciprocal modes)."""
    box = np.asarray(box, dtype=np.float64)
    best = None
    lmin, lmax = float(box.min()), float(box.max())
    for a in np.geomspace(0.5 / lmax, 40.0 / lmin, 60):
        rc, kc = _EWALD_X / a, 2.0 * _EWALD_X * a
        nr = np.maximum(np.ceil(rc / box).astype(np.int32) + 1, np.maximum(np.asarray(nsub), 0) + 1)
        nk = np.ceil(kc * box / (2.0 * math.pi)).astype(np.int32)
        cost = float(np.prod(2 * nr + 1) + np.prod(2 * nk + 1) / 2)
        if best is None or cost < best[0]:
            best = (cost, EwaldParameters(float(a), nr, nk))
    return best[1]


def ewald_green(r: np.ndarray, box, nsub=-1, par: EwaldParameters | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """G_p(r) of the periodic box (nsub = -1; lap G_p = -4 pi (delta - 1/V), G_p ~ 1/r at 0),
    or K = G_p - sum_{|n_d| <= nsub_d} 1/|r + n L| (nsub (3,) ints), and the gradient, at
    separations r (3, m)."""
    r = np.asfortranarray(r, dtype=np.float64)
    m = r.shape[1]
    box = np.ascontiguousarray(box, dtype=np.float64)
    nsub = np.broadcast_to(np.asarray(nsub, dtype=np.int32), (3,)).copy()
    par = par or ewald_parameters(box, nsub)
    phi = np.empty(m)
    gr = np.empty((3, m), order="F")
    ierr = _kernels.ewald_green_api(m=m, r=r, box=box, a=par.a, nr=par.nr, nk=par.nk, nsub=nsub,
                                    phi=phi, grad=gr)
    if ierr != 0:
        raise RuntimeError(f"ewald_green_api failed, ierr={ierr}")
    return phi, gr


def grad_phi_direct_ewald(pos: np.ndarray, q: np.ndarray, box, targets: np.ndarray) -> np.ndarray:
    """grad Phi (3, nt) at targets of Phi(x) = sum_j q_j G_p(x - x_j)/(4 pi) by the direct Ewald
    sum (unsoftened; a target must not coincide with a source).  O(N nt): for tests."""
    nt, n = targets.shape[1], pos.shape[1]
    sep = (targets[:, :, None] - pos[:, None, :]).reshape(3, nt * n)
    _, g = ewald_green(sep, box)
    return np.einsum("dtj,j->dt", g.reshape(3, nt, n), q) / FOUR_PI


def image_depth(box, support: float) -> np.ndarray:
    """k_d = max(1, ceil(support / L_d)): the tree's images per axis (module docstring)."""
    box = np.asarray(box, dtype=np.float64)
    return np.maximum(1, np.ceil(support / box * (1.0 + 1e-12))).astype(np.int32)


def image_shifts(box, depth=(1, 1, 1)) -> np.ndarray:
    """The shifts n L, |n_d| <= depth_d, (3, prod(2 depth + 1)), the zero shift first."""
    kx, ky, kz = (int(k) for k in depth)
    ns = [(0, 0, 0)] + [(i, j, k) for k in range(-kz, kz + 1) for j in range(-ky, ky + 1)
                        for i in range(-kx, kx + 1) if (i, j, k) != (0, 0, 0)]
    return (np.asarray(ns, dtype=np.float64) * np.asarray(box, dtype=np.float64)).T.copy()


@dataclass
class FarMesh:
    """The smooth remainder K = G_p - (the tree's images) on a mesh: grad K sampled at the node
    offsets of an (M+1)^3 node grid over the box, Fourier-transformed once (zero padding to
    2M + 2 per axis, so the circular convolution is the non-periodic one)."""

    box: np.ndarray
    depth: np.ndarray          # (3,) k_d: the images the tree sums
    cells: np.ndarray          # (3,) M_d
    spacing: np.ndarray        # (3,) L_d / M_d
    kernel_hat: list = field(default_factory=list)  # rfftn of the 3 components of grad K / 4 pi

    @classmethod
    def build(cls, box, cells_per_min_side: int, depth=(1, 1, 1)) -> "FarMesh":
        box = np.asarray(box, dtype=np.float64)
        depth = np.asarray(depth, dtype=np.int32)
        cells = np.maximum(2, np.rint(cells_per_min_side * box / box.min())).astype(int)
        dx = box / cells
        pad = 2 * cells + 2
        # offsets d = 0..M on each axis (K is even in each coordinate: an octant suffices)
        axes = [np.arange(c + 1) * s for c, s in zip(cells, dx)]
        gx, gy, gz = np.meshgrid(*axes, indexing="ij")
        sep = np.vstack([gx.ravel(), gy.ravel(), gz.ravel()])
        _, g = ewald_green(sep, box, nsub=depth)
        g = g.reshape(3, *[c + 1 for c in cells]) / FOUR_PI
        hats = []
        for d in range(3):
            full = np.zeros(tuple(pad))
            oct_ = g[d]
            # place the octant at offsets +-i, +-j, +-k with the component's parity (odd in d)
            for sx in (1, -1):
                for sy in (1, -1):
                    for sz in (1, -1):
                        sign = (sx, sy, sz)[d]
                        ix = (sx * np.arange(cells[0] + 1)) % pad[0]
                        iy = (sy * np.arange(cells[1] + 1)) % pad[1]
                        iz = (sz * np.arange(cells[2] + 1)) % pad[2]
                        full[np.ix_(ix, iy, iz)] = sign * oct_
            hats.append(np.fft.rfftn(full))
        return cls(box, depth, cells, dx, hats)

    def _cic(self, x: np.ndarray):
        """Node indices (3, n) of the lower corner and fractions (3, n) for positions x (3, n)
        relative to the box origin, in [0, L]."""
        u = x / self.spacing[:, None]
        i = np.clip(np.floor(u).astype(np.int64), 0, self.cells[:, None] - 1)
        return i, u - i

    def grad(self, src: np.ndarray, q: np.ndarray, tgt: np.ndarray) -> np.ndarray:
        """sum_j q_j grad K(x_t - x_j) / 4 pi at targets tgt (3, nt) from sources src (3, n)
        (positions relative to the origin, inside the box), through the mesh: (3, nt)."""
        pad = 2 * self.cells + 2
        rho = np.zeros(tuple(pad))
        i, f = self._cic(src)
        for c in range(8):
            o = [(c >> d) & 1 for d in range(3)]
            w = q * np.prod([f[d] if o[d] else 1.0 - f[d] for d in range(3)], axis=0)
            np.add.at(rho, (i[0] + o[0], i[1] + o[1], i[2] + o[2]), w)
        rho_hat = np.fft.rfftn(rho)
        out = np.zeros((3, tgt.shape[1]))
        i, f = self._cic(tgt)
        for d in range(3):
            field_ = np.fft.irfftn(rho_hat * self.kernel_hat[d], s=tuple(pad), axes=(0, 1, 2))
            for c in range(8):
                o = [(c >> e) & 1 for e in range(3)]
                w = np.prod([f[e] if o[e] else 1.0 - f[e] for e in range(3)], axis=0)
                out[d] += w * field_[i[0] + o[0], i[1] + o[1], i[2] + o[2]]
        return out


@dataclass
class PeriodicGreen:
    """What a periodic box's solve keeps between applications (the far mesh and the trees)."""

    mesh: FarMesh | None = None
    tree: object = None
    mp: object = None
    interactions: np.ndarray = field(default_factory=lambda: np.zeros(0))


def grad_phi(src: np.ndarray, q: np.ndarray, eps: np.ndarray, tgt: np.ndarray, eps_t: np.ndarray,
             box=None, origin=None, theta: float = 0.5, order: int = 2, ngroup: int = grav.DEFAULT_NGROUP,
             mesh: int = 4, cache: PeriodicGreen | None = None) -> np.ndarray:
    """grad Phi (3, nt) at targets tgt (3, nt) of Phi(x) = sum_j q_j g(|x - x_j|) / (4 pi) with
    the spline softening of gpmtree.gravity (Plummer-equivalent eps (n,) of the sources, eps_t
    (nt,) of the targets; a pair uses the larger support), from sources src (3, n) with charges
    q (n,).  A target at a source's position feels no force from it (dx = 0).

    box None: open boundaries (the tree walk over the N sources).  box (3,) with origin (3,):
    the periodic Green's function of the box (module docstring; the charges should sum to
    zero).  theta, order, ngroup: the walk's (gpmtree.gravity.accelerations_at).  mesh: far-mesh
    cells per smallest box side.  cache: a PeriodicGreen reused between calls (same box)."""
    _check(src, np.float64, "src", (3, None))
    _check(tgt, np.float64, "tgt", (3, None))
    cache = cache if cache is not None else PeriodicGreen()
    G = 1.0 / FOUR_PI
    if box is None:
        s, w, e = src, q, eps
    else:
        box = np.asarray(box, dtype=np.float64)
        origin = np.asarray(origin, dtype=np.float64)
        depth = image_depth(box, grav.SPLINE_H_PER_EPS * max(float(np.max(eps, initial=0.0)),
                                                             float(np.max(eps_t, initial=0.0))))
        if cache.mesh is None or not np.array_equal(cache.mesh.box, box) or \
                cache.mesh.cells.min() != mesh or not np.array_equal(cache.mesh.depth, depth):
            cache.mesh = FarMesh.build(box, mesh, depth)
        src = np.mod(src - origin[:, None], box[:, None])     # inside [0, L) (the mesh's frame)
        tgt = np.mod(tgt - origin[:, None], box[:, None])
        src = np.where(src >= box[:, None], 0.0, src)         # mod can round up to L
        tgt = np.where(tgt >= box[:, None], 0.0, tgt)
        sh = image_shifts(box, depth)
        s = np.asfortranarray((src[:, None, :] + sh[:, :, None]).reshape(3, -1))
        w = np.tile(q, sh.shape[1])
        e = np.tile(eps, sh.shape[1])
        tgt = np.asfortranarray(tgt)
    cache.tree = build_tree(np.asfortranarray(s), np.zeros(s.shape[1]), reuse=cache.tree)
    cache.mp = grav.multipoles(cache.tree, np.ascontiguousarray(w), np.ascontiguousarray(e), reuse=cache.mp)
    res = grav.accelerations_at(cache.tree, cache.mp, np.asfortranarray(tgt), np.ascontiguousarray(eps_t),
                                G=G, theta=theta, order=order, ngroup=ngroup)
    cache.interactions = res.interactions.astype(np.float64)
    out = res.acc
    if box is not None:
        out = out + cache.mesh.grad(src, q, tgt)
    return out
