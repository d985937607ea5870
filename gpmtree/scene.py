"""Scene files: the TOML description of one gpmtree run.

A scene is a TOML file (one per run, in ``runs/``) with the sections of :data:`CORE_SCHEMA`
plus a free ``[problem]`` section whose keys are declared by the problem module named in
``meta.problem``.  :func:`load_scene` reads the file, applies command-line overrides
(``section.key=value``), validates every key against its :class:`Key`, fills defaults, runs
the cross-field checks and returns a frozen :class:`Scene`.

Values the schema admits but the code cannot honour yet (:data:`UNAVAILABLE`: the gravity
models not yet registered in gpmtree.physics) are refused, never ignored; so is a key of a
physics module's section (``[mhd]``, ``[gravity]``) when that physics is off.  The ``[checkpoint]``
section sets the checkpoint cadence (steps, simulated time, wall-clock minutes; 0 = never) and
how many are kept; the driver reads it.  The ``[refine]`` section switches particle merging and
splitting at tree rebuilds (gpmtree.refine; off by default).

Every failure is a :class:`SceneError` (an :class:`gpmtree.errors.InputError`, exit status 2,
and a ``ValueError``) whose message is one line that
starts with where the bad value came from (the file, or ``--set item`` for an override) and
names the key and the value, e.g.::

    runs/x.toml: time.cfl = -1.0 is out of range (must be > 0 and <= 1)
    --set time.cfll=0.2: unknown key 'time.cfll' (did you mean 'time.cfl'?)
"""

from __future__ import annotations

import datetime
import difflib
import math
import os
import re
import tomllib
import types
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, TypeAlias

from gpmtree import physics as _physics
from gpmtree.errors import InputError

__all__ = [
    "CORE_SCHEMA",
    "PROBLEM_SECTION",
    "REQUIRED",
    "Key",
    "PerDim",
    "ProblemSchema",
    "Scene",
    "SceneError",
    "describe",
    "load_scene",
    "load_text",
    "parse_override",
]


# --------------------------------------------------------------------------------------------
# Schema description
# --------------------------------------------------------------------------------------------


from gpmtree.keys import (  # noqa: E402 - re-exported: the schema's vocabulary
    _SCALAR_TYPES,
    LIST_BOOL,
    LIST_FLOAT,
    LIST_INT,
    REQUIRED,
    Key,
    KeyType,
    PerDim,
    _num,
)

_TYPE_NAMES: Final = {float: "a float", int: "an integer", bool: "a boolean (true or false)",
                      str: "a string"}
_TYPE_PLURALS: Final = {float: "floats", int: "integers", bool: "booleans", str: "strings"}

PROBLEM_SECTION: Final = "problem"
"""The section whose keys are declared by the problem module (not in :data:`CORE_SCHEMA`)."""

