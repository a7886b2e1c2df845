"""Populate a real SQLite run store through the ORM, as ``daq`` would (no mocks)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np
from sqlalchemy.orm import Session

from daq.store import Run, RunEvent, Step, utc_now

_ids = itertools.count(1)
DIAMETER_CM = 3.8


def add_run(session: Session, *, mass_total_g: float, densities: Sequence[float], masses: Sequence[float],
            overload_g: float = 0.0, phi_w_deg: float | None = 22.0, relaxed: Sequence[bool] | None = None,
            status: str = "completed", diameter_cm: float = DIAMETER_CM) -> Run:
    """Add one run with its steps (daq's shape: source 'daq', one status event) and flush."""
    now = utc_now()
    run = Run(client_id=f"daq-{next(_ids)}-{id(session)}", source="daq", status=status, started_at_utc=now,
              mass_total_g=mass_total_g, overload_g=overload_g, diameter_cm=diameter_cm, phi_w_deg=phi_w_deg)
    area = math.pi * (diameter_cm / 2) ** 2
    flags = relaxed if relaxed is not None else [True] * len(densities)
    run.steps = [Step(step_index=i, taps=5, taps_total=5 * (i + 1), height_mm=10 * mass_total_g / (d * area),
                      density_g_cm3=d, lower_um=30.0, plate_position_um=-30.0 * (i + 1), mass_apparent_g=m,
                      relaxed=ok, relax_time_s=2.0, t_start_s=10.0 * i, t_end_s=10.0 * i + 9, completed_at_utc=now)
                 for i, (d, m, ok) in enumerate(zip(densities, masses, flags))]
    session.add(run)
    session.flush()
    session.add(RunEvent(run_id=run.id, at_utc=now, kind="status", detail=status))
    session.flush()
    return run


def janssen_me(m_t: float, m_inf: float, q: float = 0.0) -> float:
    """Janssen's closed form, written here independently of models: M_inf(1-e^-x) + Q e^-x."""
    x = m_t / m_inf
    return m_inf * (1.0 - math.exp(-x)) + q * math.exp(-x)


def janssen_campaign(session: Session, *, m_inf_g: float = 60.0, spread_g: float = 1.0,
                     masses_g: Sequence[float] = (10, 25, 50, 75, 100, 150, 200), overload_g: float = 0.0,
                     densities: Sequence[float] = (1.50, 1.52, 1.54, 1.56, 1.58)) -> dict[float, float]:
    """Three runs per M_t whose M_e at every density is Janssen's value -spread, 0, +spread.

    So at any rho* inside the density span the ensemble mean is exactly Janssen's M_e(M_t, Q)
    and Delta (sample std, ddof=1) is exactly ``spread_g``.  Returns {M_t: expected mean}.
    """
    expected = {}
    for m_t in masses_g:
        me = janssen_me(m_t, m_inf_g, overload_g)
        expected[float(m_t)] = me
        for offset in (-spread_g, 0.0, spread_g):
            add_run(session, mass_total_g=m_t, overload_g=overload_g, densities=densities,
                    masses=[me + offset] * len(densities))
    return expected


def linear_in_density(values_at: float, slope: float, densities: Sequence[float], rho0: float) -> list[float]:
    return list(values_at + slope * (np.asarray(densities) - rho0))
