"""Domain decomposition along the Morton curve, particle migration, and the ghost halo.

Decomposition (at every tree rebuild): particles get Morton keys in the global domain cube
(the same curve the tree sorts by); rank r owns the contiguous key range
[s_{r-1}, s_r).  The splitters s_r are found by a bisection on the key, each step one
allreduce of the cost below the candidate keys, so that every rank holds an equal share of
the measured cost (the length of each particle's neighbour-list row: the work of its force
loop), not of the particle count.  Migration moves every per-particle column with buffer
collectives (Alltoallv on numpy arrays; no pickling).

Halo (ghosts): each rank publishes the bounding boxes of up to ``NBOX`` consecutive chunks of
its curve-ordered particles (compact cells of the curve).  A particle, or any of its periodic
images, is sent to rank r (itself included, for images) when it lies within ``reach`` of one
of r's boxes: a ghost within R_i <= reach of a local particle i is always within reach of
i's box, so the halo is exact.  The plan (indices, shifts, counts) is kept until the next
rebuild; ghost fields are refreshed through it before every force evaluation (``refresh``).
This also gives periodic images of boxes thinner than 2h (shifts up to ceil(reach/L)).
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import numpy as np

from gpmtree.parallel.comm import Comm
from gpmtree.tree import morton_keys

NBOX = 64  # boxes published per rank


@dataclass
class HaloPlan:
    send_idx: np.ndarray  # (nsend,) local indices, grouped by destination rank
    send_shift: np.ndarray  # (ndim, nsend) added to positions on the way
    send_counts: np.ndarray  # (size,)
    nrecv: int
    bytes_per_refresh: int = 0  # bytes sent to other ranks by the last refresh
    # (nrecv,) int64: each ghost's periodic image, encoded from its shift in box lengths
    # (image_code); with the particle ID it names a ghost independently of the decomposition
    recv_image: np.ndarray | None = None


#: image codes: shifts of up to +-IMAGE_RANGE box lengths per axis
IMAGE_RANGE = 1024


def image_code(shift_in_boxes: np.ndarray) -> np.ndarray:
    """int64 code of integer shifts (ndim, n) in box lengths; 0 shift -> image_code(0)"""
    m = np.rint(np.asarray(shift_in_boxes, dtype=np.float64)).astype(np.int64) + IMAGE_RANGE
    code = np.zeros(m.shape[1], dtype=np.int64)
    for d in range(m.shape[0] - 1, -1, -1):
        code = code * (2 * IMAGE_RANGE + 1) + m[d]
    return code


def _in_any_box(x: np.ndarray, blo: np.ndarray, bhi: np.ndarray, chunk: int = 1 << 22) -> np.ndarray:
    """Mask of the points x (ndim, n) inside at least one of the closed boxes [blo_b, bhi_b]
    (ndim, nb).  The points are sorted once along the axis of largest extent; each box tests
    only the points of its slab along that axis (found by bisection), all boxes' slabs at once
    in chunks of about ``chunk`` (point, box) pairs, so the cost is about n log n plus the
    points in the slabs, not n times the number of boxes; the mask is exactly that of the
    test of every point against every box."""
    n = x.shape[1]
    hit = np.zeros(n, dtype=bool)
    if n == 0 or blo.shape[1] == 0:
        return hit
    a = int(np.argmax(np.ptp(x, axis=1)))
    order = np.argsort(x[a], kind="stable")
    xa = x[a, order]
    other = [d for d in range(x.shape[0]) if d != a]
    lo = np.searchsorted(xa, blo[a], side="left")
    lens = np.searchsorted(xa, bhi[a], side="right") - lo
    boxes = np.nonzero(lens > 0)[0]
    ends = np.cumsum(lens[boxes])
    start = 0
    while start < boxes.size:
        base = ends[start - 1] if start else 0
        stop = max(int(np.searchsorted(ends, base + chunk, side="right")), start + 1)
        bs = boxes[start:stop]
        ln = lens[bs]
        which = np.repeat(bs, ln)
        pts = order[np.arange(int(ln.sum())) - np.repeat(np.cumsum(ln) - ln, ln) + np.repeat(lo[bs], ln)]
        ok = np.ones(pts.size, dtype=bool)
        for d in other:
            xd = x[d, pts]
            ok &= (xd >= blo[d, which]) & (xd <= bhi[d, which])
        hit[pts[ok]] = True
        start = stop
    return hit


class Domain:
    def __init__(self, comm: Comm, origin: np.ndarray, box: np.ndarray, periodic: np.ndarray):
        self.comm = comm
        self.origin = np.asarray(origin, dtype=float)
        self.box = np.asarray(box, dtype=float)
        self.periodic = np.asarray(periodic, dtype=bool)
        self.width = float(np.max(self.box))
        self.ndim = self.origin.size
        self.plan: HaloPlan | None = None
        self.bytes_migrated = 0  # bytes sent to other ranks by all migrations so far
        self.wall = {"halo_refresh": 0.0, "halo_plan": 0.0, "migrate": 0.0, "splitters": 0.0}

    # ------------------------------------------------------------------ decomposition
    def curve(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(sorted keys, 0-based permutation) of local positions in the global domain cube."""
        keys, perm = morton_keys(np.asfortranarray(pos), lo=self.origin, width=self.width)
        return keys, perm.astype(np.intp)

    def splitters(self, keys: np.ndarray, cost: np.ndarray, probes: int = 63) -> np.ndarray:
        """size-1 keys cutting the curve into equal-cost ranges (keys sorted, cost aligned): for
        each target cost, the smallest key k whose cost below k (over all ranks) reaches it.
        A search with ``probes`` keys per splitter and round, each round one reduction, the
        interval shrinking ``probes + 1``-fold (11 rounds for 64-bit keys instead of the 64 of a
        bisection: fewer synchronisations); the result is the bisection's (the same minimum)."""
        t0 = time.perf_counter()
        comm, size = self.comm, self.comm.size
        cum = np.concatenate([[0.0], np.cumsum(cost, dtype=np.float64)])
        total = comm.allreduce_sum(float(cum[-1]))
        target = total * np.arange(1, size) / size
        lo = np.full(size - 1, 0, dtype=np.int64)
        hi = np.full(size - 1, np.iinfo(np.int64).max, dtype=np.int64)
        frac = np.arange(1, probes + 1, dtype=np.int64)
        while np.any(lo < hi):
            # probes lo + (hi - lo) i / (probes + 1), i = 1..probes, in exact integer arithmetic
            span = hi - lo
            step = span // (probes + 1)
            rest = span % (probes + 1)
            pk = lo[:, None] + step[:, None] * frac[None, :] + (rest[:, None] * frac[None, :]) // (probes + 1)
            below = comm.allreduce_sum(cum[np.searchsorted(keys, pk.ravel(), side="left")]).reshape(pk.shape)
            ok = below >= target[:, None]          # monotone in the probe index
            first = np.where(ok.any(axis=1), np.argmax(ok, axis=1), probes)
            rows = np.arange(size - 1)
            new_hi = np.where(first < probes, pk[rows, np.minimum(first, probes - 1)], hi)
            new_lo = np.where(first > 0, pk[rows, np.maximum(first - 1, 0)] + 1, lo)
            done = lo >= hi
            lo, hi = np.where(done, lo, new_lo), np.where(done, hi, new_hi)
        self.wall["splitters"] += time.perf_counter() - t0
        return hi

    def migrate(self, columns: dict[str, np.ndarray], dest: np.ndarray) -> dict[str, np.ndarray]:
        """Send every column's entries to their destination ranks; 1-D or (k, n) arrays."""
        t0 = time.perf_counter()
        size = self.comm.size
        order = np.argsort(dest, kind="stable")
        counts = np.bincount(dest, minlength=size).astype(np.int64)
        out = {}
        for name, a in columns.items():
            a2 = a[None, :] if a.ndim == 1 else a
            got = self.comm.alltoallv(a2[:, order], counts)
            self.bytes_migrated += int(a2.itemsize * a2.shape[0] * (dest.size - counts[self.comm.rank]))
            out[name] = got[0] if a.ndim == 1 else np.asfortranarray(got)
        self.wall["migrate"] += time.perf_counter() - t0
        return out

    # ------------------------------------------------------------------ halo
    def _boxes(self, pos: np.ndarray) -> np.ndarray:
        """(2 ndim, nb) bounding boxes of consecutive chunks of the (curve-ordered) particles."""
        n = pos.shape[1]
        if n == 0:
            return np.zeros((2 * self.ndim, 0))
        nb = min(NBOX, n)
        edges = np.linspace(0, n, nb + 1).astype(int)
        lo = np.minimum.reduceat(pos, edges[:-1], axis=1)
        hi = np.maximum.reduceat(pos, edges[:-1], axis=1)
        return np.vstack([lo, hi])

    def _shifts(self, reach: float) -> list[np.ndarray]:
        ranges = [range(-int(np.ceil(reach / self.box[d])), int(np.ceil(reach / self.box[d])) + 1)
                  if self.periodic[d] else range(0, 1) for d in range(self.ndim)]
        return [np.asarray(s, dtype=float) * self.box for s in itertools.product(*ranges)]

    def make_plan(self, pos: np.ndarray, reach: float) -> HaloPlan:
        t0 = time.perf_counter()
        comm, me, nd = self.comm, self.comm.rank, self.ndim
        boxes = self._boxes(pos)
        counts = comm.allgather_counts(boxes.shape[1])
        allboxes = comm.allgatherv(boxes)
        owner = np.repeat(np.arange(comm.size), counts)
        glo, ghi = self.origin - reach, self.origin + self.box + reach
        idx_parts: list[list[np.ndarray]] = [[] for _ in range(comm.size)]
        sh_parts: list[list[np.ndarray]] = [[] for _ in range(comm.size)]
        for s in self._shifts(reach):
            xs = pos + s[:, None]
            zero = not np.any(s)
            cand = np.nonzero(np.all((xs >= glo[:, None]) & (xs <= ghi[:, None]), axis=0))[0] if not zero \
                else np.arange(pos.shape[1])
            if cand.size == 0:
                continue
            xc = xs[:, cand]
            for r in range(comm.size):
                if zero and r == me:
                    continue
                bx = allboxes[:, owner == r]
                if bx.shape[1] == 0:
                    continue
                blo, bhi = bx[:nd] - reach, bx[nd:] + reach
                ulo, uhi = blo.min(axis=1), bhi.max(axis=1)
                pre = np.all((xc >= ulo[:, None]) & (xc <= uhi[:, None]), axis=0)
                sub = np.nonzero(pre)[0]
                if sub.size == 0:
                    continue
                hit = _in_any_box(xc[:, sub], blo, bhi)
                sel = cand[sub[hit]]
                if sel.size:
                    idx_parts[r].append(sel)
                    sh_parts[r].append(np.repeat(s[:, None], sel.size, axis=1))
        send_idx = np.concatenate([np.concatenate(p) if p else np.zeros(0, dtype=np.intp) for p in idx_parts])
        shifts = [np.hstack(p) if p else np.zeros((nd, 0)) for p in sh_parts]
        send_shift = np.asfortranarray(np.hstack(shifts))
        send_counts = np.array([sum(x.size for x in p) for p in idx_parts], dtype=np.int64)
        codes = image_code(send_shift / self.box[:, None]) if send_idx.size else np.zeros(0, dtype=np.int64)
        recv = comm.alltoallv(codes[None, :], send_counts)
        self.plan = HaloPlan(send_idx.astype(np.intp), send_shift, send_counts, int(recv.shape[1]),
                             recv_image=np.ascontiguousarray(recv[0], dtype=np.int64))
        self.wall["halo_plan"] += time.perf_counter() - t0
        return self.plan

    def exchange(self, columns: list[np.ndarray], shift_first: bool = False) -> np.ndarray:
        """Send the planned particles' values of the stacked columns (k, nloc) -> (k, nrecv).
        With shift_first, the first ndim rows are positions and get the periodic shift."""
        t0 = time.perf_counter()
        plan = self.plan
        a = np.vstack([c[None, :] if c.ndim == 1 else c for c in columns])[:, plan.send_idx]
        if shift_first:
            a[: self.ndim] += plan.send_shift
        plan.bytes_per_refresh = int(a.itemsize * a.shape[0] * (a.shape[1] - plan.send_counts[self.comm.rank]))
        out = self.comm.alltoallv(a, plan.send_counts)
        self.wall["halo_refresh"] += time.perf_counter() - t0
        return out