CORE_SCHEMA: dict[str, dict[str, Key]] = {
    "meta": {
        "problem": Key(str, REQUIRED, "name of the problem module that sets up the initial state"),
        "description": Key(str, REQUIRED, "one-line description, shown by `gpmtree list`"),
        "reference": Key(str, REQUIRED, "literature reference of the test (author year, section)"),
    },
    "domain": {
        "dim": Key(int, REQUIRED, "number of spatial dimensions", choices=(1, 2, 3)),
        "box": Key(LIST_FLOAT, REQUIRED, "box side lengths, one per dimension",
                   lo=0.0, lo_open=True, length="dim"),
        "periodic": Key(LIST_BOOL, PerDim(True), "periodicity of each axis (default: all)",
                        length="dim"),
        "origin": Key(LIST_FLOAT, PerDim(0.0), "coordinates of the lower box corner",
                      length="dim"),
    },
    "particles": {
        "arrangement": Key(str, "lattice", "initial particle placement",
                           choices=("lattice", "pseudorandom", "random")),
        "n": Key(LIST_INT, REQUIRED, "particles along each axis", lo=1, length="dim"),
        "jitter": Key(float, 0.25, "pseudo-random displacement as a fraction of the lattice "
                      "spacing", lo=0.0, hi=0.5),
        "seed": Key(int, 1, "random seed of the particle placement", lo=0),
    },
    "scheme": {
        "name": Key(str, "gpm", "hydrodynamics scheme: gradient particle MHD or classic SPH",
                    choices=("gpm", "sph")),
        "order": Key(int, 1, "order of the GPM gradient reconstruction (ignored by sph)",
                     lo=1, hi=3),
        "form": Key(str, "gradient", "GPM equations: the paper's fitted-gradient force, or its "
                    "conservative adjoint (momentum and energy conserved pair by pair)",
                    choices=("gradient", "conservative")),
        "weight": Key(str, "gaussian", "GPM fit weight: the paper's Gaussian truncated at h "
                      "(steps from e^-4 to 0 there), or the same minus e^-4 (continuous at h)",
                      choices=("gaussian", "gaussian_c0")),
        "balance": Key(bool, False, "conservative GPM only: pair vectors balanced by a graph-Laplacian "
                       "solve so that a uniform state exerts no force (gpmtree.balance)"),
        "fit_damping": Key(float, 0.0, "GPM gradient form only: v and b relax toward their own fitted "
                           "values at the rate fit_damping * v_sig/h, damping the particle noise the fit "
                           "cannot represent (0: the paper's scheme; see the README)", lo=0.0),
    },
    "smoothing": {
        "mode": Key(str, "fixed", "fixed kernel support h, or h adapted to a neighbour count",
                    choices=("fixed", "neighbours")),
        "h": Key(float, None, "kernel support radius (initial guess in neighbours mode)",
                 lo=0.0, lo_open=True),
        "neighbours": Key(int, None, "target neighbour count in neighbours mode", lo=4),
        "tolerance": Key(float, 0.33, "relative tolerance on the neighbour count",
                         lo=0.0, hi=1.0, hi_open=True),
        "skin": Key(float, 0.1, "neighbour-list skin as a fraction of h", lo=0.0, hi=1.0),
        "reevaluate": Key(bool, True, "evaluate the rates again when a rebuild resets h (false: the step "
                          "starts from the last evaluation's rates, as kdk's closing kick used them; one "
                          "evaluation less per rebuild that resets h)"),
    },
    "physics": {
        "gamma": Key(float, 5.0 / 3.0, "adiabatic index (isothermal: only the stored u = cs^2/(gamma - 1), "
                     "so that P = (gamma - 1) rho u holds for readers)", lo=1.0, lo_open=True),
        "eos": Key(str, "adiabatic", "equation of state: adiabatic P = (gamma - 1) rho u, u evolved; or "
                   "isothermal P = rho cs^2 with cs = physics.cs, u held (no heating or cooling)",
                   choices=("adiabatic", "isothermal")),
        "cs": Key(float, None, "isothermal sound speed (physics.eos = 'isothermal' only)", lo=0.0, lo_open=True),
        "mhd": Key(bool, False, "evolve the magnetic field"),
        "gravity": Key(str, "none", "gravity model", choices=("none", "external", "self")),
        "dissipation": Key(str, "none", "explicit viscosity and resistivity ([dissipation], sec. 3.2.2)",
                           choices=("none", "explicit")),
        "cleaning": Key(str, "none", "divergence cleaning of b ([cleaning], sec. 3.3): none or the Poisson "
                        "projection on the tree", choices=("none", "poisson")),
        "damping": Key(str, "none", "velocity damping for relaxation ([damping]: a = -v/tau, the kinetic "
                       "energy to heat, while t < until)", choices=("none", "drag")),
        "alpha": Key(float, 0.05, "artificial viscosity coefficient alpha", lo=0.0),
        "beta": Key(float, 0.1, "artificial viscosity coefficient beta", lo=0.0),
        "epsilon": Key(float, 0.1, "softening length (in units of h)", lo=0.0, lo_open=True),
        "viscosity_switch": Key(str, "none", "artificial viscosity: the paper's (none), scaled by the "
                                "Balsara (1995) switch |div v|/(|div v| + |curl v|) (GPM gradient form), or "
                                "with each pair's approach from the fitted velocity gradients reconstructed to "
                                "the pair's midpoint, van Leer limited, so that a linear flow feels none "
                                "(reconstruct; GPM conservative form)",
                                choices=("none", "balsara", "reconstruct")),
    },
    "time": {
        "integrator": Key(str, "kdk", "time integrator", choices=("euler", "kdk", "rk2")),
        "cfl": Key(float, 0.1, "Courant factor of the time step", lo=0.0, hi=1.0, lo_open=True),
        "cfl_mode": Key(str, "loose", "loose (global minimum) or strict (per-term) CFL limit",
                        choices=("loose", "strict")),
        "t_end": Key(float, REQUIRED, "end time of the run", lo=0.0, lo_open=True),
        "max_steps": Key(int, 0, "maximum number of steps (0: unlimited)", lo=0),
        "dt_fixed": Key(float, 0.0, "fixed time step (0: use the CFL condition)", lo=0.0),
        "rebuild_every": Key(int, 16, "steps between tree / neighbour-list rebuilds (individual "
                             "steps: rebuild_every x N particle updates)", lo=1),
        "cfl_length": Key(str, "nearest", "strict CFL's length: the distance to the nearest neighbour "
                          "(appendix D) or the particle's own volume's side (m/rho)^(1/dim), which a "
                          "pair that comes close does not shrink", choices=("nearest", "volume")),
        "stepping": Key(str, "global", "global (one step for every particle) or individual (a "
                        "power-of-two hierarchy of time bins, sec. 3.4; gpmtree.timebins)",
                        choices=("global", "individual")),
        "limiter": Key(bool, True, "individual: keep every step within 4x of the shortest among the "
                       "particle's neighbours, waking inactive particles (Saitoh & Makino 2009)"),
        "acc_factor": Key(float, 0.0, "acceleration criterion dt <= acc_factor (h/|a|)^(1/2) "
                          "(0: none; Phantom's C_force is 0.25)", lo=0.0),
        "dt_max": Key(float, 0.0, "largest step (0: none beyond the output times); individual: the "
                      "longest bin, every particle is synchronised at multiples of it", lo=0.0),
    },
    "output": {
        "times": Key(LIST_FLOAT, [], "snapshot times, increasing, in [0, t_end] "
                     "(empty: t = 0 and t_end only)", lo=0.0),
        "prefix": Key(str, "snap", "file-name stem of the snapshots, <prefix>_NNN.hdf5 (letters, "
                      "digits, '_' and '-' only: no folder, no '.')"),
        "plots": Key(bool, True, "write plots next to the snapshots"),
    },
    "refine": {
        "merge": Key(bool, False, "merge particle pairs closer than merge_distance h at tree rebuilds "
                     "(Maron & Howes 2003 sec. 3.4; gpmtree.refine)"),
        "merge_distance": Key(float, 0.01, "merge pairs with |x_i - x_j| < merge_distance min(h_i, h_j) "
                              "(the paper's h/100)", lo=0.0, hi=0.5, lo_open=True),
        "split": Key(bool, False, "split under-resolved particles into two at tree rebuilds (beyond the "
                     "paper; the trigger: split_neighbours with fixed h, split_h with adaptive h)"),
        "split_neighbours": Key(int, None, "smoothing.mode = 'fixed': split a particle with fewer "
                                "neighbours than this inside h", lo=1),
        "split_h": Key(float, None, "smoothing.mode = 'neighbours': split a particle whose h exceeds "
                       "this length", lo=0.0, lo_open=True),
        "split_offset": Key(float, 0.25, "children at +- split_offset h from the parent (with adaptive h: "
                            "split_offset min(h, split_h))", lo=0.0, hi=0.5, lo_open=True),
        "split_levels": Key(int, 6, "a particle split this many times (mass 2^-levels of the original) "
                            "is not split again", lo=1, hi=60),
    },
    "checkpoint": {
        "every_steps": Key(int, 0, "steps between checkpoints (0: never)", lo=0),
        "every_time": Key(float, 0.0, "simulated time between checkpoints (0: never)", lo=0.0),
        "every_minutes": Key(float, 0.0, "wall-clock minutes between checkpoints (0: never)",
                             lo=0.0),
        "keep": Key(int, 2, "number of newest checkpoints kept in the run folder", lo=1),
    },
}

