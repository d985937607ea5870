"""Pre-run feasibility checks: refuse, before anything is allocated, a scene that cannot run
or would run wrong physics, with one line naming the source, the key and the value.

Per key and cross-key validation lives in :mod:`gpmtree.scene`; the checks here need the
particle count, the neighbour geometry, the machine or the rank count:

* particle counts that overflow (the lattice count is exact, in Python integers), more
  particles per rank than the 32-bit particle indices of the Fortran kernels address, and a
  run that would not fit in the memory available on this node (:func:`memory_estimate`);
* more MPI ranks than particles;
* too few neighbours for the GPM fit's basis, and more neighbours than there are particles
  (:func:`check_neighbours`);
* an initial state (from the problem's initial conditions) with non-finite values or
  non-positive density or energy, e.g. a wave amplitude that makes rho < 0 at t = 0
  (:func:`check_initial_state`).

Under MPI every rank runs the checks; the ones whose verdict may differ between ranks (memory
of each node, each rank's share of the initial state) are agreed with :func:`agree`, so that
every rank raises the same :class:`~gpmtree.errors.InputError` together and the job ends with
exit status 2 without ``MPI_Abort``.  :func:`on_root` runs a check on rank 0 only (the output
folder) and hands its verdict to all ranks.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

import numpy as np

from gpmtree.errors import GpmtreeError, InputError
from gpmtree.scene import Scene, parse_override

__all__ = [
    "DRIFT_ALLOWANCE",
    "INDEX_LIMIT",
    "agree",
    "ball_volume",
    "check_initial_state",
    "check_neighbours",
    "check_counts",
    "check_overflow",
    "check_run",
    "expected_neighbours",
    "memory_estimate",
    "nbasis",
    "on_root",
    "particle_count",
]

T = TypeVar("T")

#: Largest particle count (locals + ghosts) of one rank: the Fortran kernels index particles
#: with 32-bit integers (``integer(i4) :: n``) and neighbour lists store int32 indices.
INDEX_LIMIT = 2**31 - 1

#: Relative fall of a particle's neighbour count that a run is taken to tolerate: in neighbours
#: mode the scene's ``smoothing.tolerance`` (h is reset only once the count leaves
#: k (1 +- tolerance)); with a fixed h nothing resets h, and the check assumes the default
#: tolerance of neighbours mode (0.33) as the fall the run must survive (an expansion by 1.5 in
#: volume).
DRIFT_ALLOWANCE = 0.33

#: The estimate is the sum of what the run keeps (the fields, the rates, the integrator's copy,
#: the neighbour list; :func:`memory_estimate`) times this factor, for the temporaries of the
#: halo exchange and of the fits.  Measured on fig5_gpm (3-D, 32 neighbours on a lattice, 81
#: listed with the skin, a third as many ghosts): the peak of the memory numpy allocates
#: (tracemalloc) grows by 1.47 kB per particle from 8 192 to 32 768 particles, 2.8 times the
#: kept sum of 0.52 kB; the estimate is 0.78 kB (tests/unit/test_bad_input.py).  It stays
#: below the measured peak on purpose: a scene it refuses would certainly not fit.
MEMORY_FACTOR = 1.5

#: Particles generated at a time by the initial-state check (bounds its memory).
IC_CHUNK = 65536


# --------------------------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------------------------


def nbasis(dim: int, order: int) -> int:
    """Size of the GPM moment matrix: C(dim + order, order) (as gpmtree.kernels.nbasis, which
    asks the Fortran; this one needs no compiled extension)."""
    return math.comb(dim + order, order)


def ball_volume(dim: int, radius: float) -> float:
    """Volume of the ``dim``-dimensional ball of ``radius`` (length in 1-D, area in 2-D)."""
    return {1: 2.0, 2: math.pi, 3: 4.0 * math.pi / 3.0}[dim] * radius**dim


def particle_count(scene: Scene) -> int:
    """The lattice count prod(particles.n), exact (Python integers never overflow)."""
    return math.prod(int(v) for v in scene["particles"]["n"])


def _density(scene: Scene, n: int) -> float:
    """Mean number density n / V of ``n`` particles in the box."""
    return n / math.prod(float(b) for b in scene["domain"]["box"])


def expected_neighbours(scene: Scene, n: int) -> float:
    """Other particles within h of a particle: the target count in neighbours mode; with a
    fixed h, the number density times the volume of the h-ball, less the particle itself (on a
    lattice the ball round a particle holds about n V_ball particles, itself included; on random
    particles the others alone average (N - 1) V_ball / V, about one more: the lower figure is
    the cautious one).

    Periodic images are included: the density of the periodic medium is the same on both
    sides of a periodic boundary.  Near a non-periodic wall the count is lower (not modelled).
    """
    sm = scene["smoothing"]
    if sm["mode"] == "neighbours":
        return float(sm["neighbours"])
    return _density(scene, n) * ball_volume(int(scene["domain"]["dim"]), float(sm["h"])) - 1.0


def _support(scene: Scene, n: int) -> float:
    """The kernel support h: given, or (neighbours mode) the radius whose ball holds k + 1."""
    sm = scene["smoothing"]
    if sm["mode"] == "fixed":
        return float(sm["h"])
    dim = int(scene["domain"]["dim"])
    volume = (float(sm["neighbours"]) + 1.0) / _density(scene, n)
    return (volume / ball_volume(dim, 1.0)) ** (1.0 / dim)


def _ghost_fraction(scene: Scene, n: int) -> float:
    """Periodic images per particle: a layer of width h (1 + skin) on both sides of each
    periodic axis (the halo between ranks is not counted)."""
    reach = _support(scene, n) * (1.0 + float(scene["smoothing"]["skin"]))
    dom = scene["domain"]
    grow = math.prod(1.0 + 2.0 * reach / float(b) if per else 1.0
                     for b, per in zip(dom["box"], dom["periodic"]))
    return grow - 1.0


# --------------------------------------------------------------------------------------------
# Where a value came from
# --------------------------------------------------------------------------------------------


def _where(scene: Scene, *dotted: str) -> str:
    """The ``--set`` item that set one of ``dotted`` (the last one), else the scene file."""
    for item in reversed(scene.overrides):
        try:
            section, key, _ = parse_override(item)
        except InputError:
            continue
        if f"{section}.{key}" in dotted:
            return f"--set {item}"
    return str(scene.path)


def _show(values) -> str:
    return "[" + ", ".join(str(v) for v in values) + "]"


# --------------------------------------------------------------------------------------------
# Counts, ranks and memory
# --------------------------------------------------------------------------------------------


def meminfo_available(path: str = "/proc/meminfo") -> int | None:
    """MemAvailable of this node in bytes (None when it cannot be read)."""
    try:
        with open(path, encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def _ranks_on_this_node(nranks: int) -> int:
    """Ranks sharing this node's memory (Open MPI / MPICH tell; else assume all of them)."""
    for key in ("OMPI_COMM_WORLD_LOCAL_SIZE", "MPI_LOCALNRANKS"):
        value = os.environ.get(key)
        if value and value.isdigit():
            return max(1, min(nranks, int(value)))
    return nranks


