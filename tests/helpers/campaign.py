"""Simulated campaigns as the analysis sees them (RunData), from the simulator's truth and noise model.

The truth is what the simulated rig reads for an ideal balance: OSL with the paper's Table 1
parameters at each density (``models.osl_parameters_at``), or Janssen with its K.  Fill-to-fill
scatter is the simulator's packing-noise effect (``simulator.scenes.effects.PackingNoise``): a deviation
sd(M_e) (sqrt(w) a + sqrt(1 - w) b_k), ``a`` per fill, ``b_k`` AR(1) over the fill's steps, with
sd = saturation_sd_g (M_e(Q=0) / M_inf)^exponent.  No hardware, no database: fast enough for
coverage studies with thousands of fills.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import cache

import numpy as np

import models
from service.repository import RunData
from simulator.scenes.effects import PackingNoise, packing_sd_g

DENSITY_GRID = tuple(round(1.50 + 0.005 * k, 3) for k in range(21))  # 1.500 ... 1.600 g/cm3
DIAMETER_CM = 3.8
PHI_W_DEG = 22.0


@cache
def _table(model: str, params: tuple, masses: tuple[float, ...], overload_g: float) -> tuple[np.ndarray, np.ndarray]:
    """(M_e, M_e(Q=0)/M_inf) of each poured mass (rows) at every grid density (columns)."""
    me, grav = np.empty((len(masses), len(DENSITY_GRID))), np.empty((len(masses), len(DENSITY_GRID)))
    for j, rho in enumerate(DENSITY_GRID):
        p = dict(params) if params else _paper_params(model, rho)
        kw = dict(density_g_cm3=rho, diameter_cm=DIAMETER_CM, phi_w_deg=PHI_W_DEG, tolerance=1e-3)
        pred = models.predict(model, p, mass_total_g=list(masses), overload_g=overload_g, **kw)
        g0 = pred if overload_g == 0 else models.predict(model, p, mass_total_g=list(masses), overload_g=0.0, **kw)
        me[:, j] = pred.mass_apparent_g
        grav[:, j] = np.asarray(g0.mass_apparent_g) / pred.m_inf_g
    return me, grav


def _paper_params(model: str, rho: float) -> dict[str, float]:
    if model == "osl":
        eta1, eta2 = models.osl_parameters_at(rho)
        return {"eta1": eta1, "eta2": eta2}
    if model == "janssen":
        k = models.janssen_k_at(rho)
        return {"m_inf_g": models.janssen_m_inf_g(k=k, density_g_cm3=rho, diameter_cm=DIAMETER_CM,
                                                  phi_w_deg=PHI_W_DEG)}
    raise ValueError(model)


def simulated_runs(
    masses_g: Sequence[float], fills: int | Sequence[int], *, seed: int, model: str = "osl",
    params: dict | None = None, overload_g: float = 0.0, noise: PackingNoise | None = None, first_id: int = 1,
) -> list[RunData]:
    """``fills`` fills (per mass, or one count per mass) of each poured mass, every fill stepping
    through the density grid (with a per-fill offset of up to 2 mg/cm3, as fills never repeat exactly)."""
    noise = noise or PackingNoise()
    rng = np.random.default_rng(seed)
    counts = [fills] * len(masses_g) if isinstance(fills, int) else list(fills)
    runs, rid = [], first_id
    key = tuple(sorted((params or {}).items()))
    table, gravity = _table(model, key, tuple(float(m) for m in masses_g), float(overload_g))
    for values, grav, m_t, count in zip(table, gravity, masses_g, counts):
        for _ in range(count):
            shift = rng.uniform(-0.002, 0.002)
            a = rng.standard_normal()
            b, steps = rng.standard_normal(), []
            for k in range(len(DENSITY_GRID)):
                if k:
                    b = noise.step_correlation * b + math.sqrt(1 - noise.step_correlation**2) * rng.standard_normal()
                sd = packing_sd_g(noise, grav[k], 1.0)
                steps.append(values[k] + sd * (math.sqrt(noise.fill_fraction) * a
                                               + math.sqrt(1 - noise.fill_fraction) * b))
            dens = tuple(rho + shift for rho in DENSITY_GRID)
            runs.append(RunData(rid, float(m_t), float(overload_g), DIAMETER_CM, PHI_W_DEG, None, "completed", False,
                                None, dens, tuple(steps), tuple(True for _ in dens)))
            rid += 1
    return runs


def offset_fill(mass_g: float, z: float, *, run_id: int, model: str = "osl", params: dict | None = None,
                noise: PackingNoise | None = None) -> RunData:
    """One fill of ``mass_g`` that reads the truth + ``z`` packing sd at every density of the grid.

    A fill of known, chosen deviation (z = +-1: a typical fill), so that a test of what one fill does
    to the fits does not depend on a lucky draw."""
    noise = noise or PackingNoise()
    key = tuple(sorted((params or {}).items()))
    (values,), (grav,) = _table(model, key, (float(mass_g),), 0.0)
    steps = tuple(float(v + z * packing_sd_g(noise, g, 1.0)) for v, g in zip(values, grav))
    return RunData(run_id, float(mass_g), 0.0, DIAMETER_CM, PHI_W_DEG, None, "completed", False, None,
                   DENSITY_GRID, steps, tuple(True for _ in steps))