# The sections owned by physics modules ([mhd], [gravity]: gpmtree.physics), after the core ones.
CORE_SCHEMA.update(_physics.sections())

#: Keys whose schema accepts values the code cannot honour yet: such a value is refused (never
#: silently ignored) until the named issue lands.  ``dotted key -> (values refused, issue)``.
#: The gravity models are those the schema names but gpmtree.physics has not registered.
UNAVAILABLE: Final[dict[str, tuple[tuple[object, ...], str]]] = {
    "physics.gravity": (tuple(c for c in CORE_SCHEMA["physics"]["gravity"].choices
                              if c not in _physics.PHYSICS["gravity"]), "Gravity and collapse"),
}

#: ``output.prefix`` is a plain file-name stem: per-rank snapshots are ``<prefix>_NNN.R.hdf5``,
#: so a '.' would make the file index ambiguous, and a '/' or '..' would write outside --out.
PREFIX_PATTERN: Final = re.compile(r"[A-Za-z0-9_-]+")

SchemaMap: TypeAlias = Mapping[str, Key]
ProblemSchema: TypeAlias = "Callable[[str], Mapping[str, Key]] | Mapping[str, Mapping[str, Key]]"
"""Source of the ``[problem]`` keys: a callable ``name -> {key: Key}`` (raising ``KeyError``
or :class:`SceneError` for an unknown problem), or a mapping ``name -> {key: Key}``."""


class SceneError(InputError):
    """An invalid scene or override; ``str(err)`` is one line naming the source and key.

    An :class:`gpmtree.errors.InputError` (hence a ``ValueError``): the command line prints it
    as one line and exits with status 2."""


# --------------------------------------------------------------------------------------------
# The Scene object
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Scene:
    """A validated scene: every section of :data:`CORE_SCHEMA` plus ``problem``.

    ``data`` is read-only (``MappingProxyType`` all the way down, lists stored as tuples),
    with defaults filled in; keys that default to ``None`` and were not given are ``None``.
    """

    path: str
    text: str
    overrides: tuple[str, ...]
    data: Mapping[str, Mapping[str, object]]

    def __getitem__(self, section: str) -> Mapping[str, object]:
        """One section, e.g. ``scene["time"]["cfl"]``."""
        try:
            return self.data[section]
        except KeyError:
            raise KeyError(f"scene has no section {section!r}{_suggest(section, self.data)}") \
                from None

    def get(self, dotted: str) -> object:
        """One value by its dotted name, e.g. ``scene.get("time.cfl")``."""
        section, sep, key = dotted.partition(".")
        values = self[section]
        if not sep or key not in values:
            raise KeyError(f"scene has no key {dotted!r}")
        return values[key]

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """A plain, mutable copy of :attr:`data` (tuples back to lists)."""
        return _thaw(self.data)

    def to_toml(self) -> str:
        """The effective scene as TOML; ``load_text(scene.to_toml())`` gives equal ``data``."""
        source = _one_line(self.path) or "<built in>"
        lines = [f"# gpmtree effective scene, from {source}"]
        if self.overrides:
            lines.append("# overrides: " + " ".join(_one_line(o) for o in self.overrides))
        acting = _acting_physics_keys(self.data)
        for section, values in self.data.items():
            lines += ["", f"[{_toml_key(section)}]"]
            lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in values.items()
                      if v is not None and (section not in acting or k in acting[section])]
        return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------
# Public entry points
# --------------------------------------------------------------------------------------------


def load_scene(path: str | os.PathLike[str], overrides: Sequence[str] = (),
               problem_schema: ProblemSchema | None = None) -> Scene:
    """Read, override and validate the scene file ``path``.

    ``overrides`` are ``section.key=value`` strings (``--set`` on the command line), applied
    before validation.  ``problem_schema`` declares the ``[problem]`` keys of the problem named
    in ``meta.problem``; without it the ``[problem]`` section is passed through unvalidated.
    """
    label = os.fspath(path)
    return load_text(_read(label), label, overrides, problem_schema)