def memory_estimate(scene: Scene, n: int) -> tuple[float, dict[str, float]]:
    """Estimated peak bytes of a run of ``n`` particles, and the kept bytes per particle.

    Kept per particle (float64 unless said): the fields of locals and ghosts (position and
    velocity, ``dim`` each; mass, density, energy, h, pressure, sound speed; the uint64 ID),
    the rates (acceleration, ``dim``; drho, de, three more scalars), the integrator's copy of
    the evolved fields, and the neighbour list (int32 indices of the (k + 1)(1 + skin)^dim
    particles in each search sphere, an int64 offset).  Times :data:`MEMORY_FACTOR`.
    """
    dim = int(scene["domain"]["dim"])
    ghosts = _ghost_fraction(scene, n)
    skin = float(scene["smoothing"]["skin"])
    search = (max(expected_neighbours(scene, n), 0.0) + 1.0) * (1.0 + skin) ** dim
    parts = {
        "fields": (1.0 + ghosts) * 8.0 * (2 * dim + 7),
        "rates": 8.0 * (dim + 5),
        "integrator": 8.0 * (2 * dim + 2),
        "list": 4.0 * search + 8.0,
    }
    return MEMORY_FACTOR * n * sum(parts.values()), parts


def _fmt_bytes(b: float) -> str:
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if b >= scale:
            return f"{b / scale:.3g} {unit}"
    return f"{b:.0f} B"


