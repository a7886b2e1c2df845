"""The elastic column with a Coulomb wall, driven by lowering the plate: the contact problem.

Same medium, units and conventions as ``models.elastic.fem`` (z down, compressive stress positive,
R = 1, rho g = 1, Young's modulus E = 1, so displacements are in rho g R^2 / E).  The wall r = R is
rigid and unilateral, with Coulomb friction of coefficient mu_w = tan phi_w.  At each wall node, with
N = normal force of the wall on the grains (>= 0 in contact) and T = its upward friction force
(node-wise, from the consistent nodal reactions):

    contact, stick:   u_r = 0, u_z = its stick position,      |T| <= mu_w N
    contact, slip:    u_r = 0, T = s mu_w N (s = +1: the grains slide down and friction holds them up)
    separated:        N = T = 0, u_r <= 0 (the grains have left the wall: no tension)

History.  The *unmobilised* state is the filled column at rest on the plate with no wall shear
(sigma_rz = 0 on the wall, so the plate carries M_t + Q); it stands for the packing after pouring and
tapping, before the plate is lowered.  Every wall node then sticks where it is, and the plate is
lowered by ``lowering`` = delta E / (rho g R^2) in increments.  At each increment the stick / slip /
separated sets are found by an active-set iteration (a node that sticks with |T| > mu_w N starts
slipping in the direction of T; one that slips backwards sticks; a node in tension separates; a
separated node that would enter the wall comes back into stick contact), each pass being one linear
Petrov-Galerkin solve as in the ``elastic`` model.  Small lowering: nothing slips, M_e = M_t + Q.
Large lowering: the whole wall slips and the column is the ``elastic`` baseline (apart from the few
nodes near the free surface that separate where the baseline would pull on the wall).  M_e is not
linear in Q: each (M_t, Q) is its own history.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from . import fem

STICK, SLIP, SEPARATED = 0, 1, 2
MAX_PASSES = 80
DEFAULT_STEPS = 24


@dataclass(frozen=True)
class History:
    """M_e along a lowering history of one column (one overload)."""

    height_r: float
    nu: float
    mu_w: float
    pressure: float  # top pressure q in rho g R
    lowering: NDArray[np.float64]  # delta E / (rho g R^2) after each increment (0 first)
    plate_force: NDArray[np.float64]  # rho g R^3, 2 pi included
    applied: float  # weight + overload, rho g R^3
    slipping: NDArray[np.float64]  # fraction of the wall nodes slipping after each increment
    separated: NDArray[np.float64]  # fraction separated
    sticking: NDArray[np.float64]  # fraction still sticking, counted (1 - slipping - separated leaves float residue)
    converged: NDArray[np.bool_]  # the active set settled within MAX_PASSES
    state: NDArray[np.int64]  # final state of each wall node (top to bottom)
    wall_z: NDArray[np.float64]
    wall_friction: NDArray[np.float64]  # upward force of the wall after each increment, rho g R^3
    normal: NDArray[np.float64]  # final nodal normal force of the wall on each node (>= 0 in contact)
    friction: NDArray[np.float64]  # final nodal upward friction on each node
    u_r: NDArray[np.float64]  # final radial displacement of each wall node (<= 0: on or off the wall)


def lowering_history(height_r: float, nu: float, mu_w: float, lowering_max: float, *, pressure: float = 0.0,
                     top: str = "free", bottom: str = "frictionless", n_r: int = 4, steps: int = DEFAULT_STEPS,
                     targets: NDArray[np.float64] | None = None) -> History:
    """Lower the plate of the unmobilised column from 0 to ``lowering_max`` in ``steps`` increments
    (geometric above lowering_max/1000, so that the first slip is resolved), or through the increasing
    lowerings ``targets`` if given."""
    if top not in fem.TOPS or bottom not in fem.BOTTOMS:
        raise ValueError(f"top={top!r} must be one of {fem.TOPS}, bottom={bottom!r} one of {fem.BOTTOMS}")
    cs = fem.column_system(height_r, nu, n_r)
    f = cs.f_gravity + pressure * cs.f_pressure
    applied = math.pi * (height_r + pressure)
    base = fem.plate_and_axis(cs, bottom)
    tied = (~cs.is_r & cs.on_top) if top == "piston" else None
    wall = cs.wall_nodes
    corner = cs.on_plate[wall]  # moves with the plate
    n_w = wall.size
    # the unmobilised state: frictionless wall
    fixed0 = base | (cs.is_r & cs.on_wall)
    tests0 = wall[~corner]
    u, _ = fem.solve_constrained(cs, f, fixed0, np.zeros(f.size), tests0, np.zeros(tests0.size), tied)
    anchor = u[wall].copy()
    state = np.full(n_w, STICK)
    sign = np.ones(n_w)
    lowerings = [0.0]
    plates = [applied]
    frictions = [0.0]
    normal = friction = np.zeros(n_w)
    slipping, separated, sticking, ok = [0.0], [0.0], [1.0], [True]
    if targets is None:
        targets = np.geomspace(lowering_max * 1e-3, lowering_max, steps) if lowering_max > 0.0 else np.zeros(0)
    for delta in targets:
        for _ in range(MAX_PASSES):
            u, reaction = _solve_state(cs, f, base, tied, wall, corner, state, sign, anchor, delta, mu_w)
            normal = -reaction[wall - 1]
            friction = -reaction[wall]
            changed = _update(state, sign, anchor, normal, friction, u[wall], u[wall - 1], corner, mu_w)
            if not changed:
                break
        ok.append(not changed)
        moved = state != STICK
        anchor[moved] = u[wall][moved]
        plate, wall_force = fem.split_reactions(cs, reaction, np.where(state == SLIP, sign * mu_w, 0.0),
                                                stuck=state == STICK)
        lowerings.append(float(delta))
        plates.append(plate)
        frictions.append(wall_force)
        slipping.append(float(np.mean(state[~corner] == SLIP)))
        separated.append(float(np.mean(state[~corner] == SEPARATED)))
        sticking.append(float(np.mean(state[~corner] == STICK)))
    return History(height_r, nu, mu_w, pressure, np.array(lowerings), np.array(plates), applied,
                   np.array(slipping), np.array(separated), np.array(sticking), np.array(ok), state, cs.wall_z,
                   np.array(frictions), normal, friction, u[wall - 1])


def _solve_state(cs, f, base, tied, wall, corner, state, sign, anchor, delta, mu_w):
    fixed = base.copy()
    values = np.zeros(f.size)
    values[~cs.is_r & cs.on_plate] = delta
    contact = (state != SEPARATED) | corner
    fixed[wall[contact] - 1] = True  # u_r = 0 where in contact
    stick = (state == STICK) & ~corner
    fixed[wall[stick]] = True
    values[wall[stick]] = anchor[stick]
    slip = (state == SLIP) & ~corner
    return fem.solve_constrained(cs, f, fixed, values, wall[slip], sign[slip] * mu_w, tied)


def _update(state, sign, anchor, normal, friction, u_z, u_r, corner, mu_w) -> bool:
    """One active-set update (in place); True if any node changed state.  A node that stops slipping
    or comes back to the wall sticks where it is now."""
    tol = 1e-10 * max(1.0, float(np.abs(normal).max()))
    new = state.copy()
    stick, slipping, apart = state == STICK, state == SLIP, state == SEPARATED
    new[stick & (np.abs(friction) > mu_w * normal + tol)] = SLIP
    sign[stick & (new == SLIP)] = np.sign(friction[stick & (new == SLIP)])
    back = slipping & (sign * (u_z - anchor) < -tol)  # sliding against its friction: it sticks
    new[back] = STICK
    new[(stick | slipping) & (normal < -tol)] = SEPARATED
    touch = apart & (u_r > tol)  # would enter the wall: back in contact, sliding with the column
    new[touch] = SLIP
    sign[touch] = 1.0
    anchor[back] = u_z[back]
    new[corner] = STICK
    changed = bool((new != state).any())
    state[:] = new
    return changed


def lowering_dimensionless(lower_um: float, youngs_modulus_pa: float, density_g_cm3: float,
                           diameter_cm: float) -> float:
    """delta E / (rho g R^2) for a lowering in um, E in Pa, rho in g/cm3 and D in cm (g = 9.81 m/s2)."""
    rho_kg_m3 = density_g_cm3 * 1000.0
    radius_m = diameter_cm / 200.0
    return lower_um * 1e-6 * youngs_modulus_pa / (rho_kg_m3 * 9.81 * radius_m**2)
