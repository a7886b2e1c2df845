"""The true apparent mass of the simulated column, from ``models`` (OSL by default).

``TruthModel.apparent_mass_g(M_t, Q, rho)`` is what an ideal balance under a fully mobilised
column reads. Parameters come from the scene (fixed) or from the paper's Table 1 at the
current density (``models.osl_parameters_at`` / ``models.janssen_k_at``, ends held).

Evaluation. Janssen is a closed form and is evaluated exactly. OSL-3D is a numerical march,
so it is evaluated once per density node (every ``DENSITY_STEP_G_CM3``) on a grid of poured
masses (every ``MASS_STEP_G``) and interpolated bilinearly; the tables are cached for the
process, so a campaign of hundreds of fills costs a few dozen solver calls. M_e is linear in
Q (``M_e = M_inf f0 + Q fQ``), so two solver calls per node (Q = 0 and Q = Q_ref) cover every
overload.

Validity. OSL-3D with eta2 > 0 is ill-posed past known depths (physics.md sections 9 and 17):
a scene whose masses leave the range the model can vouch for is refused when it is loaded
(:meth:`TruthModel.check_range`). Until ``models.predict`` (with its ``converged`` flags) is
available, the limit is the closed form of physics.md section 17: the first front-return
depth x_k = k Z / H_inf at which dM_e/dM_t = fQ diverges (k delta >= 1), for Q = 0 and Q > 0.
"""

from __future__ import annotations

import math
from typing import Any

import models

from .scenes import Scene
from .spec import SceneError

# The one switch: once models.predict lands, OSL is evaluated with it (and its converged
# flags set the limits); until then a Janssen curve with the OSL deep asymptote stands in.
USE_MODELS_PREDICT = hasattr(models, "predict")

DENSITY_STEP_G_CM3 = 0.0025
MASS_STEP_G = 0.5
_TABLES: dict[tuple, tuple[list[float], list[float]]] = {}  # process-wide cache of OSL nodes


