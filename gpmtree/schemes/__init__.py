"""Hydro schemes behind one contract, chosen at run time (``scheme.name`` in the scene).

A scheme turns the particles (local + refreshed ghosts) and a neighbour list into rates:
``rates(p, nl, phys) -> HydroRates``.  It declares the list mode it needs and whether it
evolves density (GPM: continuity equation) or computes it (SPH: summation).  Tests
parametrize over ``SCHEMES``, so a registered scheme is tested at once.
"""

from __future__ import annotations

from gpmtree.schemes.base import Physics, Scheme
from gpmtree.schemes.gpm import GPM, GPMConservative
from gpmtree.schemes.sph import SPH

SCHEMES: dict[str, type[Scheme]] = {"gpm": GPM, "sph": SPH}


#: GPM's forms (``scheme.form``): the paper's gradient form and the conservative (adjoint) one.
GPM_FORMS: dict[str, type[Scheme]] = {"gradient": GPM, "conservative": GPMConservative}


def make_scheme(name: str, order: int = 1, form: str = "gradient", weight: str = "gaussian",
                balance: bool = False, fit_damping: float = 0.0, reconstruct: bool = False) -> Scheme:
    if name == "gpm":
        options = {"balance": True} if balance else {}  # the conservative form's options
        if reconstruct:
            options["reconstruct"] = True
        if fit_damping > 0.0:  # the gradient form's (the scene refuses it elsewhere)
            options["fit_damping"] = fit_damping
        return GPM_FORMS[form](order=order, weight=weight, **options)
    return SCHEMES[name](order=order)


__all__ = ["GPM_FORMS", "SCHEMES", "Physics", "Scheme", "make_scheme"]