def check_overflow(scene: Scene) -> int:
    """The lattice count, refused when it overflows a 64-bit integer (numpy's products of the
    counts per axis, and the arange of particle indices, would wrap around silently)."""
    lattice = particle_count(scene)
    if lattice > 2**63 - 1:
        raise InputError(f"{_where(scene, 'particles.n')}: particles.n = "
                         f"{_show(scene['particles']['n'])} gives {lattice:.3e} particles, which "
                         f"overflows a 64-bit count (at most 2^63 - 1)")
    return lattice


def check_counts(scene: Scene, nranks: int, n: int | None = None,
                 available: int | None = None, local_ranks: int | None = None) -> int:
    """Overflowing or oversized particle counts, and more ranks than particles.

    ``n`` is the particle count (default: the lattice count), ``available`` the free memory of
    this node (default: MemAvailable), ``local_ranks`` the ranks on this node.  Returns n.
    """
    where = _where(scene, "particles.n")
    nvals = _show(scene["particles"]["n"])
    lattice = check_overflow(scene)
    n = lattice if n is None else int(n)
    need, parts = memory_estimate(scene, n)
    available = meminfo_available() if available is None else available
    local = _ranks_on_this_node(nranks) if local_ranks is None else local_ranks
    here = need * local / max(nranks, 1)
    if available is not None and here > available:
        per = sum(parts.values()) * MEMORY_FACTOR
        raise InputError(f"{where}: particles.n = {nvals} ({n} particles, ~{_fmt_bytes(per)} each) "
                         f"needs about {_fmt_bytes(here)} on this node ({local} of {nranks} "
                         f"rank(s)) but only {_fmt_bytes(available)} is available (MemAvailable)")
    per_rank = math.ceil(n / max(nranks, 1) * (1.0 + _ghost_fraction(scene, n)))
    if per_rank > INDEX_LIMIT:
        raise InputError(f"{where}: particles.n = {nvals} puts about {per_rank} particles "
                         f"(with ghosts) on each of {nranks} rank(s), more than the 2^31 - 1 "
                         f"that 32-bit particle indices address: use more ranks")
    if nranks > n:
        raise InputError(f"{where}: particles.n = {nvals} gives {n} particle(s) for {nranks} MPI "
                         f"ranks: every rank needs at least one (run on at most {n} ranks)")
    return n


# --------------------------------------------------------------------------------------------
# Neighbours
# --------------------------------------------------------------------------------------------