class TruthModel:
    """Noise-free apparent mass of the scene's column, cached per density node.

    Parameters
    ----------
    scene : Scene
        Uses ``scene.truth`` (model, fixed parameters) and ``scene.rig`` (D, phi_w, max mass).
    """

    def __init__(self, scene: Scene) -> None:
        self.model = scene.truth.model
        self._fixed = dict(scene.truth.params) if scene.truth.params else None
        self.diameter_cm = scene.rig.diameter_cm
        self.phi_w_deg = scene.rig.phi_w_deg
        self._mu_w = math.tan(math.radians(self.phi_w_deg))
        self._mass_max_g = scene.rig.mass_total_max_g
        self._q_ref_g = max(scene.rig.overload_max_g, 1.0)
        if self._fixed is not None:
            self._check_admissible(self._fixed)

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
        if self.model == "janssen":
            if "m_inf_g" in p:
                return p["m_inf_g"]
            return models.janssen_m_inf_g(k=p["k"], density_g_cm3=density_g_cm3,
                                          diameter_cm=self.diameter_cm, phi_w_deg=self.phi_w_deg)
        return osl_m_inf_g(p["eta1"], p["eta2"], density_g_cm3, self.diameter_cm, self._mu_w)

    def describe(self, density_g_cm3: float) -> dict[str, Any]:
        """Return the truth at a density: model, parameters, M_inf and how it is evaluated."""
        return {
            "model": self.model,
            "params": self.parameters_at(density_g_cm3),
            "m_inf_g": self.m_inf_g(density_g_cm3),
            "density_g_cm3": float(density_g_cm3),
            "diameter_cm": self.diameter_cm,
            "phi_w_deg": self.phi_w_deg,
            "evaluation": self._evaluation(),
        }

    # -- values ------------------------------------------------------------------------
    def apparent_mass_g(self, mass_total_g: float, overload_g: float, density_g_cm3: float) -> float:
        """Return the noise-free M_e (g) of a column of M_t (g) under Q (g) at a density."""
        if mass_total_g <= 0.0:
            return float(overload_g)  # no grains: the piston rests on the plate
        if self.model == "osl" and USE_MODELS_PREDICT:
            return self._interpolated(mass_total_g, overload_g, density_g_cm3)
        m_inf = self.m_inf_g(density_g_cm3)
        return float(models.janssen_apparent_mass_g(mass_total_g, m_inf_g=m_inf, overload_g=overload_g)[0])

    def _evaluation(self) -> str:
        if self.model == "janssen":
            return "models.janssen_apparent_mass_g (closed form)"
        if USE_MODELS_PREDICT:
            return (f"models.predict, tabulated every {DENSITY_STEP_G_CM3} g/cm3 and {MASS_STEP_G} g, "
                    "bilinear interpolation")
        return "stand-in until models.predict lands: Janssen curve with the OSL deep asymptote M_inf"

    # -- validity ------------------------------------------------------------------------
    def vouched_mass_total_g(self, density_g_cm3: float, overload_g: float) -> tuple[float, str]:
        """Return (largest M_t the model vouches for, why) at a density and overload."""
        if self.model == "janssen":
            return math.inf, "Janssen is valid at every depth"
        if USE_MODELS_PREDICT:
            return self._predict_limit(density_g_cm3, overload_g)
        p = self.parameters_at(density_g_cm3)
        x_k, k = first_divergent_depth(p["eta1"], p["eta2"], self._mu_w)
        if math.isinf(x_k):
            return math.inf, "eta2 <= 0: well posed"
        limit = x_k * self.m_inf_g(density_g_cm3)
        return limit, (f"OSL-3D (eta1={p['eta1']:.3g}, eta2={p['eta2']:.3g} at {density_g_cm3:.4g} g/cm3) is "
                       f"ill-posed from the front-return depth x_{k} = {x_k:.3f} (M_t = {limit:.1f} g), where "
                       "dM_e/dM_t diverges (physics.md section 17)")

    def check_range(self, mass_total_max_g: float, overload_max_g: float, densities: list[float]) -> None:
        """Raise SceneError if some density/overload leaves M_t <= mass_total_max_g unvouched for."""
        overloads = [0.0] + ([overload_max_g] if overload_max_g > 0.0 else [])
        worst = min((self.vouched_mass_total_g(rho, q) for rho in densities for q in overloads),
                    key=lambda item: item[0])
        if mass_total_max_g > worst[0]:
            raise SceneError(f"rig.mass_total_max_g={mass_total_max_g:g} g is beyond the truth model's "
                             f"converged range (limit {worst[0]:.1f} g): {worst[1]}")

    def _check_admissible(self, p: dict[str, float]) -> None:
        if self.model == "osl":
            if p["eta1"] <= 0.0:
                raise SceneError(f"truth.params.eta1={p['eta1']:g} must be > 0")
            if self._mu_w * p["eta2"] >= 1.0:
                raise SceneError(f"truth.params: inadmissible, tension at the wall "
                                 f"(mu_w*eta2 = {self._mu_w * p['eta2']:.3g} >= 1)")
        elif p.get("k", 1.0) <= 0.0 or p.get("m_inf_g", 1.0) <= 0.0:
            raise SceneError(f"truth.params={p!r}: Janssen's k or m_inf_g must be > 0")

    # -- models.predict path (tabulated) ---------------------------------------------------
    def _interpolated(self, mass_total_g: float, overload_g: float, density_g_cm3: float) -> float:
        pos = density_g_cm3 / DENSITY_STEP_G_CM3
        i = math.floor(pos)
        w = pos - i
        lo = self._node_value(i, mass_total_g, overload_g)
        if w == 0.0:
            return lo
        return (1.0 - w) * lo + w * self._node_value(i + 1, mass_total_g, overload_g)

    def _node_value(self, node: int, mass_total_g: float, overload_g: float) -> float:
        gravity, overload = self._table(node)
        pos = min(mass_total_g / MASS_STEP_G, len(gravity) - 1.000001)
        j = int(pos)
        w = pos - j
        a = gravity[j] + w * (gravity[j + 1] - gravity[j])
        b = overload[j] + w * (overload[j + 1] - overload[j])
        return a + overload_g * b

    def _table(self, node: int) -> tuple[list[float], list[float]]:
        n_mass = int(math.ceil(self._mass_max_g / MASS_STEP_G)) + 2
        key = (self.model, tuple(sorted((self._fixed or {}).items())), self.diameter_cm, self.phi_w_deg, n_mass, node)
        table = _TABLES.get(key)
        if table is None:
            rho = node * DENSITY_STEP_G_CM3
            masses = [j * MASS_STEP_G for j in range(n_mass)]
            gravity = self._predict(masses, 0.0, rho)
            loaded = self._predict(masses, self._q_ref_g, rho)
            pairs = zip(gravity.mass_apparent_g, loaded.mass_apparent_g, strict=True)
            per_q = [(b - a) / self._q_ref_g for a, b in pairs]
            table = _TABLES[key] = ([float(v) for v in gravity.mass_apparent_g], per_q)
        return table

    def _predict(self, masses: list[float], overload_g: float, density_g_cm3: float) -> Any:
        return models.predict(self.model, self.parameters_at(density_g_cm3), mass_total_g=masses,
                              overload_g=overload_g, density_g_cm3=density_g_cm3,
                              diameter_cm=self.diameter_cm, phi_w_deg=self.phi_w_deg)

    def _predict_limit(self, density_g_cm3: float, overload_g: float) -> tuple[float, str]:
        n_mass = int(math.ceil(self._mass_max_g / MASS_STEP_G)) + 2
        masses = [j * MASS_STEP_G for j in range(n_mass)]
        pred = self._predict(masses, overload_g, density_g_cm3)
        bad = [m for m, ok in zip(masses, pred.converged, strict=True) if not ok]
        limit = min([float(pred.valid_up_to_mass_total_g)] + [m - MASS_STEP_G for m in bad[:1]])
        why = "; ".join(pred.warnings) or "models.predict flags the values beyond it as not converged"
        return limit, f"{self.model} at {density_g_cm3:.4g} g/cm3, Q = {overload_g:g} g: {why}"