def load_text(text: str, path: str = "<string>", overrides: Sequence[str] = (),
              problem_schema: ProblemSchema | None = None) -> Scene:
    """Like :func:`load_scene`, for TOML ``text``; ``path`` only labels the messages."""
    if isinstance(overrides, str):
        raise TypeError("overrides must be a sequence of 'section.key=value' strings")
    overrides = tuple(overrides)
    ctx = _Context(label=_one_line(path) or "<built in>")
    raw = _parse_toml(text, ctx.label)
    _check_top_level(raw, ctx.label)
    _apply_overrides(raw, overrides, ctx)
    data = _validate(raw, ctx, problem_schema)
    return Scene(path=path, text=text, overrides=overrides, data=_freeze(data))


def parse_override(item: str) -> tuple[str, str, object]:
    """Split ``"section.key=value"``; the value is read as a TOML value, else a bare string.

    ``"time.cfl=0.1"`` gives ``("time", "cfl", 0.1)``, ``"scheme.name=sph"`` gives
    ``("scheme", "name", "sph")``, ``"domain.box=[1,0.5]"`` gives a list.
    """
    label = f"--set {_one_line(item)}"
    name, sep, text = item.partition("=")
    name = name.strip()
    if not sep or not re.fullmatch(r"[A-Za-z0-9_-]+\.[A-Za-z0-9_-]+", name):
        raise SceneError(f"{label}: expected section.key=value")
    section, _, key = name.partition(".")
    return section, key, _parse_value(text.strip())


def describe(path: str | os.PathLike[str]) -> str:
    """The one-line ``meta.description`` of a scene file, without validating anything else."""
    label = os.fspath(path)
    raw = _parse_toml(_read(label), label)
    meta = raw.get("meta")
    if not isinstance(meta, dict) or "description" not in meta:
        raise SceneError(f"{label}: missing required key 'meta.description'")
    value = meta["description"]
    if not isinstance(value, str):
        raise SceneError(f"{label}: meta.description must be a string, got {_show(value)}")
    text = " ".join(value.split())
    if not text:
        raise SceneError(f"{label}: meta.description = {_show(value)} is empty")
    return text


# --------------------------------------------------------------------------------------------
# Reading and overriding
# --------------------------------------------------------------------------------------------


@dataclass
class _Context:
    """Where values came from, while one scene is validated."""

    label: str
    sources: dict[str, str] | None = None
    dim: int | None = None

    def where(self, *dotted: str) -> str:
        """Message prefix for keys ``dotted``: the first override that set one, else the file."""
        for name in dotted:
            if self.sources and name in self.sources:
                return self.sources[name]
        return self.label

    def overridden(self, dotted: str) -> bool:
        """Whether ``dotted`` was set by an override."""
        return bool(self.sources) and dotted in self.sources


def _read(label: str) -> str:
    """The text of the scene file ``label`` (SceneError when it cannot be read)."""
    try:
        return Path(label).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SceneError(f"{label}: no such file") from None
    except IsADirectoryError:
        raise SceneError(f"{label}: is a directory, not a scene file") from None
    except UnicodeDecodeError as err:
        raise SceneError(f"{label}: cannot read: not UTF-8 text ({err.reason})") from None
    except OSError as err:
        raise SceneError(f"{label}: cannot read: {err.strerror or err}") from None


