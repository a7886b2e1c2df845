"""The fits' fast path for OSL: the precomputed table's values and exact derivatives, no march.

Where the table (``models.osl.table``) holds the problem's column and resolution (``serves``) and the
parameters (``covers``), every model value a fit asks for on its way is the table's: the minimiser's
residuals and Jacobian, and (``residuals_of``, ``values_of``) the linearisation check's chi^2, the
covariance's differences, the profiles (this module's minimiser with one parameter held) and the search
for other valleys, whoever answers the model's curves in this process (``models.registry`` asks
``models.osl.tabulated`` first unless the process had loaded the compiled march by its first
evaluation).  Such a fit needs no march, no numba and no coarse phase (which exists to make marches
cheap); where the first start lies outside the table, the fit marches and runs its coarse phase.
``objective`` gives least_squares the table's residuals and their exact Jacobian, from one evaluation,
instead of its own differences.  ``minimise`` is the fits' own minimiser there: Levenberg-Marquardt on
those residuals and that Jacobian, a 2 x 2 solve per iteration in plain floats (least_squares'
trust-region machinery, and numpy's linear algebra on a 2 x 2, cost more per iteration than the table's
evaluation); where the table stops answering on its path, the fit runs least_squares instead.  At a
parameter point the table does not cover (outside its patches, or a point deeper than it holds) the
evaluator marches and the Jacobian is differenced: the fit is then today's, point by point, and its
result says which path its optimum took (``derived["osl_table_fit"]``: 1 the table, 0 the march).

The accuracy contract is the table's: its values are the march's at the same resolution within the
bound its build verified off the build grid (about 1e-8 of M_inf in f0 away from the front returns),
and that bound is added to every error estimate, so a fit's values, errors and converged flags are
the march's within it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import lru_cache
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from scipy.optimize import OptimizeResult


class MinimiserResult(dict):
    """``minimise``'s answer, with least_squares' fields as attributes (``OptimizeResult``'s shape: a dict
    read by attribute), so that a fit on the table never imports scipy.optimize (about 0.45 s)."""

    def __getattr__(self, name: str) -> Any:
        try:
            return self[name]
        except KeyError:
            raise AttributeError(name) from None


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

    def model(self, theta: NDArray[np.float64], idx: Any = None, estimates: bool = True) -> Any: ...  # noqa: D102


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


def residuals_of(problem: Problem) -> Callable[[NDArray[np.float64]], NDArray[np.float64]]:
    """``problem.residuals``, from the table wherever it answers (values only; those of ``problem.residuals``
    bit for bit where the model's evaluator asks the table too), else ``problem.residuals`` itself (the march).

    What the fits evaluate away from the minimiser (the linearisation check, the covariance's differences, the
    profiles) takes it, as the minimiser takes the table: the chi^2 they compare with the minimum is then the
    minimum's own, and it costs some 0.1 ms where the compiled march's values cost 0.5 ms (a process that has
    loaded the march answers the model's curves with it: ``models.osl.tabulated.CURVES``)."""
    if not applies(problem):
        return problem.residuals

    def table_first(theta: NDArray[np.float64]) -> NDArray[np.float64]:
        got = _table_values(problem, theta)
        if got is None:
            return problem.residuals(theta)
        return (problem.m_e - got) / problem.weight_error / math.sqrt(problem.m_t.size)

    return table_first


def chi2_of(problem: Problem) -> Callable[[NDArray[np.float64]], float]:
    """chi^2 = N sum r_i^2 of ``residuals_of(problem)`` (the residuals carry 1/sqrt(N))."""
    fun, n = residuals_of(problem), problem.m_t.size

    def chi2(theta: NDArray[np.float64]) -> float:
        r = fun(theta)
        return float(n * (r @ r))

    return chi2


def _point(problem: Problem, theta: NDArray[np.float64]) -> tuple[float, float, float, float] | None:
    """(eta1, eta2, the mass unit in g, M_inf over it) of the problem's parameters theta; None outside the
    admissible domain (where ``problem.residuals`` says so: 1e6)."""
    from models.osl import params as osl_params

    try:
        canonical = problem.spec.normalise(problem.params(theta), problem.column)
    except ValueError:
        return None
    e1, e2 = canonical["eta1"], canonical["eta2"]
    column = problem.column
    return (e1, e2, osl_params.mass_unit_g(column.density_g_cm3, column.diameter_cm, 3),
            osl_params.m_inf_unit(e1, e2, column.mu_w, 3))


def _table_values(problem: Problem, theta: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """The model's values M_inf f0 + Q fQ at theta from the table (None where it does not answer), as
    ``models.registry`` makes them from the table's values."""
    from models.osl import tabulated

    point = _point(problem, theta)
    if point is None:
        return None
    e1, e2, unit, m_inf_u = point
    m_inf = unit * m_inf_u
    got = tabulated.values(problem.m_t / m_inf, e1, e2, problem.column.mu_w, 3, problem.options.resolution)
    return None if got is None else m_inf * got[0] + problem.q * got[1]


def values_of(problem: Problem) -> Callable[[NDArray[np.float64]], NDArray[np.float64]]:
    """The model's values (g) at theta, values only, from the table wherever it answers (as ``residuals_of``),
    else ``problem.model``'s."""
    def values(theta: NDArray[np.float64]) -> NDArray[np.float64]:
        got = _table_values(problem, theta) if applies(problem) else None
        return np.asarray(problem.model(theta, estimates=False).mass_apparent_g) if got is None else got

    return values


def covers(problem: Problem, theta: NDArray[np.float64]) -> bool:
    """True if the table answers the problem's model at theta (served, the parameters in a patch that holds
    every point): where it does not, the fit marches there."""
    if not applies(problem):
        return False
    from models.osl import tabulated

    point = _point(problem, theta)
    if point is None:
        return False
    e1, e2, unit, m_inf_u = point
    return tabulated.prepared(problem.m_t / (unit * m_inf_u), e1, e2, problem.column.mu_w, 3,
                              problem.options.resolution) is not None


def applies(problem: Problem) -> bool:
    """True where ``objective`` gives the table's exact Jacobian (served, and only eta1 / eta2 free): the
    fits then minimise with ``minimise``."""
    return serves(problem) and set(problem.free) <= {"eta1", "eta2"}


def minimise(problem: Problem, x0: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64],
             tolerance: float, max_evaluations: int = 200,
             warm: OptimizeResult | MinimiserResult | None = None) -> MinimiserResult | None:
    """The minimum of the table's residuals from ``x0`` within the bounds, by Levenberg-Marquardt on their
    exact Jacobian (with NL2SOL's secant term for the residuals' own curvature): at most two parameters, so
    each iteration is a 2 x 2 solve (least_squares' trust-region machinery costs more per iteration than the
    table's evaluation).  None where the table does not answer at some point of the path (the caller runs
    least_squares instead, which marches there).

    Bounds: a parameter at its bound whose gradient points outwards is held there for the iteration (the
    projected step); a step is clipped into the box.  Stops where the undamped Gauss-Newton step promises
    a decrease of the cost below ``tolerance`` times the cost, where the residuals are orthogonal to every
    column of the Jacobian to ``tolerance``, or where no damped step lowers the cost (at the minimum to
    rounding).  Not on a small decrease of an accepted step: in a long flat valley (the eta1-eta2 valley
    of single fills) a damped step gains little while the minimum is still far along it.  Returns
    least_squares' fields (x, cost, fun, jac, grad, nfev, njev, status, success, message).  ``warm``: an earlier
    result of this minimiser on this problem that ends at x0 (a polish at a finer tolerance of a minimum found at
    a coarse one): its residuals and Jacobian there spare the first evaluation.  (Going on with its secant term
    and damping too stopped the polish after one step, short of the minimum by 1e-4 standard errors: the
    secant term built far from the minimum overstates the curvature there.)"""
    x = np.clip(np.asarray(x0, dtype=np.float64), lo, hi)
    state = warm if warm is not None and getattr(warm, "table_minimiser", False) and np.array_equal(warm.x, x) \
        else None
    if state is not None:
        r, jac = state.fun, state.jac
    else:
        got = _residuals_and_jacobian(problem, x)
        if got is None:
            return None
        r, jac = got
    cost = 0.5 * float(r @ r)
    # the damping mu on More's scaling D (the largest diagonal of J^T J met so far), updated by the ratio of
    # the actual to the predicted decrease (Nielsen's rule: no step is wasted on a fixed schedule).  The model
    # Hessian is J^T J plus S, a secant estimate of sum_i r_i Hess(r_i) (Dennis, Gay and Welsch's NL2SOL
    # update, sized down where it overstates the curvature along a step): single-fill residuals are not
    # small, and Gauss-Newton alone overshoots along the curved valley and converges only linearly
    nfev, mu, nu, status = 0 if state is not None else 1, 1e-3, 2.0, 0
    d = np.zeros_like(x)
    s_hess = np.zeros((x.size, x.size))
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
        hess = a + s_hess
        every = bool(free.all())
        if not _positive_definite(hess if every else hess[np.ix_(free, free)]):  # the secant term only where
            hess = a  # the model stays convex
        h_free = hess if every else hess[np.ix_(free, free)]
        g_free = g if every else g[free]
        try:  # the decrease the undamped step promises (its "decrement"): small at the minimum only, where a
            # damped step's small decrease can also mean a long flat valley still to go
            promised = 0.5 * float(g_free @ _solve(h_free, g_free))
        except np.linalg.LinAlgError:
            promised = math.inf
        if 0.0 <= promised <= tolerance * cost:
            status = 2  # the cost can change by less than the tolerance
            break
        while status == 0:
            step = np.zeros_like(x)
            try:
                damped = h_free + mu * np.diag(d if every else d[free])
                if every:
                    step = _solve(damped, -g_free)
                else:
                    step[free] = _solve(damped, -g_free)
            except np.linalg.LinAlgError:
                return None
            x_new = np.clip(x + step, lo, hi)
            step = x_new - x
            predicted = -float(g @ step + 0.5 * step @ hess @ step)
            if nfev >= max_evaluations:
                status = -1
                break
            if mu > 1e12:  # no step left that lowers the cost: at the minimum to rounding
                status = 2
                break
            if predicted <= 1e-15 * cost:  # the step clipped at a bound is no descent: damp it, shorter
                mu *= nu
                nu *= 2.0
                continue
            got = _residuals_and_jacobian(problem, x_new)
            nfev += 1
            if got is None:
                return None
            cost_new = 0.5 * float(got[0] @ got[0])
            rho = (cost - cost_new) / predicted
            if rho > 0.0:
                s_hess = _secant(s_hess, step, jac, got[0], got[1], g)
                x, (r, jac), cost = x_new, got, cost_new
                mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                nu = 2.0
                break
            mu *= nu
            nu *= 2.0
    return MinimiserResult(x=x, cost=cost, fun=r, jac=jac, grad=jac.T @ r, nfev=nfev, njev=nfev, status=status,
                          success=status > 0, optimality=float(np.max(np.abs(jac.T @ r))), table_minimiser=True,
                          message={1: "the gradient is below the tolerance", 2: "the cost changes by less than "
                                   "the tolerance", -1: "the evaluation budget is spent"}[status])


def _positive_definite(a: NDArray[np.float64]) -> bool:
    """True if the symmetric ``a`` is positive definite (numpy's Cholesky succeeds).  One or two parameters (the
    table's fits) in plain floats: numpy's linear algebra costs some 25 microseconds a call on a 2 x 2, more than
    the rest of an iteration."""
    if a.shape[0] == 1:
        return bool(a[0, 0] > 0.0)
    if a.shape[0] == 2:
        a00, a01, a11 = float(a[0, 0]), float(a[0, 1]), float(a[1, 1])
        return a00 > 0.0 and a11 - a01 * a01 / a00 > 0.0
    try:
        np.linalg.cholesky(a)
    except np.linalg.LinAlgError:
        return False
    return True


def _solve(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """The solution of a x = b (LinAlgError where a is singular): one or two unknowns in plain floats (Cramer's
    rule), more by numpy."""
    if a.shape[0] == 1:
        if a[0, 0] == 0.0:
            raise np.linalg.LinAlgError("singular 1 x 1")
        return b / float(a[0, 0])
    if a.shape[0] == 2:
        a00, a01, a10, a11 = float(a[0, 0]), float(a[0, 1]), float(a[1, 0]), float(a[1, 1])
        det = a00 * a11 - a01 * a10
        if det == 0.0 or not math.isfinite(det):
            raise np.linalg.LinAlgError("singular 2 x 2")
        b0, b1 = float(b[0]), float(b[1])
        return np.array([(a11 * b0 - a01 * b1) / det, (a00 * b1 - a10 * b0) / det])
    return np.asarray(np.linalg.solve(a, b), dtype=np.float64)


def _secant(s_hess: NDArray[np.float64], step: NDArray[np.float64], jac: NDArray[np.float64],
            r_new: NDArray[np.float64], jac_new: NDArray[np.float64], g: NDArray[np.float64]) -> NDArray[np.float64]:
    """NL2SOL's update of S ~ sum_i r_i Hess(r_i) after the accepted ``step``: y = the gradient's change,
    y# = (J_new - J)^T r_new (the part of it J^T J does not explain); S first scaled by
    min(1, |s.y#| / s.S.s), then the symmetric rank-two secant correction; unchanged where s.y <= 0."""
    y = jac_new.T @ r_new - g
    y_sharp = (jac_new - jac).T @ r_new
    ys = float(y @ step)
    if ys <= 0.0:
        return s_hess
    curvature = float(step @ s_hess @ step)
    if curvature > 0.0:
        s_hess = s_hess * min(1.0, abs(float(step @ y_sharp)) / curvature)
    v = y_sharp - s_hess @ step
    return s_hess + (np.outer(v, y) + np.outer(y, v)) / ys - float(v @ step) * np.outer(y, y) / (ys * ys)


# The coarse chi^2 map that tells a fit whether its first start's valley is the lowest (``grid_starts``): a
# GRID x GRID lattice of the table's main patch in its coordinates (a, d), inside its box, at the fit's
# resolution.  A valley of a 12-point single-fill fit is a few grid cells long and about one wide, so a grid
# point lies within about a standard error of each valley's floor.
GRID = 16
GRID_EDGE = 0.97  # the lattice's extent in the patch's coordinates (its edge points are inside the box)
# a grid point starts a further minimisation where its chi^2 is below the first start's minimum plus this
# (a grid point sits above its valley's floor by up to a few units of chi^2 with single fills)
GRID_CHI2_MARGIN = 2.0


@lru_cache(maxsize=4)
def _grid(n: int):
    """The grid's parameters and the Richardson wall traces there (sigma and the mass part of M_e / h, as
    ``table.PatchTable.richardson`` gives them), made once per process; None without a table."""
    from models.osl import params as osl_params
    from models.osl import table

    tab = table.load()
    if tab is None:
        return None
    patch_table = tab.patches[0]
    patch = patch_table.patch
    if n not in patch.resolutions:
        return None
    rows, k = patch_table.richardson(n)
    side = np.linspace(-GRID_EDGE, GRID_EDGE, GRID)
    la, lb = math.log(patch.eta1_range[0]), math.log(patch.eta1_range[1])
    lo_d, hi_d = patch.delta_range
    e1, e2, weights = [], [], []
    for a in side:
        eta1 = math.exp(la + (lb - la) * (a + 1.0) / 2.0)
        ta = np.cos(np.arange(patch.n_eta1) * math.acos(a))
        for d in side:
            e1.append(eta1)
            e2.append(table.eta2_of(eta1, lo_d + (hi_d - lo_d) * (d + 1.0) / 2.0))
            weights.append((ta[:, None] * np.cos(np.arange(patch.n_delta) * math.acos(d))).ravel())
    traces = rows.reshape(2 * k, -1) @ np.array(weights).T  # (2k, points), node by node: once per process
    eta1_a, eta2_a = np.array(e1), np.array(e2)
    m_inf_u = np.array([osl_params.m_inf_unit(u, v, table.MU_W, 3) for u, v in zip(e1, e2)])
    z_trip = np.sqrt(eta2_a * eta2_a + 4.0 * eta1_a) / eta1_a
    # the validity depth of each grid point (x; past it the model's value is M_inf, as the evaluations say)
    x_limit = np.array([_validity_x(u, v, n) for u, v in zip(e1, e2)])
    sig, mas = np.ascontiguousarray(traces[0::2].T), np.ascontiguousarray(traces[1::2].T)
    return eta1_a, eta2_a, m_inf_u, z_trip, sig, mas, k, patch.s_max, x_limit


def _validity_x(eta1: float, eta2: float, n: int) -> float:
    """The solver's validity depth (x) at (eta1, eta2): where the march's values stop (its plan's x_limit)."""
    from models.osl import solver, table

    plan = solver._plan(np.array([1.0]), eta1, eta2, table.MU_W, 3, n)
    return math.inf if plan is None else float(plan[5])


def grid_chi2(problem: Problem) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None:
    """chi^2 of the problem's points at every grid point (inf where a point lies deeper than the patch holds)
    and the grid's (eta1, eta2); None where the grid does not apply (see ``grid_starts``).  The values are the
    table's interpolation of M_e (cubic Hermite with the nodal fQ as its slope) and fQ (linear between the
    nodes): a map to choose starts on, not a fit's values."""
    if not applies(problem) or tuple(sorted(problem.free)) != ("eta1", "eta2"):
        return None
    got = _grid(problem.options.resolution)
    if got is None:
        return None
    from models.osl import params as osl_params

    eta1, eta2, m_inf_u, z_trip, sig, mas, k, s_max, x_limit = got
    n = problem.options.resolution
    column = problem.column
    z = problem.m_t / osl_params.mass_unit_g(column.density_g_cm3, column.diameter_cm, 3)  # depth / R, as M_t / unit
    u = z[None, :] / (z_trip[:, None] / n)  # lattice coordinate of each point at each grid point
    deep = u.max(axis=1) > s_max * n
    j = np.minimum(u.astype(np.int64), k - 2)
    t = u - j
    rows = np.arange(eta1.size)[:, None]
    f_j, f_k = 1.0 - 2.0 * sig[rows, j], 1.0 - 2.0 * sig[rows, j + 1]
    h = (z_trip / n)[:, None]
    m_j, m_k = j + mas[rows, j], j + 1 + mas[rows, j + 1]
    tt = t * t
    m_e_unit = h * ((1.0 - 3.0 * tt + 2.0 * tt * t) * m_j + (t - 2.0 * tt + tt * t) * f_j
                    + (3.0 * tt - 2.0 * tt * t) * m_k + (tt * t - tt) * f_k)
    unit = osl_params.mass_unit_g(column.density_g_cm3, column.diameter_cm, 3)
    beyond = z[None, :] > (x_limit * m_inf_u)[:, None]  # past the validity depth: f0 = 1, fQ = 0
    model = np.where(beyond, unit * m_inf_u[:, None], unit * m_e_unit + problem.q * ((1.0 - t) * f_j + t * f_k))
    chi2 = (((problem.m_e - model) / problem.weight_error) ** 2).sum(axis=1)
    return np.where(deep, np.inf, chi2), eta1, eta2


def grid_starts(problem: Problem, chi2_found: float, lo: NDArray[np.float64], hi: NDArray[np.float64],
                mapped: tuple | None = None) -> list[tuple[NDArray[np.float64], float]] | None:
    """The grid's local minima (of its 4-neighbourhood) below chi2_found + GRID_CHI2_MARGIN (``chi2_found``: the
    chi^2 of a minimum found so far, or inf for all of them), within the bounds, lowest first, as starts (in
    ``problem.free``'s order) with their chi^2; an empty list where the grid shows no valley that might be lower;
    None where the grid does not apply (not both eta1 and eta2 free, the problem not served, a resolution the
    main patch does not hold): the caller runs its own starts.  ``mapped``: ``grid_chi2(problem)``, where the
    caller has it already."""
    got = grid_chi2(problem) if mapped is None else mapped
    if got is None:
        return None
    chi2, eta1, eta2 = got
    c = chi2.reshape(GRID, GRID)
    padded = np.pad(c, 1, constant_values=np.inf)
    local = ((c <= padded[:-2, 1:-1]) & (c <= padded[2:, 1:-1]) & (c <= padded[1:-1, :-2])
             & (c <= padded[1:-1, 2:])).ravel()
    order = np.argsort(chi2)
    i1, i2 = problem.free.index("eta1"), problem.free.index("eta2")
    out = []
    for i in order:
        if not chi2[i] < chi2_found + GRID_CHI2_MARGIN:
            break
        if local[i]:
            x = np.empty(2)
            x[i1], x[i2] = eta1[i], eta2[i]
            if np.all(x >= lo) and np.all(x <= hi):
                out.append((x, float(chi2[i])))
    return out


def _residuals_and_jacobian(problem: Problem,
                            theta: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """(residuals, d residual_i / d theta_j) from the table; None where it does not answer.

    residual = (M_e - model) / w / sqrt(N), model = M_inf f0(x) + Q fQ(x), x = M_t / M_inf."""
    from models.osl import tabulated

    point = _point(problem, theta)
    if point is None:
        return None
    e1, e2, unit, m_inf_u = point
    mu_w = problem.column.mu_w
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
    rows = [_NAMES.index(name) for name in problem.free]
    return residuals, (-d_model[rows] / w).T


_NAMES = ("eta1", "eta2")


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
