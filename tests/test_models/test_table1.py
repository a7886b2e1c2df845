"""Table 1's parameters between its rows: the plain-Python PCHIP against scipy's PchipInterpolator."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.interpolate import PchipInterpolator

from models import janssen_k_at, osl_parameters_at
from models.table1 import TABLE1

RHO = [r.density_g_cm3 for r in TABLE1]


@pytest.mark.parametrize("column", ["eta1", "eta2", "janssen_k"])
def test_between_the_rows_the_values_are_scipys_pchip_to_the_last_bit(column):
    reference = PchipInterpolator(RHO, [getattr(r, column) for r in TABLE1], extrapolate=False)
    for rho in np.linspace(RHO[0], RHO[-1], 2001):
        ours = osl_parameters_at(rho)[column == "eta2"] if column != "janssen_k" else janssen_k_at(rho)
        assert ours == float(reference(rho)), rho


def test_the_rows_themselves_and_the_held_ends():
    for row in TABLE1:  # through every published value (the last row to a rounding: it ends an interval)
        assert osl_parameters_at(row.density_g_cm3) == pytest.approx((row.eta1, row.eta2), rel=1e-15)
        assert janssen_k_at(row.density_g_cm3) == pytest.approx(row.janssen_k, rel=1e-15)
    assert osl_parameters_at(1.40) == (TABLE1[0].eta1, TABLE1[0].eta2)
    assert janssen_k_at(1.70) == TABLE1[-1].janssen_k


def test_a_simulated_rig_opens_without_scipy_interpolate():
    code = ("import sys, simulator; simulator.open_rig('x', scene='paper', seed=0); "
            "print(sorted(m for m in sys.modules if m.startswith('scipy')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "scipy.interpolate" not in out, out
