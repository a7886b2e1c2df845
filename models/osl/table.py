"""The OSL-3D march precomputed: its wall traces tabulated over (eta1, eta2) at the rigs' wall friction.

Why it can be tabulated exactly.  The march (``models.osl.solver``) runs on a lattice whose row step is
h = Z / N, Z = R/c+ + R/|c-| the round-trip depth of the corner front.  In the depth coordinate
s = z / Z (round trips) its wall nodes sit at s = j / N for *every* parameter set, and so do the cusps
of f0 and fQ (the front returns to the wall at s = 1, 2, ...).  Each nodal value of the wall trace, at
a fixed node j, is then a smooth function of the parameters: a Chebyshev series of 12 x 24 terms in
(log eta1, delta) reproduces the march's nodal values to about 1e-7, cusps included, where a series
smooth in depth misses the march by 1e-5 to 1e-3 next to a cusp.  So the table holds the wall shear
sigma_rz(R, j h) of the marches at N = 32, 64, 128 and 256 (the three marches, N/2, N, 2N, of the
curves at 64 and 128) down to a patch's depth, as Chebyshev coefficients in

    a = log(eta1) on the patch's eta1 range,   d = delta = eta2 / sqrt(eta2^2 + 4 eta1) on its delta range,

at the one wall friction the rigs use (``MU_W``, phi_w = 22 deg).  delta is the second coordinate
because the validity depths depend on it alone: in s, M_e is undefined from k2 - (1 - delta)/2
(k2 = ceil(2/delta)).  Each patch (``PATCHES``) is valid down to its depth and admissible at every
node.  ``models.osl.tabulated`` turns the traces into curves and values (and their derivatives);
``bounds`` gives the interpolation bound, by depth class, that ``python -m models.osl.build_table``
verified against the march at parameter points off the build grid.  Outside the table (another wall
friction or resolution, a 2D column, parameters in no patch, a point deeper than the patch holds)
``find`` returns None, ``refusal`` says why, and the caller marches.
"""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from models.osl import table_floats
from models.osl import table_layout as _layout
from models.osl.table_layout import (  # the layout both evaluators read; re-exported, as build and tests use it
    LAYOUT,  # noqa: F401 - re-exported
    MARGIN_CELLS,  # noqa: F401 - re-exported
    MU_W,
    NEAR_CUSP_CELLS,
    PATCHES,
    PHI_W_DEG,
    RESOLUTIONS,
    Patch,
    delta_of,
    eta2_of,
    resolutions,
)

if TYPE_CHECKING:  # annotations only (numpy.typing costs a fresh process's import about a millisecond)
    from numpy.typing import NDArray

TABLE_PATH = Path(_layout.TABLE_PATH)
# True: the model's evaluations (models.registry: predict, fits) ask the table first; False: they always march
# (tests and benchmarks set it to compare the two)
ENABLED = True


def node_parameters(patch: Patch) -> list[tuple[float, float]]:
    """The (eta1, eta2) of every build node of the patch, in the coefficients' (a, d) order."""
    la, lb = math.log(patch.eta1_range[0]), math.log(patch.eta1_range[1])
    out = []
    for a in chebyshev_nodes(patch.n_eta1):
        eta1 = math.exp(la + (lb - la) * (a + 1.0) / 2.0)
        for d in chebyshev_nodes(patch.n_delta):
            out.append((eta1, eta2_of(eta1, patch.delta_range[0] + (patch.delta_range[1] - patch.delta_range[0])
                                          * (d + 1.0) / 2.0)))
    return out


def depth_class(s: NDArray[np.float64], n: int, classes: int) -> NDArray[np.int64]:
    """The bound's class of each depth s (round trips) at resolution n: 2 k for the round trip k away from
    its ends, 2 k + 1 within NEAR_CUSP_CELLS cells of the front return at s = k (k >= 1).  Next to a
    return the traces' nodes vary fastest with the parameters (like |s - k|^(-k delta) at a fixed node),
    so the table is least accurate there; elsewhere it is some hundred times better."""
    k = np.rint(s)
    near = (k >= 1) & (np.abs(s - k) <= NEAR_CUSP_CELLS / n)
    trip = np.where(near, k, np.floor(s))
    return np.clip(2 * trip + near, 0, classes - 1).astype(np.int64)


def chebyshev_nodes(n: int) -> NDArray[np.float64]:
    """The n Chebyshev-Lobatto points on [-1, 1], ascending."""
    return np.cos(np.pi * np.arange(n - 1, -1, -1) / (n - 1))


def _basis(t: float, n: int) -> NDArray[np.float64]:
    """T_0..T_{n-1} at t in [-1, 1]: cos(k arccos t)."""
    return np.cos(np.arange(n) * math.acos(min(max(t, -1.0), 1.0)))


