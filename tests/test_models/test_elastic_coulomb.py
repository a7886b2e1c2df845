"""The Coulomb-wall elastic column (models.elastic.coulomb): its limits, on coarse meshes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models import predict
from models.elastic import coulomb, fem
from models.elastic import model as elastic_model

MU = math.tan(math.radians(22.0))
NU = 0.3


def test_zero_and_tiny_lowering_leave_the_column_unmobilised() -> None:
    h = coulomb.lowering_history(3.0, NU, MU, 1e-3, pressure=0.5, steps=4)
    assert h.plate_force[0] == h.applied  # the unmobilised state carries everything on the plate
    assert h.plate_force[-1] == pytest.approx(h.applied, rel=2e-3)
    assert h.slipping[-1] < 0.5
    pred = predict("elastic_coulomb", {"nu": NU, "lower_um": 0.0, "youngs_modulus_pa": 1e7},
                   mass_total_g=[30.0], overload_g=10.0, density_g_cm3=1.51, diameter_cm=3.8, phi_w_deg=22.0)
    assert pred.mass_apparent_g[0] == 40.0


def test_without_wall_friction_the_plate_carries_the_weight_and_the_overload() -> None:
    h = coulomb.lowering_history(3.0, NU, 1e-9, 50.0, pressure=1.0, steps=6)
    assert np.allclose(h.plate_force, h.applied, rtol=1e-6)


def test_large_lowering_reaches_the_fully_mobilised_elastic_column() -> None:
    height = 4.0
    h = coulomb.lowering_history(height, NU, MU, 200.0, steps=16)
    elastic = fem.solve_column(height, NU, MU, n_r=4, loads=((1.0, 0.0),)).loads[0].plate_force
    assert h.converged.all()
    assert h.slipping[-1] + h.separated[-1] == pytest.approx(1.0)  # nothing sticks any more
    # the Coulomb wall lets the top few nodes leave the wall where the elastic baseline pulls on it, so it
    # reads a little more; the difference is bounded by the friction the baseline hangs on that zone
    assert elastic <= h.plate_force[-1] <= elastic + 0.01 * h.applied
    assert h.plate_force[-1] == pytest.approx(h.plate_force[-2], rel=1e-6)  # sliding on: nothing changes


def test_mobilisation_unloads_the_plate_monotonically_under_a_steady_lowering() -> None:
    h = coulomb.lowering_history(4.0, NU, MU, 50.0, pressure=1.0, steps=12)
    assert np.all(np.diff(h.plate_force) <= 1e-9 * h.applied)
    assert h.slipping[1] < h.slipping[-1]


def test_the_final_state_obeys_coulomb_and_the_vertical_balance() -> None:
    h = coulomb.lowering_history(4.0, NU, MU, 1.0, pressure=1.0, steps=10)
    assert np.allclose(h.plate_force + h.wall_friction, h.applied, rtol=1e-9)
    inner = h.wall_z < h.height_r  # the bottom corner moves with the plate
    scale = float(np.abs(h.normal).max())
    contact = inner & (h.state != coulomb.SEPARATED)
    assert np.all(h.normal[contact] >= -1e-9 * scale)  # no tension
    assert np.all(np.abs(h.friction[contact]) <= MU * h.normal[contact] + 1e-9 * scale)  # inside the cone
    slip = inner & (h.state == coulomb.SLIP)
    assert slip.any() and np.allclose(np.abs(h.friction[slip]), MU * h.normal[slip], atol=1e-9 * scale)
    apart = inner & (h.state == coulomb.SEPARATED)
    assert np.all(h.u_r[apart] <= 1e-12) and np.allclose(h.normal[apart], 0.0, atol=1e-12 * scale)
    assert (inner & (h.state == coulomb.STICK)).any()  # lowering 1 leaves part of this column stuck


@pytest.mark.slow
def test_a_fully_mobilised_wall_gives_no_sticking_warning_and_a_partly_stuck_one_does() -> None:
    # a 3 R column (M_t = 3 rho pi R^3): with nothing sticking, 1 - slipping - separated left 2.8e-17 here,
    # which passed "> 0" and reported "friction not fully mobilised at 1 of 1 points (up to 0% ...)"
    rho, diameter = 1.55, 3.8
    m_t = 3.0 * rho * math.pi * (diameter / 2.0) ** 3
    kw = dict(mu_w=MU, density_g_cm3=rho, diameter_cm=diameter, mass_total_g=np.array([m_t]),
              overload_g=np.array([0.0]))
    per_um = coulomb.lowering_dimensionless(1.0, 1e7, rho, diameter)
    history = coulomb.lowering_history(3.0, NU, MU, 200.0, n_r=8)
    assert history.sticking[-1] == 0.0  # the independent count: no wall node sticks after a lowering of 200
    far = elastic_model.coulomb_evaluate(NU, 200.0 / per_um, 1e7, **kw)
    assert not [w for w in far.warnings if "not fully mobilised" in w]
    near = elastic_model.coulomb_evaluate(NU, 0.5 / per_um, 1e7, **kw)
    stuck = [w for w in near.warnings if "not fully mobilised" in w]
    assert len(stuck) == 1 and "at 1 of 1 points" in stuck[0] and "up to 0%" not in stuck[0]