def _parse_toml(text: str, label: str) -> dict[str, Any]:
    """``tomllib.loads`` with the error turned into a one-line SceneError."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"{label}: cannot parse TOML: {_one_line(str(err))}") from None


def _parse_value(text: str) -> object:
    """An override value: a TOML value if it parses as exactly one, else the bare string."""
    if "\n" in text or "\r" in text:
        return text
    try:
        parsed = tomllib.loads(f"v = {text}")
    except tomllib.TOMLDecodeError:
        return text
    return parsed["v"] if list(parsed) == ["v"] else text


def _sections() -> list[str]:
    """All valid section names, in output order."""
    return [*CORE_SCHEMA, PROBLEM_SECTION]


def _check_section_name(section: str, where: str) -> None:
    """Reject an unknown section, suggesting the closest one."""
    if section not in CORE_SCHEMA and section != PROBLEM_SECTION:
        valid = _sections()
        hint = _suggest(section, valid) or f" (sections: {', '.join(valid)})"
        raise SceneError(f"{where}: unknown section {section!r}{hint}")


def _check_top_level(raw: Mapping[str, Any], label: str) -> None:
    """Every top-level entry must be a known section holding a table."""
    for name, value in raw.items():
        if not isinstance(value, dict):
            hint = _suggest_anywhere(name) or ""
            raise SceneError(f"{label}: top-level key {name!r} = {_show(value)} must be inside "
                             f"a [section] table{hint}")
        _check_section_name(name, label)


def _apply_overrides(raw: dict[str, Any], overrides: Iterable[str], ctx: _Context) -> None:
    """Merge ``section.key=value`` overrides into ``raw``, recording where each came from."""
    ctx.sources = {}
    for item in overrides:
        section, key, value = parse_override(item)
        where = f"--set {_one_line(item)}"
        _check_section_name(section, where)
        raw.setdefault(section, {})[key] = value
        ctx.sources[f"{section}.{key}"] = where


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------


def _validate(raw: Mapping[str, Any], ctx: _Context,
              problem_schema: ProblemSchema | None) -> dict[str, dict[str, Any]]:
    """Per-key validation with defaults, then the cross-field checks."""
    for name, schema in CORE_SCHEMA.items():
        _check_unknown_keys(name, schema, raw.get(name, {}), ctx)
    ctx.dim = _check_value("domain.dim", CORE_SCHEMA["domain"]["dim"],
                           raw.get("domain", {}).get("dim", REQUIRED), ctx)
    data = {name: _validate_section(name, schema, raw.get(name, {}), ctx)
            for name, schema in CORE_SCHEMA.items()}
    raw_problem = raw.get(PROBLEM_SECTION, {})
    if problem_schema is None:
        data[PROBLEM_SECTION] = _sorted_tree(raw_problem)
    else:
        keys = _problem_keys(data["meta"]["problem"], problem_schema, ctx.where("meta.problem"))
        _check_unknown_keys(PROBLEM_SECTION, keys, raw_problem, ctx)
        data[PROBLEM_SECTION] = _validate_section(PROBLEM_SECTION, keys, raw_problem, ctx)
    _cross_checks(data, raw, ctx)
    return data


def _check_unknown_keys(section: str, schema: SchemaMap, values: Mapping[str, Any],
                        ctx: _Context) -> None:
    """Reject a key of ``section`` that ``schema`` does not declare, suggesting the closest."""
    for name in values:
        if name not in schema:
            dotted = f"{section}.{name}"
            hint = _suggest(name, schema, prefix=f"{section}.")
            if not hint and section != PROBLEM_SECTION:
                hint = _suggest_anywhere(name)
            if not hint:
                hint = f" (valid keys: {', '.join(schema) or 'none'})"
            raise SceneError(f"{ctx.where(dotted)}: unknown key {dotted!r}{hint}")


def _validate_section(section: str, schema: SchemaMap, values: Mapping[str, Any],
                      ctx: _Context) -> dict[str, Any]:
    """Check the keys of one section and fill in its defaults, in schema order."""
    return {name: _check_value(f"{section}.{name}", key, values.get(name, REQUIRED), ctx)
            for name, key in schema.items()}


def _check_value(dotted: str, key: Key, value: object, ctx: _Context) -> object:
    """The validated (and converted) value of ``dotted``; ``REQUIRED`` means "absent"."""
    if value is REQUIRED:
        return _default(dotted, key, ctx)
    where = ctx.where(dotted)
    if key.is_list:
        return _check_list(dotted, key, value, where, ctx)
    converted = _convert(key.elem, value)
    if converted is None:
        raise SceneError(f"{where}: {dotted} must be {_TYPE_NAMES[key.elem]}, got {_show(value)}")
    _check_scalar(dotted, key, value, converted, where)
    return converted


def _default(dotted: str, key: Key, ctx: _Context) -> object:
    """The default of an absent key (SceneError for a mandatory one)."""
    if key.required:
        doc = f" ({key.doc})" if key.doc else ""
        raise SceneError(f"{ctx.label}: missing required key {dotted!r}{doc}")
    default = key.default
    if isinstance(default, PerDim):
        default = default.expand(ctx.dim or 0)
    if default is None:
        return None
    if key.is_list:
        return [_convert_default(key.elem, v) for v in default]
    return _convert_default(key.elem, default)


def _convert_default(typ: type, value: object) -> object:
    """A schema default converted like a given value (an int default of a float key)."""
    converted = _convert(typ, value)
    return value if converted is None else converted


def _convert(typ: type, value: object) -> object | None:
    """``value`` as ``typ`` (int accepted for float, bool never a number), else ``None``."""
    if isinstance(value, bool):
        return value if typ is bool else None
    if typ is float and isinstance(value, (int, float)):
        return float(value)
    if typ in (int, str) and isinstance(value, typ):
        return value
    return None


def _check_scalar(name: str, key: Key, shown: object, value: Any, where: str) -> None:
    """Finite, among ``key.choices`` and within ``key.lo``/``key.hi``."""
    if isinstance(value, float) and not math.isfinite(value):
        raise SceneError(f"{where}: {name} = {_show(shown)} is not a finite number")
    if key.choices and value not in key.choices:
        options = ", ".join(_show(c) for c in key.choices)
        hint = _suggest(value, key.choices) if isinstance(value, str) else ""
        raise SceneError(f"{where}: {name} = {_show(shown)} is not one of {options}{hint}")
    if isinstance(value, (int, float)) and not isinstance(value, bool) and not key.in_range(value):
        raise SceneError(f"{where}: {name} = {_show(shown)} is out of range "
                         f"(must be {key.range_text()})")


def _check_list(dotted: str, key: Key, value: object, where: str, ctx: _Context) -> list[Any]:
    """A list of ``key.elem`` of the declared length, each entry checked like a scalar."""
    length = ctx.dim if key.length == "dim" else key.length
    if not isinstance(value, list):
        raise SceneError(f"{where}: {dotted} must be {_list_text(key, length, ctx)}, "
                         f"got {_show(value)}")
    converted = [_convert(key.elem, v) for v in value]
    if any(c is None for c in converted) or (length is not None and len(value) != length):
        raise SceneError(f"{where}: {dotted} must be {_list_text(key, length, ctx)}, "
                         f"got {_show(value)}")
    for i, (shown, item) in enumerate(zip(value, converted)):
        _check_scalar(f"{dotted}[{i}]", key, shown, item, where)
    return converted


def _list_text(key: Key, length: int | None, ctx: _Context) -> str:
    """E.g. ``"a list of 2 floats (domain.dim = 2)"``."""
    text = f"a list of {'' if length is None else f'{length} '}{_TYPE_PLURALS[key.elem]}"
    if key.length == "dim":
        origin = f" from {ctx.where('domain.dim')}" if ctx.overridden("domain.dim") else ""
        text += f" (domain.dim = {ctx.dim}{origin})"
    return text


def _problem_keys(name: str, problem_schema: ProblemSchema, where: str) -> SchemaMap:
    """The ``[problem]`` schema of problem ``name`` (SceneError for an unknown problem)."""
    unknown = f"{where}: meta.problem = {_show(name)} is not a known problem"
    if isinstance(problem_schema, Mapping):
        if name not in problem_schema:
            raise SceneError(f"{unknown} (known: {', '.join(sorted(problem_schema))})")
        schema = problem_schema[name]
    else:
        try:
            schema = problem_schema(name)
        except SceneError as err:
            message = str(err)
            raise SceneError(message if message.startswith(where) else f"{where}: {message}") \
                from None
        except KeyError as err:
            detail = err.args[0] if err.args else None
            extra = f" ({detail})" if isinstance(detail, str) and detail != name else ""
            raise SceneError(unknown + extra) from None
    if not isinstance(schema, Mapping) or not all(isinstance(k, Key) for k in schema.values()):
        raise TypeError(f"problem schema of {name!r} must be a mapping of str to Key")
    return schema


def _cross_checks(data: Mapping[str, Mapping[str, Any]], raw: Mapping[str, Any],
                  ctx: _Context) -> None:
    """Checks that involve more than one key (list lengths are checked with each list)."""
    _check_scheme(data["scheme"], raw.get("scheme", {}), ctx)
    _check_smoothing(data["smoothing"], ctx)
    _check_output_times(data["output"]["times"], data["time"]["t_end"], ctx)
    _check_prefix(data["output"]["prefix"], ctx)
    _check_unavailable(data, ctx)
    _check_physics_sections(data, raw, ctx)
    _check_scheme_options(data, ctx)
    _check_refine(data, raw.get("refine", {}), ctx)
    _check_stepping(data, raw.get("time", {}), ctx)


def _acting_physics_keys(data: Mapping[str, Mapping[str, Any]]) -> dict[str, Mapping[str, Key]]:
    """Per physics section, the keys of the implementation the scene selects (the others keep
    their defaults and are not written by :meth:`Scene.to_toml`)."""
    out: dict[str, Mapping[str, Key]] = {}
    for kind, impls in _physics.PHYSICS.items():
        cls = impls[_physics.choice_of(kind, data["physics"])]
        if cls.SECTION:
            out[cls.SECTION] = cls.SCHEMA
    return out


def _check_physics_sections(data: Mapping[str, Mapping[str, Any]], raw: Mapping[str, Any],
                            ctx: _Context) -> None:
    """A key given in a physics module's section must belong to the implementation the scene
    selects (a key of physics that is off would be ignored, so it is refused)."""
    for kind, impls in _physics.PHYSICS.items():
        choice = _physics.choice_of(kind, data["physics"])
        cls = impls[choice]
        for key in raw.get(cls.SECTION, {}) if cls.SECTION else ():
            if key not in cls.SCHEMA:
                dotted = f"{cls.SECTION}.{key}"
                switch = "physics.mhd" if kind == "mhd" else f"physics.{kind}"
                raise SceneError(f"{ctx.where(dotted, switch)}: {dotted} has no effect with {switch} = "
                                 f"{_show(data['physics'][kind])}; leave it out or turn the physics on")
        bad = cls.scene_defect(data)
        if bad is not None:
            raise SceneError(f"{ctx.where(bad[0])}: {bad[1]}")
    if data["physics"]["mhd"] and data["mhd"]["tensile_correction"] != "none" and data["scheme"]["name"] != "sph":
        raise SceneError(f"{ctx.where('mhd.tensile_correction', 'scheme.name')}: mhd.tensile_correction = "
                         f"{_show(data['mhd']['tensile_correction'])} is only meaningful with scheme.name = "
                         f"'sph' (GPM's fitted gradients need no correction)")


def _check_scheme(scheme: Mapping[str, Any], given: Mapping[str, Any], ctx: _Context) -> None:
    """An explicit ``scheme.order`` other than 1, or ``scheme.form`` or ``scheme.weight`` other
    than the default, is meaningless for sph."""
    for key in ("form", "weight"):
        if scheme["name"] == "sph" and key in given and scheme[key] != CORE_SCHEMA["scheme"][key].default:
            raise SceneError(f"{ctx.where('scheme.' + key, 'scheme.name')}: scheme.{key} = "
                             f"{scheme[key]!r} is only meaningful with scheme.name = 'gpm' "
                             f"(leave it out for sph)")
    if scheme["name"] == "sph" and "order" in given and scheme["order"] != 1:
        raise SceneError(f"{ctx.where('scheme.order', 'scheme.name')}: scheme.order = "
                         f"{scheme['order']} is only meaningful with scheme.name = 'gpm' "
                         f"(sph ignores it; leave it out or set it to 1)")


def _check_scheme_options(data: Mapping[str, Mapping[str, Any]], ctx: _Context) -> None:
    sc = data["scheme"]
    if sc["balance"] and (sc["name"] != "gpm" or sc["form"] != "conservative"):
        raise SceneError(f"{ctx.where('scheme.balance', 'scheme.form', 'scheme.name')}: scheme.balance = true "
                         f"is only meaningful with scheme.name = 'gpm' and scheme.form = 'conservative'")
    if sc["fit_damping"] > 0.0 and (sc["name"] != "gpm" or sc["form"] != "gradient"):
        raise SceneError(f"{ctx.where('scheme.fit_damping', 'scheme.form', 'scheme.name')}: scheme.fit_damping = "
                         f"{_show(sc['fit_damping'])} is only implemented for the GPM gradient form")
    if sc["fit_damping"] * data["time"]["cfl"] > 1.0:
        # the damping is explicit: its rate g = C v_sig/h times a step dt <= cfl h/v_sig stays <= 1
        raise SceneError(f"{ctx.where('scheme.fit_damping', 'time.cfl')}: scheme.fit_damping * time.cfl = "
                         f"{_show(sc['fit_damping'] * data['time']['cfl'])} must be <= 1 (the explicit "
                         f"damping's stability)")
    ph = data["physics"]
    if (ph["eos"] == "isothermal") != (ph["cs"] is not None):
        raise SceneError(f"{ctx.where('physics.cs', 'physics.eos')}: physics.cs = {_show(ph['cs'])} with "
                         f"physics.eos = {_show(ph['eos'])}: the isothermal sound speed is given exactly "
                         f"when physics.eos = 'isothermal'")
    switch = data["physics"]["viscosity_switch"]
    form = {"balsara": "gradient", "reconstruct": "conservative"}.get(switch)
    if form is not None and (sc["name"] != "gpm" or sc["form"] != form):
        raise SceneError(f"{ctx.where('physics.viscosity_switch', 'scheme.name', 'scheme.form')}: "
                         f"physics.viscosity_switch = {_show(switch)} is only implemented for the GPM "
                         f"{form} form")


def _check_refine(data: Mapping[str, Mapping[str, Any]], given: Mapping[str, Any], ctx: _Context) -> None:
    """[refine]: a key of merging or splitting is refused while that is off (unless it repeats
    the default), split children must not be close enough to merge again, and each smoothing
    mode has its own split trigger (with fixed h the count can
    fall; with adaptive h the count is kept in range and h grows instead)."""
    rf, mode = data["refine"], data["smoothing"]["mode"]
    schema = CORE_SCHEMA["refine"]
    for switch, keys in (("merge", ("merge_distance",)),
                         ("split", ("split_neighbours", "split_h", "split_offset", "split_levels"))):
        for key in keys:
            if not rf[switch] and key in given and rf[key] != schema[key].default:
                raise SceneError(f"{ctx.where('refine.' + key, 'refine.' + switch)}: refine.{key} = "
                                 f"{_show(rf[key])} has no effect with refine.{switch} = false; leave it out "
                                 f"or set refine.{switch} = true")
    if rf["merge"] and rf["split"] and rf["merge_distance"] >= 2.0 * rf["split_offset"]:
        raise SceneError(f"{ctx.where('refine.merge_distance', 'refine.split_offset')}: refine.merge_distance = "
                         f"{_show(rf['merge_distance'])} must be below 2 * refine.split_offset = "
                         f"{_show(2.0 * rf['split_offset'])} (split children, 2 split_offset h apart, would merge "
                         f"again at the next rebuild)")
    if not rf["split"]:
        return
    need, other = ("split_neighbours", "split_h") if mode == "fixed" else ("split_h", "split_neighbours")
    if rf[other] is not None:
        raise SceneError(f"{ctx.where('refine.' + other, 'smoothing.mode')}: refine.{other} = {_show(rf[other])} "
                         f"is not the split trigger of smoothing.mode = {_show(mode)} (use refine.{need})")
    if rf[need] is None:
        raise SceneError(f"{ctx.where('refine.split', 'smoothing.mode')}: refine.split = true with "
                         f"smoothing.mode = {_show(mode)} requires refine.{need} to be given")


def _check_stepping(data: Mapping[str, Mapping[str, Any]], given: Mapping[str, Any], ctx: _Context) -> None:
    """Individual time steps (gpmtree.timebins) run the kdk integrator with the strict CFL on
    the schemes that evaluate a subset of the particles (GPM in either form, without the
    balance); time.limiter acts only with them."""
    tm = data["time"]
    if tm["cfl_mode"] != "strict" and "cfl_length" in given and tm["cfl_length"] != "nearest":
        raise SceneError(f"{ctx.where('time.cfl_length', 'time.cfl_mode')}: time.cfl_length = "
                         f"{_show(tm['cfl_length'])} has no effect with time.cfl_mode = {_show(tm['cfl_mode'])} "
                         f"(only the strict CFL has a length per particle); leave it out")
    if tm["stepping"] != "individual":
        if "limiter" in given and tm["limiter"] != CORE_SCHEMA["time"]["limiter"].default:
            raise SceneError(f"{ctx.where('time.limiter', 'time.stepping')}: time.limiter = "
                             f"{_show(tm['limiter'])} has no effect with time.stepping = 'global'; leave it out")
        return
    need = [("time.integrator", tm["integrator"] == "kdk", "'kdk'"),
            ("time.cfl_mode", tm["cfl_mode"] == "strict", "'strict' (a step per particle, appendix D)"),
            ("time.dt_fixed", tm["dt_fixed"] == 0.0, "0"),
            ("scheme.name", data["scheme"]["name"] == "gpm", "'gpm'"),
            ("scheme.balance", not data["scheme"]["balance"], "false (the balance is a solve over all particles)")]
    for dotted, ok, want in need:
        if not ok:
            section, _, key = dotted.partition(".")
            raise SceneError(f"{ctx.where(dotted, 'time.stepping')}: {dotted} = {_show(data[section][key])} "
                             f"with time.stepping = 'individual': individual time steps need {dotted} = {want}")


def _check_smoothing(smoothing: Mapping[str, Any], ctx: _Context) -> None:
    """Each smoothing mode needs its own parameter."""
    mode = smoothing["mode"]
    if mode == "fixed" and smoothing["h"] is None:
        raise SceneError(f"{ctx.where('smoothing.mode')}: smoothing.mode = 'fixed' requires "
                         f"smoothing.h (> 0, the kernel support radius) to be given")
    if mode == "neighbours" and smoothing["neighbours"] is None:
        raise SceneError(f"{ctx.where('smoothing.mode')}: smoothing.mode = 'neighbours' "
                         f"requires smoothing.neighbours (>= 4) to be given")
    if mode == "fixed" and not smoothing["reevaluate"]:
        raise SceneError(f"{ctx.where('smoothing.reevaluate', 'smoothing.mode')}: smoothing.reevaluate = false "
                         f"has no effect with smoothing.mode = 'fixed' (h is never reset); leave it out")


def _check_output_times(times: Sequence[float], t_end: float, ctx: _Context) -> None:
    """Snapshot times strictly increasing and within ``[0, time.t_end]``."""
    where = ctx.where("output.times", "time.t_end")
    if any(b <= a for a, b in zip(times, times[1:])):
        raise SceneError(f"{where}: output.times = {_show(times)} must be strictly increasing")
    late = [t for t in times if t > t_end]
    if late:
        raise SceneError(f"{where}: output.times = {_show(times)} has {_show(late[0])} after "
                         f"time.t_end = {_show(t_end)}")


def _check_prefix(prefix: str, ctx: _Context) -> None:
    """``output.prefix`` is a plain file-name stem (see :data:`PREFIX_PATTERN`)."""
    if not PREFIX_PATTERN.fullmatch(prefix):
        raise SceneError(f"{ctx.where('output.prefix')}: output.prefix = {_show(prefix)} must be a "
                         f"plain file-name stem of letters, digits, '_' and '-' (no '/', '..' or "
                         f"'.': snapshots are <prefix>_NNN.hdf5 inside the output folder)")


def _check_unavailable(data: Mapping[str, Mapping[str, Any]], ctx: _Context) -> None:
    """Refuse the values of :data:`UNAVAILABLE` (accepted by the schema, not implemented)."""
    for dotted, (refused, issue) in UNAVAILABLE.items():
        section, _, key = dotted.partition(".")
        value = data[section][key]
        if value in refused:
            default = CORE_SCHEMA[section][key].default
            raise SceneError(f"{ctx.where(dotted)}: {dotted} = {_show(value)} is not available yet "
                             f"(issue '{issue}'); leave it out or set it to {_show(default)}")


# --------------------------------------------------------------------------------------------
# Helpers: suggestions, display, freezing, TOML output
# --------------------------------------------------------------------------------------------


def _suggest(word: str, options: Iterable[Any], prefix: str = "") -> str:
    """``" (did you mean 'x'?)"`` for the closest of ``options``, or ``""``."""
    match = difflib.get_close_matches(str(word), [str(o) for o in options], n=1)
    return f" (did you mean {prefix + match[0]!r}?)" if match else ""


def _suggest_anywhere(name: str) -> str:
    """A suggestion for key ``name`` among the keys of every core section."""
    dotted = {key: f"{section}.{key}" for section, keys in CORE_SCHEMA.items() for key in keys}
    match = difflib.get_close_matches(name, list(dotted), n=1)
    return f" (did you mean {dotted[match[0]]!r}?)" if match else ""


def _show(value: object) -> str:
    """A value for messages, on one line: strings quoted, booleans as TOML writes them."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k} = {_show(v)}" for k, v in value.items()) + "}"
    return _one_line(repr(value)) if isinstance(value, (str, float, int)) else _one_line(str(value))