def check_neighbours(scene: Scene, n: int) -> None:
    """Enough neighbours for the fit's basis, and not more neighbours than particles.

    Too few: a GPM fit of order p has nbasis(dim, p) = C(dim + p, p) coefficients, so it needs
    at least nbasis - 1 other particles (plus the particle itself: as many points as unknowns).
    Measured with fortran/gpm.f90's condition test (reciprocal condition >= 1e-12): with
    nbasis - 2 neighbours 95-100 % of fits drop to first order (or to zero gradients), with
    nbasis - 1 none on random and pseudo-random particles, in 2-D and 3-D, orders 1-3.  The
    count must stay there at the lowest value the run accepts: in neighbours mode h is reset
    only once the count falls below k (1 - tolerance), so k (1 - tolerance) >= nbasis - 1; with
    a fixed h, the expected count less :data:`DRIFT_ALLOWANCE`.  (A lattice can need more: in
    3-D at order 3 the 26 particles of the 3x3x3 cube leave the cubic terms degenerate; the
    target then jumps to the next shell, 32.)  SPH has no fit; it needs the 4 neighbours that
    ``smoothing.neighbours`` already requires.

    Too many: more neighbours than the n - 1 other particles means the list can only be filled
    with repeated periodic copies of the same particles (or, without a periodic axis, cannot be
    filled at all: the smoothing-length search would never reach the target): the count then
    no longer measures resolution and each fit weighs the same particles several times over.
    A box thinner than 2h along a periodic axis is *not* refused: there a particle's own images
    stand for the medium, uniform along that axis (runs/hydro/soundwave_fig2.toml: one particle
    across z, h = 3.1 L_z, 127 of 511 possible neighbours; the MPI tests' Sod tube, 5 particles
    across a box 0.05 < 2h = 0.06); the halo makes as many image layers as h needs.
    """
    sm, sc = scene["smoothing"], scene["scheme"]
    mode = sm["mode"]
    keys = ("smoothing.neighbours",) if mode == "neighbours" else \
        ("smoothing.h", "particles.n", "domain.box")
    where = _where(scene, *keys, "scheme.order", "scheme.name", "smoothing.mode",
                   "smoothing.tolerance")
    expected = expected_neighbours(scene, n)
    drift = float(sm["tolerance"]) if mode == "neighbours" else DRIFT_ALLOWANCE
    if mode == "neighbours":
        what = f"smoothing.neighbours = {sm['neighbours']}"
    else:
        what = (f"smoothing.h = {sm['h']:g} (about {max(expected, 0.0):.3g} neighbours at {n} "
                f"particles in the box)")
    if expected > n - 1:
        raise InputError(f"{where}: {what} is more neighbours than the {n - 1} other particles: "
                         f"lower it, or use more particles")
    if sc["name"] == "gpm":
        dim, order = int(scene["domain"]["dim"]), int(sc["order"])
        nb = nbasis(dim, order)
        lowest = expected * (1.0 - drift)
        if lowest < nb - 1:
            need = math.ceil((nb - 1) / (1.0 - drift) - 1e-9)
            tol = f"smoothing.tolerance = {drift:g}" if mode == "neighbours" else \
                f"less {drift:.0%} for expansion"
            raise InputError(f"{where}: {what} is too few for scheme.order = {order} in {dim}-D: "
                             f"the fit has {nb} coefficients and needs >= {nb - 1} neighbours at "
                             f"the lowest count the run accepts ({tol}), i.e. >= {need} neighbours")
    elif expected < 4.0:
        raise InputError(f"{where}: {what} is too few for sph (at least 4 neighbours)")


# --------------------------------------------------------------------------------------------
# Initial state
# --------------------------------------------------------------------------------------------


def _problem_values(scene: Scene) -> str:
    values = scene["problem"]
    return ", ".join(f"problem.{k} = {v!r}" for k, v in values.items()) or "no [problem] keys"


def setup_defect(s: Any, offset: int = 0) -> str | None:
    """The first defect of an initial ``Setup`` whose particles start at index ``offset``:
    non-finite positions or velocities, density, energy or volume not > 0 (None if none)."""
    fields: Mapping[str, np.ndarray] = {"position": s.pos, "velocity": s.vel, "density": s.rho,
                                        "energy": s.u, "volume": s.vol}
    for name, arr in fields.items():
        arr = np.asarray(arr, dtype=float)
        with np.errstate(invalid="ignore"):
            bad = ~np.isfinite(arr) if name in ("position", "velocity") else ~(arr > 0.0)
        if bad.ndim > 1:
            bad = np.any(bad, axis=0)
        if np.any(bad):
            i = int(np.argmax(bad))
            value = arr[..., i]
            shown = (np.array2string(np.atleast_1d(value), precision=4) if value.ndim
                     else f"{float(value):.4g}")
            kind = "not finite" if name in ("position", "velocity") else "not > 0"
            return f"{name} {kind} at particle {offset + i + 1} ({name} = {shown})"
    return None


