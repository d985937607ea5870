"""Scene-key declarations (:class:`Key`), shared by the scene schema and the modules that own
sections of it (gpmtree.physics, the problem generators); a leaf module, so that those can
declare their keys without importing gpmtree.scene."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final, TypeAlias

__all__ = ["LIST_BOOL", "LIST_FLOAT", "LIST_INT", "REQUIRED", "Key", "KeyType", "PerDim"]


class _Required:
    """Type of the :data:`REQUIRED` sentinel (a mandatory key has no default)."""

    _instance: _Required | None = None

    def __new__(cls) -> _Required:
        if cls._instance is None:
            cls._instance = super().__new__(cls)
        return cls._instance

    def __repr__(self) -> str:
        return "REQUIRED"

    def __reduce__(self) -> str:
        return "REQUIRED"


REQUIRED: Final = _Required()
"""Default of a mandatory key: leaving it out of the scene is an error."""


@dataclass(frozen=True)
class PerDim:
    """Default of a ``length="dim"`` list: ``fill`` repeated ``domain.dim`` times."""

    fill: object

    def expand(self, dim: int) -> list[object]:
        """The default list for a ``dim``-dimensional domain."""
        return [self.fill] * dim


_SCALAR_TYPES: Final = (float, int, bool, str)

KeyType: TypeAlias = "type | tuple[str, type]"


@dataclass(frozen=True)
class Key:
    """Declaration of one scene key.

    ``type`` is ``float``, ``int``, ``bool``, ``str`` or ``("list", T)`` for a list of ``T``
    (one of the four scalar types).  ``default`` is the value used when the key is absent:
    :data:`REQUIRED` for a mandatory key, ``None`` for "not given", a :class:`PerDim` for a
    ``length="dim"`` list whose default depends on ``domain.dim``, or a plain value.
    ``choices``, ``lo``/``hi`` (with ``lo_open``/``hi_open`` for strict bounds) constrain a
    scalar or every entry of a list; ``length`` (an int, or ``"dim"`` for ``domain.dim``
    entries) fixes the length of a list.
    """

    type: KeyType
    default: object
    doc: str
    choices: tuple = ()
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    length: str | int | None = None

    def __post_init__(self) -> None:
        """Reject malformed declarations (a programming error, hence ``TypeError``)."""
        elem = self.elem
        if elem not in _SCALAR_TYPES:
            raise TypeError(f"Key type must be float, int, bool, str or ('list', T): {self.type!r}")
        if self.length is not None:
            if not self.is_list:
                raise TypeError("Key.length is only meaningful for a list type")
            if self.length != "dim" and not (isinstance(self.length, int) and self.length >= 0):
                raise TypeError(f"Key.length must be an int >= 0 or 'dim': {self.length!r}")
        if (self.lo is not None or self.hi is not None) and elem not in (int, float):
            raise TypeError("Key.lo/hi are only meaningful for int or float values")
        if isinstance(self.default, PerDim) and self.length != "dim":
            raise TypeError("a PerDim default needs length='dim'")
        if not isinstance(self.choices, tuple):
            raise TypeError("Key.choices must be a tuple")

    @property
    def is_list(self) -> bool:
        """Whether the value is a list."""
        return isinstance(self.type, tuple)

    @property
    def elem(self) -> type:
        """The scalar type (of the value, or of each entry of a list)."""
        if isinstance(self.type, tuple):
            if len(self.type) != 2 or self.type[0] != "list":
                raise TypeError(f"Key list type must be ('list', T): {self.type!r}")
            return self.type[1]
        return self.type

    @property
    def required(self) -> bool:
        """Whether the key must be given."""
        return self.default is REQUIRED

    def range_text(self) -> str:
        """The bounds in words, e.g. ``"> 0 and <= 1"`` ("" when unbounded)."""
        parts = []
        if self.lo is not None:
            parts.append(f"{'>' if self.lo_open else '>='} {_num(self.lo)}")
        if self.hi is not None:
            parts.append(f"{'<' if self.hi_open else '<='} {_num(self.hi)}")
        return " and ".join(parts)

    def in_range(self, value: float) -> bool:
        """Whether ``value`` lies within ``lo``/``hi``."""
        if self.lo is not None and (value <= self.lo if self.lo_open else value < self.lo):
            return False
        if self.hi is not None and (value >= self.hi if self.hi_open else value > self.hi):
            return False
        return True


LIST_FLOAT: Final = ("list", float)
LIST_INT: Final = ("list", int)
LIST_BOOL: Final = ("list", bool)


def _num(x: float) -> str:
    """A bound for messages: ``1.0`` as ``1``, ``0.5`` as ``0.5``."""
    return f"{x:g}"