def _one_line(text: str) -> str:
    """``text`` with control characters escaped, so a message stays on one line."""
    return "".join(ch if ch.isprintable() else ch.encode("unicode_escape").decode("ascii")
                   for ch in str(text))


def _sorted_tree(value: Any) -> Any:
    """Nested tables with their keys sorted (a pass-through [problem] section)."""
    if isinstance(value, Mapping):
        return {k: _sorted_tree(value[k]) for k in sorted(value)}
    if isinstance(value, list):
        return [_sorted_tree(v) for v in value]
    return value


def _freeze(value: Any) -> Any:
    """Read-only copy: mappings to ``MappingProxyType``, lists to tuples."""
    if isinstance(value, Mapping):
        return types.MappingProxyType({k: _freeze(v) for k, v in value.items()})
    if isinstance(value, (list, tuple)):
        return tuple(_freeze(v) for v in value)
    return value


def _thaw(value: Any) -> Any:
    """Mutable copy of a frozen tree: mappings to dicts, tuples to lists."""
    if isinstance(value, Mapping):
        return {k: _thaw(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_thaw(v) for v in value]
    return value


_TOML_ESCAPES: Final = {"\\": "\\\\", '"': '\\"', "\b": "\\b", "\t": "\\t", "\n": "\\n",
                        "\f": "\\f", "\r": "\\r"}


def _toml_string(text: str) -> str:
    """A TOML basic string."""
    out = []
    for ch in text:
        if ch in _TOML_ESCAPES:
            out.append(_TOML_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_key(key: str) -> str:
    """A TOML key: bare when possible, else quoted."""
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else _toml_string(key)


def _toml_value(value: Any) -> str:
    """A TOML value (tables become inline tables)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return repr(value) if math.isfinite(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, (datetime.datetime, datetime.date, datetime.time)):
        return value.isoformat()
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        items = ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()
                          if v is not None)
        return "{ " + items + " }" if items else "{}"
    raise TypeError(f"cannot write {type(value).__name__} as TOML: {value!r}")
