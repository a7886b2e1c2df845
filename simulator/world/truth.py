"""The true apparent mass of the simulated column, from ``models`` (OSL by default).

``TruthModel.apparent_mass_g(M_t, Q, rho)`` is what an ideal balance under a fully mobilised
column reads. Parameters come from the scene (fixed) or from the paper's Table 1 at the
current density (``models.osl_parameters_at`` / ``models.janssen_k_at``, ends held).

Evaluation. Janssen is a closed form, evaluated exactly. OSL-3D is a numerical march, so
``models.predict`` is called once per density node (every ``DENSITY_STEP_G_CM3``; Table 1's
rows fall on nodes) on a grid of poured masses (every ``MASS_STEP_G``), and the result is
interpolated bilinearly (error below 1e-3 g). M_e is linear in Q (``M_inf f0 + Q fQ``), so two
calls per node (Q = 0 and Q = ``overload_max_g``) cover every overload. The tables are cached
for the whole process: a campaign of hundreds of fills costs the few dozen calls of its first
rig; and on disk (``truth_cache``), so that the next process does not compute them again.

Elastic (``[truth] model = "elastic"``, nu fixed by the scene). ``M_e = M_inf f0(x) + Q fQ(x)`` with
``x = M_t / M_inf`` and ``M_inf = rho pi D^3 (1 - nu) / (16 mu_w nu)``: at fixed nu, f0 and fQ do not
depend on the density, and M_inf is proportional to it. So ``models.predict('elastic')`` is called
twice per process (Q = 0 and Q > 0) on a grid in x (every ``X_STEP``), and the result is interpolated
linearly in x and scaled by M_inf(rho) (error below 1e-4 g). Only the elastic model is loaded for
it (its table and finite elements, not OSL's compiled march), and only OSL's for an OSL truth.

What the truth vouches for. ``predict`` flags every value whose estimated error exceeds a
tolerance; the simulator asks for ``TRUTH_TOLERANCE`` = 1e-3 of M_inf (about 0.05 g, 60 times
below the paper's packing dispersion at saturation; the default 1e-4 flags f0 from the first
front return x_1 ~ 2 on). A scene is refused at load time (:meth:`TruthModel.check_range`)
unless, at every density it can reach,

* pours without overload up to ``rig.mass_total_max_g`` are converged, and
* pours under the piston up to ``rig.overload_mass_total_max_g`` are converged with
  Q = ``rig.overload_max_g`` and the load is compatible (no tension in the bulk of the column,
  which OSL-3D predicts once the corner front has focused on the axis, docs/theory/osl.md, 'Axis focusing').
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import models

from ..scenes import Scene
from ..scenes.spec import SceneError
from . import truth_cache

TRUTH_TOLERANCE = 1e-3  # predict's tolerance on f0 and fQ (fraction of M_inf)
DENSITY_STEP_G_CM3 = 0.005
MASS_STEP_G = 0.5
X_STEP = 0.0025  # elastic: grid step in x = M_t / M_inf (linear interpolation error ~ f'' X_STEP^2 / 8 M_inf)
X_TOP_MIN = 10.0  # elastic: the grid reaches at least this x (7 M_inf beyond the paper's deepest pour)
ELASTIC_REFERENCE_DENSITY_G_CM3 = 1.0  # elastic: f0, fQ are computed at this density and hold at any


@dataclass(frozen=True)
class _Node:
    """OSL tables at one density node: M_e(Q=0) and dM_e/dQ on the mass grid, and their limits."""

    gravity_g: tuple[float, ...]
    per_overload: tuple[float, ...]
    gravity_ok_to_g: float  # largest grid mass up to which Q = 0 values are converged
    loaded_ok_to_g: float  # same with Q = overload_max_g
    incompatible: str | None  # predict's warning if that overload puts the bulk in tension


@dataclass(frozen=True)
class _XTable:
    """Elastic truth at fixed nu: f0 and fQ on the grid x = 0, X_STEP, ... up to ``x_top``, and limits."""

    x_top: float
    f0: tuple[float, ...]
    fq: tuple[float, ...]
    f0_ok_to_x: float  # largest grid x up to which f0 is converged
    fq_ok_to_x: float  # same for fQ
    m_inf_per_density: float  # M_inf / rho (g per g/cm3): M_inf is proportional to rho at fixed nu


_TABLES: dict[tuple, _Node] = {}  # process-wide cache, keyed by truth setup and node
_X_TABLES: dict[tuple, _XTable] = {}  # process-wide cache, keyed by the elastic truth's setup


class TruthModel:
    """Noise-free apparent mass of the scene's column (see the module docstring).

    Parameters
    ----------
    scene : Scene
        Uses ``scene.truth`` (model, fixed parameters) and ``scene.rig`` (D, phi_w, mass limits).
    """

    def __init__(self, scene: Scene) -> None:
        rig = scene.rig
        self.model = scene.truth.model
        self._fixed = dict(scene.truth.params) if scene.truth.params else None
        self.diameter_cm = rig.diameter_cm
        self.phi_w_deg = rig.phi_w_deg
        self._mass_max_g = rig.mass_total_max_g
        self._overload_max_g = rig.overload_max_g
        self._overload_mass_max_g = min(rig.overload_mass_total_max_g, rig.mass_total_max_g)
        if self._fixed is not None:
            self._check_admissible()

    # -- parameters ---------------------------------------------------------------------
    def parameters_at(self, density_g_cm3: float) -> dict[str, float]:
        """Return the truth model's parameters at a density (fixed, or Table 1 interpolated)."""
        if self._fixed is not None:
            return dict(self._fixed)
        if self.model == "osl":
            eta1, eta2 = models.osl_parameters_at(density_g_cm3)
            return {"eta1": eta1, "eta2": eta2}
        return {"k": models.janssen_k_at(density_g_cm3)}

    def m_inf_g(self, density_g_cm3: float) -> float:
        """Return the model's own deep asymptote M_inf (g) at a density."""
        p = self.parameters_at(density_g_cm3)
        column: dict[str, Any] = {"density_g_cm3": density_g_cm3, "diameter_cm": self.diameter_cm,
                                  "phi_w_deg": self.phi_w_deg}
        if self.model == "osl":
            return models.osl_m_inf_g(eta1=p["eta1"], eta2=p["eta2"], **column)
        if self.model == "elastic":
            return self.x_table().m_inf_per_density * density_g_cm3
        return p["m_inf_g"] if "m_inf_g" in p else models.janssen_m_inf_g(k=p["k"], **column)

    def describe(self, density_g_cm3: float) -> dict[str, Any]:
        """Return the truth at a density: model, parameters, M_inf, limits and how it is evaluated."""
        return {
            "model": self.model,
            "params": self.parameters_at(density_g_cm3),
            "m_inf_g": self.m_inf_g(density_g_cm3),
            "density_g_cm3": float(density_g_cm3),
            "diameter_cm": self.diameter_cm,
            "phi_w_deg": self.phi_w_deg,
            "mass_total_max_g": self._mass_max_g,
            "overload_max_g": self._overload_max_g,
            "overload_mass_total_max_g": self._overload_mass_max_g,
            "evaluation": self._evaluation(),
        }

    def _evaluation(self) -> str:
        if self.model == "janssen":
            return "models.janssen_apparent_mass_g (closed form)"
        if self.model == "elastic":
            return (f"models.predict('elastic') tabulated once in x = M_t/M_inf every {X_STEP} (f0, fQ do not "
                    f"depend on the density at fixed nu), linear interpolation, M_inf proportional to rho")
        return (f"models.predict (tolerance {TRUTH_TOLERANCE:g} of M_inf) tabulated every "
                f"{DENSITY_STEP_G_CM3} g/cm3 and {MASS_STEP_G} g, bilinear interpolation")

    # -- values ------------------------------------------------------------------------
    def apparent_mass_g(self, mass_total_g: float, overload_g: float, density_g_cm3: float) -> float:
        """Return the noise-free M_e (g) of a column of M_t (g) under Q (g) at a density (g/cm3)."""
        if mass_total_g <= 0.0:
            return float(overload_g)  # no grains: the piston rests on the plate
        if self.model == "janssen":
            m_inf = self.m_inf_g(density_g_cm3)
            return float(models.janssen_apparent_mass_g(mass_total_g, m_inf_g=m_inf, overload_g=overload_g)[0])
        if self.model == "elastic":
            return self._elastic_value(mass_total_g, overload_g, density_g_cm3)
        pos = density_g_cm3 / DENSITY_STEP_G_CM3
        i = math.floor(pos + 1e-9)
        w = max(pos - i, 0.0)
        value = self._node_value(i, mass_total_g, overload_g)
        if w > 1e-9:
            value += w * (self._node_value(i + 1, mass_total_g, overload_g) - value)
        return value

    def _elastic_value(self, mass_total_g: float, overload_g: float, density_g_cm3: float) -> float:
        m_inf = self.m_inf_g(density_g_cm3)
        x = mass_total_g / m_inf
        table = self.x_table(x)
        value = m_inf * _interpolate_x(table.f0, x)
        if overload_g > 0.0:
            value += overload_g * _interpolate_x(table.fq, x)
        return value

    def _node_value(self, node: int, mass_total_g: float, overload_g: float) -> float:
        table = self.node(node)
        value = _interpolate(table.gravity_g, mass_total_g)
        if overload_g > 0.0:
            value += overload_g * _interpolate(table.per_overload, mass_total_g)
        return value

    # -- validity ------------------------------------------------------------------------
    def check_range(self, densities: list[float]) -> None:
        """Raise SceneError unless every density keeps the scene's pours in the converged range."""
        if self.model == "janssen":
            return
        if self.model == "elastic":
            for rho in densities:
                self._check_elastic(rho)
            return
        for rho in sorted({math.floor(r / DENSITY_STEP_G_CM3 + 1e-9) for r in densities} |
                          {math.floor(r / DENSITY_STEP_G_CM3 + 1e-9) + 1 for r in densities}):
            self._check_node(rho)

    def _check_node(self, node: int) -> None:
        table = self.node(node)
        where = self._where(node)
        if table.gravity_ok_to_g < self._mass_max_g:
            raise SceneError(f"rig.mass_total_max_g={self._mass_max_g:g} g is beyond the truth model's converged "
                             f"range: {where}, Q = 0: converged up to M_t = {table.gravity_ok_to_g:g} g")
        if self._overload_max_g <= 0.0:
            return
        if table.incompatible is not None:
            raise SceneError(f"rig.overload_mass_total_max_g={self._overload_mass_max_g:g} g with "
                             f"rig.overload_max_g={self._overload_max_g:g} g: {where}: {table.incompatible}")
        if table.loaded_ok_to_g < self._overload_mass_max_g:
            raise SceneError(f"rig.overload_mass_total_max_g={self._overload_mass_max_g:g} g is beyond the truth "
                             f"model's converged range: {where}, Q = {self._overload_max_g:g} g: converged up to "
                             f"M_t = {table.loaded_ok_to_g:g} g")

    def _check_elastic(self, density_g_cm3: float) -> None:
        m_inf = self.m_inf_g(density_g_cm3)
        table = self.x_table(self._mass_max_g / m_inf)
        where = f"ELASTIC (nu={self.parameters_at(density_g_cm3)['nu']:.3g}) at {density_g_cm3:.3f} g/cm3"
        if table.f0_ok_to_x * m_inf < self._mass_max_g:
            raise SceneError(f"rig.mass_total_max_g={self._mass_max_g:g} g is beyond the truth model's converged "
                             f"range: {where}, Q = 0: converged up to M_t = {table.f0_ok_to_x * m_inf:.4g} g")
        if self._overload_max_g > 0.0 and table.fq_ok_to_x * m_inf < self._overload_mass_max_g:
            raise SceneError(f"rig.overload_mass_total_max_g={self._overload_mass_max_g:g} g is beyond the truth "
                             f"model's converged range: {where}, Q > 0: converged up to "
                             f"M_t = {table.fq_ok_to_x * m_inf:.4g} g")

    def _where(self, node: int) -> str:
        rho = node * DENSITY_STEP_G_CM3
        p = ", ".join(f"{k}={v:.3g}" for k, v in self.parameters_at(rho).items())
        return f"{self.model.upper()} ({p}) at {rho:.3f} g/cm3"

    def _check_admissible(self) -> None:
        if self.model == "elastic":
            self._check_elastic_table()
        try:
            self.m_inf_g(1.5)
        except ValueError as exc:  # models.InadmissibleParameters is a ValueError
            raise SceneError(f"truth.params={self._fixed!r}: {exc}") from None

    def _check_elastic_table(self) -> None:
        """Refuse a wall friction the elastic table does not cover (each value would be an FE solve)."""
        from models.elastic import table

        lo, hi = float(table.PHI_W_DEG[0]), float(table.PHI_W_DEG[-1])
        if not lo <= self.phi_w_deg <= hi:
            raise SceneError(f"rig.phi_w_deg={self.phi_w_deg:g} deg is outside [{lo:g}, {hi:g}] deg, the wall "
                             f"friction range of the elastic model's table, which an elastic truth is "
                             f"evaluated from")

    # -- tables ------------------------------------------------------------------------------
    def x_table(self, x_needed: float = 0.0) -> _XTable:
        """The elastic truth's f0, fQ on a grid in x reaching ``x_needed`` (computed once per process)."""
        key = (self.model, tuple(sorted((self._fixed or {}).items())), self.diameter_cm, self.phi_w_deg)
        table = _X_TABLES.get(key)
        if table is None or table.x_top < x_needed:
            top = X_TOP_MIN if table is None else table.x_top
            while top < x_needed:
                top *= 2.0
            table = _X_TABLES[key] = self._compute_x_table(top)
        return table

    def _compute_x_table(self, x_top: float) -> _XTable:
        rho = ELASTIC_REFERENCE_DENSITY_G_CM3
        m_inf = self._predict([0.0], 0.0, rho).m_inf_g
        masses = [j * X_STEP * m_inf for j in range(math.ceil(x_top / X_STEP + 1e-9) + 2)]
        gravity = self._predict(masses, 0.0, rho)
        loaded = self._predict(masses, m_inf, rho)  # any Q: M_e is linear in Q
        f0 = tuple(float(v) / m_inf for v in gravity.mass_apparent_g)
        fq = tuple((float(b) - float(a)) / m_inf
                   for a, b in zip(gravity.mass_apparent_g, loaded.mass_apparent_g, strict=True))
        grid_x = [m / m_inf for m in masses]
        return _XTable(x_top, f0, fq, _converged_to(grid_x, gravity.converged),
                       _converged_to(grid_x, loaded.converged), m_inf / rho)

    def node(self, node: int) -> _Node:
        """The OSL tables at density ``node * DENSITY_STEP_G_CM3`` (computed once per process)."""
        rho = node * DENSITY_STEP_G_CM3
        key = (self.model, tuple(sorted(self.parameters_at(rho).items())), self.diameter_cm, self.phi_w_deg,
               self._mass_max_g, self._overload_max_g, self._overload_mass_max_g, node)
        table = _TABLES.get(key)
        if table is None:
            table = _TABLES[key] = self._kept_node(repr((key, TRUTH_TOLERANCE, MASS_STEP_G)), rho)
        return table

    def _kept_node(self, key: str, rho: float) -> _Node:
        """The node's tables from the disk cache (``truth_cache``), else computed and kept there."""
        kept = truth_cache.load(key)
        if kept is not None:
            try:
                return _Node(tuple(kept["gravity_g"]), tuple(kept["per_overload"]), float(kept["gravity_ok_to_g"]),
                             float(kept["loaded_ok_to_g"]), kept["incompatible"])
            except (KeyError, TypeError, ValueError):
                pass  # a file of another layout: computed again
        table = self._compute_node(rho)
        truth_cache.store(key, {"gravity_g": list(table.gravity_g), "per_overload": list(table.per_overload),
                                "gravity_ok_to_g": table.gravity_ok_to_g, "loaded_ok_to_g": table.loaded_ok_to_g,
                                "incompatible": table.incompatible})
        return table

    def _compute_node(self, rho: float) -> _Node:
        masses = _grid(self._mass_max_g)
        gravity = self._predict(masses, 0.0, rho)
        per_q: tuple[float, ...] = ()
        loaded_ok, incompatible = math.inf, None
        if self._overload_max_g > 0.0:
            loaded_masses = _grid(self._overload_mass_max_g)
            loaded = self._predict(loaded_masses, self._overload_max_g, rho)
            per_q = tuple((b - a) / self._overload_max_g
                          for a, b in zip(gravity.mass_apparent_g, loaded.mass_apparent_g, strict=False))
            loaded_ok = _converged_to(loaded_masses, loaded.converged)
            incompatible = next((w for w in loaded.warnings if w.startswith("incompatible")), None)
        return _Node(tuple(float(v) for v in gravity.mass_apparent_g), per_q,
                     _converged_to(masses, gravity.converged), loaded_ok, incompatible)

    def _predict(self, masses: list[float], overload_g: float, density_g_cm3: float) -> Any:
        return models.predict(self.model, self.parameters_at(density_g_cm3), mass_total_g=masses,
                              overload_g=overload_g, density_g_cm3=density_g_cm3, diameter_cm=self.diameter_cm,
                              phi_w_deg=self.phi_w_deg, tolerance=TRUTH_TOLERANCE)


def _grid(mass_max_g: float) -> list[float]:
    """Masses 0, step, 2 step, ... reaching one step past ``mass_max_g`` (for interpolation)."""
    return [j * MASS_STEP_G for j in range(math.ceil(mass_max_g / MASS_STEP_G + 1e-9) + 2)]


def _converged_to(masses: list[float], converged: Any) -> float:
    """Largest mass below the first unconverged point (inf if all are converged)."""
    for j, ok in enumerate(converged):
        if not ok:
            return masses[j - 1] if j else 0.0
    return math.inf


def _interpolate_x(values: tuple[float, ...], x: float) -> float:
    pos = min(x / X_STEP, len(values) - 1.000001)
    j = int(pos)
    return values[j] + (pos - j) * (values[j + 1] - values[j])


def _interpolate(values: tuple[float, ...], mass_total_g: float) -> float:
    pos = min(mass_total_g / MASS_STEP_G, len(values) - 1.000001)
    j = int(pos)
    return values[j] + (pos - j) * (values[j + 1] - values[j])