def osl_m_inf_g(eta1: float, eta2: float, density_g_cm3: float, diameter_cm: float, mu_w: float) -> float:
    """Return the OSL-3D deep asymptote rho pi D^3 (1 - 2 mu_w eta2 / 3) / (16 mu_w eta1) in g."""
    return density_g_cm3 * math.pi * diameter_cm**3 * (1.0 - 2.0 * mu_w * eta2 / 3.0) / (16.0 * mu_w * eta1)


def first_divergent_depth(eta1: float, eta2: float, mu_w: float) -> tuple[float, int]:
    """Return (x_k, k): the first front-return depth where fQ = dM_e/dM_t diverges (OSL-3D).

    physics.md section 17: fQ ~ |x - x_k|^(1 - k delta), delta = eta2 / sqrt(eta2^2 + 4 eta1),
    x_k = k Z / H_inf with Z = R (1/c+ + 1/|c-|), H_inf = R (1 - 2 mu_w eta2 / 3) / (2 mu_w eta1)
    (so x_k does not depend on R or rho). Returns (inf, 0) when eta2 <= 0 (well posed).
    """
    if eta2 <= 0.0:
        return math.inf, 0
    root = math.sqrt(eta2 * eta2 + 4.0 * eta1)
    delta = eta2 / root
    c_plus, c_minus = 0.5 * (eta2 + root), 0.5 * (eta2 - root)
    z_over_r = 1.0 / c_plus + 1.0 / abs(c_minus)
    h_inf_over_r = (1.0 - 2.0 * mu_w * eta2 / 3.0) / (2.0 * mu_w * eta1)
    k = math.ceil(1.0 / delta - 1e-12)
    return k * z_over_r / h_inf_over_r, k
