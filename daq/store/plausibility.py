"""What a step may physically read: the one rule set that ``daq run`` and ``POST /runs`` apply.

The record's ranges (``daq.store.record``) catch typos of one number on its own (a diameter
of 2000 cm).  These rules catch numbers that are each in range but impossible together:

* **apparent mass**: the plate carries at most what was poured on it plus the piston, and it
  cannot pull, so every relaxed M_e lies in ``[-tolerance, M_t + Q + tolerance]``
  (``tolerance`` = ``MASS_TOLERANCE_G`` unless the plan says otherwise: the balance's zero and
  its drift over a fill).  A poured mass typed in kg (``M_t = 0.06`` for 60 g) fails here.
* **bulk density**: a packing of grains of material density rho_s is at most as dense as the
  densest packing of equal spheres, ``rho <= DENSEST_PACKING_FRACTION * rho_s`` (Kepler's
  pi / (3 sqrt 2) = 0.7405; a random close packing reaches only about 0.64), and at least as
  dense as their loosest stable packing, ``rho >= LOOSEST_PACKING_FRACTION * rho_s``.
  Frictional spheres do not pack looser than about 0.55 rho_s (random loose packing, Onoda &
  Liniger 1990); 0.50 leaves room for the looser layer along the wall of a narrow tube (about one
  grain thick: a few per cent of the volume at D/d = 19) and for angular grains.  Below it, the
  tube holds more grains than M_t says (grains added) or M_t is wrong.  The bounds hold when the
  run records its grains' density; the record's own range applies either way.

``daq.procedure.fill`` refuses a step that breaks a rule (the run fails with the message, the
step is not recorded); the service answers 422 naming the step's field, and stores nothing.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

__all__ = ["DENSEST_PACKING_FRACTION", "LOOSEST_PACKING_FRACTION", "MASS_TOLERANCE_G", "Implausible",
           "apparent_mass_problem", "apparent_mass_window_g", "density_ceiling_g_cm3", "density_floor_g_cm3",
           "density_problem", "run_problems"]

MASS_TOLERANCE_G = 0.5  # daq run's default slack (``FillPlan.mass_tolerance_g``), and the upload's
DENSEST_PACKING_FRACTION = math.pi / (3.0 * math.sqrt(2.0))  # Kepler: fcc/hcp, the densest sphere packing
LOOSEST_PACKING_FRACTION = 0.50  # below random loose packing (0.55), with room for the wall layer


@dataclass(frozen=True)
class Implausible:
    """One broken rule: the field (``steps[3].mass_apparent_g``), its value, the limit broken, the sentence."""

    field: str
    value: float
    limit: float
    message: str


def apparent_mass_window_g(mass_total_g: float, overload_g: float,
                           tolerance_g: float = MASS_TOLERANCE_G) -> tuple[float, float]:
    """Return ``(low, high)`` g: the relaxed M_e a column of ``mass_total_g`` under ``overload_g`` can read."""
    return -tolerance_g, mass_total_g + overload_g + tolerance_g


def apparent_mass_problem(mass_apparent_g: float, mass_total_g: float, overload_g: float,
                          tolerance_g: float = MASS_TOLERANCE_G) -> str | None:
    """Return why ``mass_apparent_g`` is impossible for this column (None when it is not).

    The sentence is ``apparent mass 400.000 g is outside [-0.5, M_t + Q + 0.5 = 40.5] g``.
    """
    low, high = apparent_mass_window_g(mass_total_g, overload_g, tolerance_g)
    if low <= mass_apparent_g <= high:
        return None
    return (f"apparent mass {mass_apparent_g:.3f} g is outside [-{tolerance_g:g}, M_t + Q + {tolerance_g:g} = "
            f"{high:g}] g")


def density_ceiling_g_cm3(bead_density_g_cm3: float | None) -> float | None:
    """Return the densest bulk density grains of ``bead_density_g_cm3`` can pack to (None when unknown)."""
    return None if bead_density_g_cm3 is None else DENSEST_PACKING_FRACTION * bead_density_g_cm3


def density_floor_g_cm3(bead_density_g_cm3: float | None) -> float | None:
    """Return the loosest bulk density grains of ``bead_density_g_cm3`` can rest at (None when unknown)."""
    return None if bead_density_g_cm3 is None else LOOSEST_PACKING_FRACTION * bead_density_g_cm3


def density_problem(density_g_cm3: float, bead_density_g_cm3: float | None) -> str | None:
    """Return why a bulk density is impossible for these grains, too dense or too loose (None when it is not).

    No bound applies when the grains' density is unknown.
    """
    ceiling, floor = density_ceiling_g_cm3(bead_density_g_cm3), density_floor_g_cm3(bead_density_g_cm3)
    if ceiling is None or floor is None or floor <= density_g_cm3 <= ceiling:
        return None
    if density_g_cm3 > ceiling:
        return (f"bulk density {density_g_cm3:.4g} g/cm3 exceeds the densest packing of its grains, "
                f"{DENSEST_PACKING_FRACTION:.4f} x bead_density_g_cm3 {bead_density_g_cm3:g} = {ceiling:.4g} g/cm3")
    return (f"bulk density {density_g_cm3:.4g} g/cm3 is below the loosest packing of its grains, "
            f"{LOOSEST_PACKING_FRACTION:.2f} x bead_density_g_cm3 {bead_density_g_cm3:g} = {floor:.4g} g/cm3: "
            "the tube holds more than M_t (grains added) or M_t is wrong")


def run_problems(mass_total_g: float, overload_g: float, bead_density_g_cm3: float | None,
                 steps: Iterable[tuple[float, float]], tolerance_g: float = MASS_TOLERANCE_G) -> list[Implausible]:
    """Return every broken rule of a whole run; ``steps`` yields ``(density_g_cm3, mass_apparent_g)`` in order."""
    found: list[Implausible] = []
    _, high = apparent_mass_window_g(mass_total_g, overload_g, tolerance_g)
    ceiling, floor = density_ceiling_g_cm3(bead_density_g_cm3), density_floor_g_cm3(bead_density_g_cm3)
    for k, (density, mass) in enumerate(steps):
        why = apparent_mass_problem(mass, mass_total_g, overload_g, tolerance_g)
        if why is not None:
            limit = -tolerance_g if mass < 0 else high
            found.append(Implausible(f"steps[{k}].mass_apparent_g", mass, limit,
                                     f"steps[{k}].mass_apparent_g: {why} (M_t = {mass_total_g:g} g, "
                                     f"Q = {overload_g:g} g: check mass_total_g for a unit slip)"))
        why = density_problem(density, bead_density_g_cm3)
        if why is not None and ceiling is not None and floor is not None:
            limit = ceiling if density > ceiling else floor
            found.append(Implausible(f"steps[{k}].density_g_cm3", density, limit, f"steps[{k}].density_g_cm3: {why}"))
    return found
