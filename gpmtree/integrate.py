"""Time integrators, registered by name (``time.integrator`` in the scene).

Each integrator advances the local particles of a ``Simulation`` by dt, given the rates at the
current state (``sim.rates``), and leaves ``sim.rates`` evaluated at the new state, so every
step costs ``evaluations`` calls of the force kernel.

* ``euler``: forward Euler, first order, one evaluation (the paper's scheme, sec. 5);
* ``kdk``: kick-drift-kick leapfrog with a predicted velocity/energy/density for the force
  evaluation and a trapezoidal correction (as in Phantom), second order, one evaluation;
* ``rk2``: Heun's predictor-corrector, second order, two evaluations.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from gpmtree.driver import Simulation


class Integrator(Protocol):
    evaluations: int

    def step(self, sim: "Simulation", dt: float) -> None: ...


class Euler:
    evaluations = 1

    def step(self, sim: "Simulation", dt: float) -> None:
        p, r, n = sim.p, sim.rates, sim.p.nloc
        p.pos[:, :n] += dt * p.vel[:, :n]
        p.vel[:, :n] += dt * r.acc
        if r.drho is not None:
            p.rho[:n] += dt * r.drho
        p.u[:n] += dt * r.du
        sim.rates = sim.evaluate()


class KDK:
    evaluations = 1

    def step(self, sim: "Simulation", dt: float) -> None:
        p, r0, n = sim.p, sim.rates, sim.p.nloc
        half = 0.5 * dt
        vh = p.vel[:, :n] + half * r0.acc
        uh = p.u[:n] + half * r0.du
        rh = p.rho[:n] + half * r0.drho if r0.drho is not None else None
        p.pos[:, :n] += dt * vh
        p.vel[:, :n] = vh + half * r0.acc
        p.u[:n] = uh + half * r0.du
        if rh is not None:
            p.rho[:n] = rh + half * r0.drho
        r1 = sim.evaluate()
        p.vel[:, :n] = vh + half * r1.acc
        p.u[:n] = uh + half * r1.du
        if rh is not None:
            p.rho[:n] = rh + half * r1.drho
        sim.rates = r1


class RK2:
    evaluations = 2

    def step(self, sim: "Simulation", dt: float) -> None:
        p, r0, n = sim.p, sim.rates, sim.p.nloc
        x0, v0, u0 = p.pos[:, :n].copy(), p.vel[:, :n].copy(), p.u[:n].copy()
        rho0 = p.rho[:n].copy()
        p.pos[:, :n] = x0 + dt * v0
        p.vel[:, :n] = v0 + dt * r0.acc
        p.u[:n] = u0 + dt * r0.du
        if r0.drho is not None:
            p.rho[:n] = rho0 + dt * r0.drho
        rp = sim.evaluate()
        half = 0.5 * dt
        p.pos[:, :n] = x0 + half * (v0 + p.vel[:, :n])
        p.vel[:, :n] = v0 + half * (r0.acc + rp.acc)
        p.u[:n] = u0 + half * (r0.du + rp.du)
        if r0.drho is not None:
            p.rho[:n] = rho0 + half * (r0.drho + rp.drho)
        sim.rates = sim.evaluate()


INTEGRATORS: dict[str, type] = {"euler": Euler, "kdk": KDK, "rk2": RK2}