def first_bad_initial(problem: Any, scene: Scene, start: int, stop: int) -> str | None:
    """The first defect of particles [start, stop) of the problem's initial state, generated
    in chunks of :data:`IC_CHUNK` (see :func:`setup_defect`)."""
    from gpmtree.physics import select

    modules = select(scene)
    for a in range(start, stop, IC_CHUNK):
        b = min(stop, a + IC_CHUNK)
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")     # the defect is reported below, in one line
            s = problem.initial_conditions(scene, a, b)
        for bad in (setup_defect(s, a), *(m.setup_defect(s, a) for m in modules)):
            if bad is not None:
                return bad
    return None


def initial_state_error(scene: Scene, defect: str) -> InputError:
    """The one-line refusal of an initial state with ``defect``."""
    where = _where(scene, *(f"problem.{k}" for k in scene["problem"]), "physics.gamma")
    return InputError(f"{where}: the initial state of problem '{scene['meta']['problem']}' is not "
                      f"physical: {defect}, with {_problem_values(scene)}")


def check_initial_state(problem: Any, scene: Scene, n: int, rank: int = 0, size: int = 1) -> None:
    """Refuse an initial state that is not physical (this rank's share, as the driver cuts it);
    the message names the problem's parameters, the particle and the value."""
    start, stop = rank * n // size, (rank + 1) * n // size
    bad = first_bad_initial(problem, scene, start, stop)
    if bad is not None:
        raise initial_state_error(scene, bad)


# --------------------------------------------------------------------------------------------
# Agreement between ranks
# --------------------------------------------------------------------------------------------


def agree(comm: Any, fn: Callable[[], T]) -> T:
    """Run ``fn`` on every rank; if it raised a GpmtreeError on any rank, raise the first
    failing rank's error (same class, same message) on all ranks together.  Other exceptions
    propagate (the caller aborts the job for those)."""
    error: GpmtreeError | None = None
    result: T | None = None
    try:
        result = fn()
    except GpmtreeError as exc:
        error = exc
    if comm is None or comm.size == 1:
        if error is not None:
            raise error
        return result  # type: ignore[return-value]
    verdicts = comm.mpi.allgather(None if error is None else (type(error), str(error)))
    for verdict in verdicts:
        if verdict is not None:
            if error is not None and (type(error), str(error)) == verdict:
                raise error
            raise _rebuild(*verdict) from None
    return result  # type: ignore[return-value]


def on_root(comm: Any, fn: Callable[[], T]) -> T:
    """Run ``fn`` on rank 0 only and hand its result, or its GpmtreeError, to every rank."""
    if comm is None or comm.size == 1:
        return fn()
    payload: tuple[bool, Any] | None = None
    if comm.is_root:
        try:
            payload = (True, fn())
        except GpmtreeError as exc:
            payload = (False, (type(exc), str(exc)))
    ok, value = comm.mpi.bcast(payload, root=0)
    if not ok:
        raise _rebuild(*value)
    return value


def _rebuild(cls: type, message: str) -> GpmtreeError:
    """An error of ``cls`` with ``message`` (an InputError when ``cls`` needs other args)."""
    try:
        err = cls(message)
    except TypeError:
        err = InputError(message)
    return err if isinstance(err, GpmtreeError) else InputError(message)


# --------------------------------------------------------------------------------------------
# All of it
# --------------------------------------------------------------------------------------------


def check_run(scene: Scene, comm: Any = None) -> int:
    """Every pre-run check of a scene about to run on ``comm`` (None: serial), on every rank,
    agreed; returns the particle count.  Cheap: the initial state is generated once more, in
    chunks, before the driver allocates anything."""
    from gpmtree.problems import get_problem

    size = 1 if comm is None else comm.size
    rank = 0 if comm is None else comm.rank
    from gpmtree.physics import select as select_physics

    problem = get_problem(scene["meta"]["problem"])
    select_physics(scene)                 # the physics modules' own checks (self-gravity: 3-D, open)
    check_overflow(scene)                 # before the problem multiplies the counts in int64
    n = int(problem.count(scene))
    agree(comm, lambda: check_counts(scene, size, n))     # memory may differ between nodes
    check_neighbours(scene, n)
    agree(comm, lambda: check_initial_state(problem, scene, n, rank, size))
    return n