class Traces:
    """The wall shear sigma_rz(R, j h_n) / (rho g R) of the three marches at one parameter set.  (A plain
    class: a dataclass costs a fresh process's import about a millisecond to make.)"""

    __slots__ = ("coarsest", "coarse", "fine")

    def __init__(self, coarsest: NDArray[np.float64], coarse: NDArray[np.float64], fine: NDArray[np.float64]) -> None:
        self.coarsest, self.coarse, self.fine = coarsest, coarse, fine


class PatchTable:
    """One patch's coefficients and bounds, as shipped."""

    def __init__(self, patch: Patch, coef: NDArray, bound_f0: NDArray, bound_fq: NDArray) -> None:
        self.patch = patch
        ends = np.cumsum([0] + [patch.trace_nodes(n) for n in patch.trace_resolutions])
        # (n_eta1 * n_delta, nodes of the traces end to end) as shipped; one contiguous float64 block per
        # trace, made when first used (a default-resolution call never reads the 256 trace)
        self.coef = _Blocks(coef, dict(zip(patch.trace_resolutions, zip(ends, ends[1:]))))
        self._richardson: dict[int, tuple[NDArray[np.float64], int]] = {}
        # the interpolation bound at each resolution and depth class (``depth_class``), verified off the build grid
        self.bound_f0 = dict(zip(patch.resolutions, np.asarray(bound_f0, dtype=np.float64)))
        self.bound_fq = dict(zip(patch.resolutions, np.asarray(bound_fq, dtype=np.float64)))

    def weights(self, eta1: float, eta2: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The Chebyshev bases (in a, in d) at covered (eta1, eta2)."""
        a, d = self.patch.coordinates(eta1, eta2)
        return _basis(a, self.patch.n_eta1), _basis(d, self.patch.n_delta)

    def trace(self, eta1: float, eta2: float, n: int, count: int | None = None) -> NDArray[np.float64]:
        """The wall trace of the march at resolution n (a held trace) at covered (eta1, eta2): its first
        ``count`` nodes (None: all)."""
        ta, td = self.weights(eta1, eta2)
        return self.trace_of(np.outer(ta, td).ravel(), n, count)

    def trace_of(self, w: NDArray[np.float64], n: int, count: int | None = None) -> NDArray[np.float64]:
        """``trace`` from the products ``w`` of the two bases (in the coefficients' row order): a curve makes
        them once for its three traces and its values."""
        # a matrix-vector product on the first count nodes (a threaded BLAS's matrix product takes
        # milliseconds on a loaded machine)
        return self.coef.rows(n, count) @ w

    def traces(self, eta1: float, eta2: float, n: int) -> Traces:
        """The three wall traces of a curve at resolution n (one the patch answers) at covered (eta1, eta2)."""
        return Traces(*(self.trace(eta1, eta2, v) for v in resolutions(n)))

    def richardson(self, n: int, nodes: int | None = None) -> tuple[NDArray[np.float64], int]:
        """The coefficients of the Richardson-extrapolated wall trace of the curve at resolution n, node by node,
        and the node count p they hold: (p, 2, terms), [j, 0] giving sigma_rz(R, j h), [j, 1] the part of
        M_e(j h) / h that depends on the parameters, from the trace integral M_e(j h) = h sum_i<j (1 - sigma_i -
        sigma_i+1) (3D), so that M_e / h = j + ([j, 1]) . w.  Linear in the traces' coefficients, so values need
        only the rows of their nodes: the first nodes' rows are one contiguous block.  At least the first
        ``nodes`` nodes (None: all of the trace's, ``patch.trace_nodes(n)``): made as deep as first asked and
        half a round trip more (a curve to x = 4 reads about half of them), and once more, whole, if a deeper
        request comes; the integral is a running sum, so a node's row is the same bits however deep the rows
        were made."""
        full = self.patch.trace_nodes(n)
        want = full if nodes is None else min(max(nodes, 4), full)
        got = self._richardson.get(n)
        if got is not None and got[1] >= want:
            return got
        # with half a round trip to spare (the next request of a fit or a scan is a little deeper)
        p = min(want + n // 2, full) if got is None else full
        coarse, fine = self.coef.rows(n, p), self.coef.rows(2 * n, 2 * p - 1)
        out = np.empty((p, 2, coarse.shape[1]))
        sigma, mass = out[:, 0], out[:, 1]
        np.multiply(fine[::2], 4.0, out=sigma)  # (4 sigma(2N) - sigma(N)) / 3 at the coarse nodes
        sigma -= coarse
        sigma /= 3.0

        def running(c: NDArray[np.float64]) -> NDArray[np.float64]:
            # sum_i<j (c_i + c_i+1): the trace integral over h, without its sign
            acc = np.empty_like(c)
            acc[0] = 0.0
            np.add(c[1:], c[:-1], out=acc[1:])
            np.cumsum(acc[1:], axis=0, out=acc[1:])
            return acc

        # M_e(2N) at its node 2j over h_fine = h/2 is twice M_e/h; (4 M_f - M_c)/3 over h is (2 F - C)/3 with
        # F, C the integrals (minus the running sums)
        np.multiply(running(fine)[::2], -2.0, out=mass)
        mass += running(coarse)
        mass /= 3.0
        self._richardson[n] = (out, p)
        return self._richardson[n]

    def bounds(self, s: NDArray[np.float64], n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The interpolation bounds (f0, fQ) at depths s (round trips) of the curve at resolution n."""
        c = depth_class(s, n, self.patch.depth_classes)
        return self.bound_f0[n][c], self.bound_fq[n][c]


class _Blocks:
    """The coefficients of each trace, by resolution, as contiguous node-major float64 blocks (nodes, terms),
    made on first use: a trace's first nodes are then its first rows, and its integral runs along rows.  ``rows``
    converts only the first nodes a request reads (and half a round trip more), the whole block on a deeper one:
    a fresh process's first curve reads about half of them."""

    def __init__(self, raw: NDArray, spans: dict[int, tuple[int, int]]) -> None:
        self.raw, self.spans = raw, spans
        self.made: dict[int, NDArray[np.float64]] = {}

    def rows(self, n: int, count: int | None) -> NDArray[np.float64]:
        """The first ``count`` nodes' rows of trace n (None: all)."""
        lo, hi = self.spans[n]
        full = int(hi - lo)
        want = full if count is None else min(count, full)
        got = self.made.get(n)
        if got is None or got.shape[0] < want:
            upto = full if got is not None else min(want + n // 2, full)
            got = self.made[n] = np.ascontiguousarray(self.raw[:, lo:lo + upto].T, dtype=np.float64)
        return got[:want]

    def __getitem__(self, n: int) -> NDArray[np.float64]:
        return self.rows(n, None)


class Table:
    """The shipped table: its patches (see the module docstring)."""

    def __init__(self, data: dict[str, NDArray]) -> None:
        self.patches = [PatchTable(p, data[f"coef_{i}"], data[f"bound_f0_{i}"], data[f"bound_fq_{i}"])
                        for i, p in enumerate(PATCHES)]

    def find(self, eta1: float, eta2: float, n: int, s_max: float) -> PatchTable | None:
        """The first patch holding (eta1, eta2) at resolution n down to s_max round trips (None: none does)."""
        for p in self.patches:
            if n in p.patch.resolutions and s_max <= p.patch.s_max and p.patch.holds(eta1, eta2):
                return p
        return None


@lru_cache(maxsize=1)
def load() -> Table | None:
    """The shipped table, or None if it has not been built (or was built for another layout).

    Read as ``table_floats`` reads it (the one reader of the file's layout): the npz is an uncompressed zip,
    so each array is a view of the memory-mapped file (``numpy.frombuffer``, no copy).  ``numpy.load`` took
    some 20 ms of a fresh process's first evaluation (importing ``zipfile`` and ``shutil``, reading and
    copying every member); the mapping costs well under a millisecond, and only the pages of the
    coefficients a curve uses are read."""
    names = [f"{kind}_{i}" for i in range(len(PATCHES)) for kind in ("coef", "bound_f0", "bound_fq")]
    got = table_floats.read_arrays(names, str(TABLE_PATH))
    if got is None:
        return None
    # the buffer's own format ('f' or 'd') gives the dtype; read-only views of the mapping
    return Table({name: np.asarray(flat).reshape(shape) for name, (flat, shape) in got.items()})


def find(eta1: float, eta2: float, mu_w: float, dimension: int, resolution: int,
         s_max: float) -> PatchTable | None:
    """The patch that answers this request (None: the table does not; ``refusal`` says why).  ``s_max``:
    the deepest point, in round trips."""
    if not ENABLED or dimension != 3 or resolution not in RESOLUTIONS or abs(mu_w - MU_W) > 1e-12 * MU_W:
        return None
    tab = load()
    return None if tab is None else tab.find(eta1, eta2, resolution, s_max)


def refusal(eta1: float, eta2: float, mu_w: float, dimension: int, resolution: int, s_max: float) -> str | None:
    """Why the table does not answer this request (None: it does)."""
    if not ENABLED:
        return "the table is switched off (models.osl.table.ENABLED)"
    if dimension != 3:
        return "a 2D column"
    if resolution not in RESOLUTIONS:
        return f"resolution {resolution} (the table holds {', '.join(map(str, RESOLUTIONS))})"
    if abs(mu_w - MU_W) > 1e-12 * MU_W:
        return f"mu_w = {mu_w:.6g} (the table holds phi_w = {PHI_W_DEG:g} deg only)"
    if load() is None:
        return "the table is not built (python -m models.osl.build_table)"
    if find(eta1, eta2, mu_w, dimension, resolution, s_max) is None:
        return (f"(eta1, eta2) = ({eta1:.4g}, {eta2:.4g}) (delta = {delta_of(eta1, eta2):.3g}) down to {s_max:.3g} "
                f"round trips at resolution {resolution}: in no patch of the table")
    return None
