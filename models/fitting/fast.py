"""The fits' fast path for OSL: the precomputed table's values and exact derivatives, no march.

Where the table (``models.osl.table``) holds the problem's column and resolution, every model value a
fit asks for (the optimiser's residuals, the covariance's differences, the linearisation check and the
profiles) is answered from it by the model's evaluator itself (``models.registry`` asks
``models.osl.tabulated`` first), so the fit needs no march, no numba and no coarse phase (``serves``;
the coarse phase exists to make marches cheap).  ``objective`` gives least_squares the table's residuals
and their exact Jacobian, from one evaluation, instead of its own differences.  ``minimise`` is the fits' own
minimiser there: Levenberg-Marquardt on those residuals and that Jacobian, a 2 x 2 solve per iteration
(least_squares' trust-region machinery costs more per iteration than the table's evaluation); where the
table stops answering on its path, the fit runs least_squares instead.  At a parameter point
the table does not cover (outside its patches, or a point deeper than it holds) the evaluator marches
and the Jacobian is differenced: the fit is then today's, point by point, and its result says which
path its optimum took (``derived["osl_table"]``: 1 the table, 0 the march).

The accuracy contract is the table's: its values are the march's at the same resolution within the
bound its build verified off the build grid (about 1e-8 of M_inf in f0 away from the front returns),
and that bound is added to every error estimate, so a fit's values, errors and converged flags are
the march's within it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import OptimizeResult


class Problem(Protocol):
    """What this module reads of a fit's problem (``solve.Problem``; named here structurally, so that the
    two modules do not import each other)."""

    @property
    def spec(self) -> Any: ...  # noqa: D102

    @property
    def column(self) -> Any: ...  # noqa: D102

    @property
    def options(self) -> Any: ...  # noqa: D102

    @property
    def m_t(self) -> NDArray[np.float64]: ...  # noqa: D102

    @property
    def m_e(self) -> NDArray[np.float64]: ...  # noqa: D102

    @property
    def q(self) -> NDArray[np.float64]: ...  # noqa: D102

    @property
    def free(self) -> tuple[str, ...]: ...  # noqa: D102

    @property
    def weight_error(self) -> NDArray[np.float64]: ...  # noqa: D102

    def params(self, theta: NDArray[np.float64]) -> dict[str, float]: ...  # noqa: D102

    def residuals(self, theta: NDArray[np.float64]) -> NDArray[np.float64]: ...  # noqa: D102


def serves(problem: Problem) -> bool:
    """True if the table holds this problem's model and options (OSL, 3D, the rigs' phi_w, no axis length,
    a tabulated resolution), so its evaluations come from the table wherever the parameters are covered."""
    if problem.spec.name != "osl" or problem.options.axis_length_cm > 0.0 or problem.column.dimension != 3:
        return False
    from models.osl import table

    if not table.ENABLED or problem.options.resolution not in table.RESOLUTIONS:
        return False
    return abs(problem.column.mu_w - table.MU_W) <= 1e-12 * table.MU_W and table.load() is not None


def objective(problem: Problem) -> tuple[Callable[[NDArray[np.float64]], NDArray[np.float64]],
                                         Callable[[NDArray[np.float64]], NDArray[np.float64]] | str]:
    """least_squares' ``fun`` and ``jac`` for the residuals of ``problem``: where the problem is served, the
    table's values and their exact Jacobian from one evaluation (least_squares asks for both at each
    accepted point); otherwise ``problem.residuals`` and "2-point" (least_squares' own differences)."""
    if not serves(problem) or not set(problem.free) <= {"eta1", "eta2"}:
        return problem.residuals, "2-point"
    objective_ = _Objective(problem)
    return objective_, objective_.jacobian


class _Objective:
    """The residuals from the table, keeping the Jacobian of the last point evaluated (see ``objective``)."""

    def __init__(self, problem: Problem) -> None:
        self.problem = problem
        self.theta: NDArray[np.float64] | None = None
        self.jac: NDArray[np.float64] | None = None

    def __call__(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """The residuals at theta (the table's values; where it does not answer, ``problem.residuals``)."""
        got = _residuals_and_jacobian(self.problem, theta)
        if got is None:
            self.theta, self.jac = None, None
            return self.problem.residuals(theta)
        self.theta, self.jac = np.array(theta, dtype=np.float64), got[1]
        return got[0]

    def jacobian(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """The Jacobian at theta: kept from the residuals' evaluation there, else computed."""
        if self.theta is not None and self.jac is not None and np.array_equal(theta, self.theta):
            return self.jac
        got = _residuals_and_jacobian(self.problem, theta)
        return _differenced(self.problem, theta) if got is None else got[1]


def applies(problem: Problem) -> bool:
    """True where ``objective`` gives the table's exact Jacobian (served, and only eta1 / eta2 free): the
    fits then minimise with ``minimise``."""
    return serves(problem) and set(problem.free) <= {"eta1", "eta2"}


def minimise(problem: Problem, x0: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64],
             tolerance: float, max_evaluations: int = 200) -> OptimizeResult | None:
    """The minimum of the table's residuals from ``x0`` within the bounds, by Levenberg-Marquardt on their
    exact Jacobian: at most two parameters, so each iteration is a 2 x 2 solve (least_squares' trust-region
    machinery costs more per iteration than the table's evaluation).  None where the table does not answer
    at some point of the path (the caller runs least_squares instead, which marches there).

    Bounds: a parameter at its bound whose gradient points outwards is held there for the iteration (the
    projected step); a step is clipped into the box.  Stops, as least_squares does with the same
    ``tolerance`` for its ftol, xtol and gtol, where an accepted step lowered the cost by less than
    tolerance times the cost, moved x by less than tolerance (tolerance + |x|), or where the scaled
    gradient is below tolerance.  Returns least_squares' fields (x, cost, fun, jac, grad, nfev, njev,
    status, success, message)."""
    x = np.clip(np.asarray(x0, dtype=np.float64), lo, hi)
    got = _residuals_and_jacobian(problem, x)
    if got is None:
        return None
    r, jac = got
    cost = 0.5 * float(r @ r)
    # the damping mu on More's scaling D (the largest diagonal of J^T J met so far), updated by the ratio of
    # the actual to the predicted decrease (Nielsen's rule: no step is wasted on a fixed schedule)
    nfev, mu, nu, status = 1, 1e-3, 2.0, 0
    d = np.zeros_like(x)
    while status == 0:
        g = jac.T @ r
        a = jac.T @ jac
        d = np.maximum(d, np.diag(a))
        if float(np.max(np.abs(g) / np.sqrt(np.maximum(np.diag(a), 1e-300)))) <= tolerance * math.sqrt(2.0 * cost):
            status = 1  # the residuals are orthogonal to every column of J, to the tolerance
            break
        free = ~(((x <= lo) & (g > 0.0)) | ((x >= hi) & (g < 0.0)))  # a bound the gradient pushes against holds
        if not free.any():
            status = 1
            break
        while status == 0:
            step = np.zeros_like(x)
            try:
                step[free] = np.linalg.solve(a[np.ix_(free, free)] + mu * np.diag(d[free]), -g[free])
            except np.linalg.LinAlgError:
                return None
            x_new = np.clip(x + step, lo, hi)
            step = x_new - x
            predicted = -float(g @ step + 0.5 * step @ a @ step)
            if nfev >= max_evaluations:
                status = -1
                break
            if predicted <= 1e-15 * cost:  # no step left that can lower the cost: at the minimum to rounding
                status = 2
                break
            got = _residuals_and_jacobian(problem, x_new)
            nfev += 1
            if got is None:
                return None
            cost_new = 0.5 * float(got[0] @ got[0])
            rho = (cost - cost_new) / predicted
            if rho > 0.0:
                dropped, moved = cost - cost_new, float(np.linalg.norm(step))
                x, (r, jac), cost = x_new, got, cost_new
                mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                nu = 2.0
                if dropped <= tolerance * cost and rho > 0.25:
                    status = 2  # the cost changes by less than the tolerance
                elif moved <= tolerance * (tolerance + float(np.linalg.norm(x))):
                    status = 3  # the step is below the tolerance
                break
            mu *= nu
            nu *= 2.0
    return OptimizeResult(x=x, cost=cost, fun=r, jac=jac, grad=jac.T @ r, nfev=nfev, njev=nfev, status=status,
                          success=status > 0, optimality=float(np.max(np.abs(jac.T @ r))),
                          message={1: "the gradient is below the tolerance", 2: "the cost changes by less than "
                                   "the tolerance", 3: "the step is below the tolerance",
                                   -1: "the evaluation budget is spent"}[status])


def _residuals_and_jacobian(problem: Problem,
                            theta: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """(residuals, d residual_i / d theta_j) from the table; None where it does not answer.

    residual = (M_e - model) / w / sqrt(N), model = M_inf f0(x) + Q fQ(x), x = M_t / M_inf."""
    from models.osl import params as osl_params
    from models.osl import tabulated

    try:
        canonical = problem.spec.normalise(problem.params(theta), problem.column)
    except ValueError:  # outside the admissible domain: ``problem.residuals`` says so (1e6)
        return None
    e1, e2 = canonical["eta1"], canonical["eta2"]
    column = problem.column
    mu_w = column.mu_w
    unit = osl_params.mass_unit_g(column.density_g_cm3, column.diameter_cm, 3)
    m_inf_u = osl_params.m_inf_unit(e1, e2, mu_w, 3)
    m_inf = unit * m_inf_u
    x = problem.m_t / m_inf
    got = tabulated.values_and_gradient(x, e1, e2, mu_w, 3, problem.options.resolution, with_x=True)
    if got is None:
        return None
    f0, fq, df0, dfq, f0_x, fq_x = got
    w = problem.weight_error * math.sqrt(problem.m_t.size)
    residuals = (problem.m_e - (m_inf * f0 + problem.q * fq)) / w
    dm_inf = unit * np.array([-m_inf_u / e1, -1.0 / (3.0 * e1)])  # d M_inf / d (eta1, eta2), g
    dx = -np.outer(dm_inf, x) / m_inf  # d x / d (eta1, eta2) at fixed M_t
    d_model = np.outer(dm_inf, f0) + m_inf * (df0 + f0_x * dx) + problem.q * (dfq + fq_x * dx)  # (2, n)
    names = ("eta1", "eta2")
    jac = np.column_stack([-d_model[names.index(name)] for name in problem.free]) / w[:, None]
    return residuals, jac


def _differenced(problem: Problem, theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """Forward differences of the residuals (least_squares' "2-point" steps)."""
    r0 = problem.residuals(theta)
    out = np.empty((r0.size, theta.size))
    for j in range(theta.size):
        h = math.sqrt(np.finfo(float).eps) * max(1.0, abs(float(theta[j])))
        t = theta.copy()
        t[j] += h
        out[:, j] = (problem.residuals(t) - r0) / h
    return out
