"""The OSL table's layout: its patches, resolutions and wall friction, in plain Python.

Both evaluators of the table read it: ``models.osl.table`` (numpy) and ``models.osl.table_floats``
(plain Python, for a process that has not imported numpy), and so does its build
(``models.osl.build_table``).  A table file records the layout it was built with (``LAYOUT``) and is read
only where that record matches.  The coordinates and the reasons for the patches are in ``table``'s
docstring.
"""

from __future__ import annotations

import math
import os

TABLE_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "osl_table.npz")
PHI_W_DEG = 22.0
MU_W = math.tan(math.radians(PHI_W_DEG))  # = models.janssen.wall_friction(22.0), bit for bit
# cells (at N = 64) past a patch's depth: the error window reaches 2 cells past a point, its stencil 2 more
MARGIN_CELLS = 8
NEAR_CUSP_CELLS = 4  # within this many cells of a front return, a point is in the return's own bound class


class Patch:
    """One box of the table: (eta1, delta) ranges, its Chebyshev nodes, its depth, its resolutions.

    Every trace of the box is valid down to ``s_max`` round trips (M_e is undefined from
    k2 - (1 - delta)/2, k2 = ceil(2/delta)), and the whole box is admissible (mu_w eta2 < 1 at its
    corner): a node in tension would make the march's trace grow with depth and spoil the series.  (A
    plain class: a dataclass costs a fresh process some milliseconds to make.)"""

    __slots__ = ("eta1_range", "delta_range", "n_eta1", "n_delta", "s_max", "resolutions")

    def __init__(self, eta1_range: tuple[float, float], delta_range: tuple[float, float], n_eta1: int, n_delta: int,
                 s_max: float, resolutions: tuple[int, ...]) -> None:
        self.eta1_range, self.delta_range, self.n_eta1, self.n_delta = eta1_range, delta_range, n_eta1, n_delta
        self.s_max, self.resolutions = s_max, resolutions

    def fields(self) -> tuple:
        """The fields, in the constructor's order."""
        return tuple(getattr(self, name) for name in self.__slots__)

    @property
    def trace_resolutions(self) -> tuple[int, ...]:
        """The marches whose wall traces the patch holds (n/2, n, 2n of each resolution)."""
        return tuple(sorted({v for n in self.resolutions for v in (n // 2, n, 2 * n)}))

    def trace_nodes(self, n: int) -> int:
        """Nodes of the tabulated wall trace of the march at resolution n."""
        return int(round(self.s_max * n)) + MARGIN_CELLS * n // 64 + 1

    @property
    def depth_classes(self) -> int:
        """Bound classes (``depth_class``)."""
        return 2 * int(math.ceil(self.s_max))

    def coordinates(self, eta1: float, eta2: float) -> tuple[float, float]:
        """The patch's Chebyshev coordinates (a, d), in [-1, 1] inside it."""
        la, lb = math.log(self.eta1_range[0]), math.log(self.eta1_range[1])
        lo, hi = self.delta_range
        return (2.0 * math.log(eta1) - la - lb) / (lb - la), (2.0 * delta_of(eta1, eta2) - lo - hi) / (hi - lo)

    def holds(self, eta1: float, eta2: float) -> bool:
        """True if (eta1, eta2) lies in the patch."""
        a, d = self.coordinates(eta1, eta2)
        return -1.0 <= a <= 1.0 and -1.0 <= d <= 1.0


# The main patch holds the defaults (64) and the fits' covariance resolution (128) down to 3.5 round trips
# (delta <= 0.64: M_e defined down to 3.82); the second holds the steeper closures fits pass through on
# their way (delta up to 0.8, where M_e is undefined from 2.9 round trips) at 64, down to 2.5.
PATCHES = (
    Patch((0.15, 2.2), (-0.9, 0.64), 12, 24, 3.5, (64, 128)),  # corner: mu_w eta2 = 0.98
    Patch((0.15, 0.85), (0.6, 0.8), 10, 10, 2.5, (64,)),  # corner: mu_w eta2 = 0.994
)
RESOLUTIONS = (64, 128)  # every resolution some patch answers
# what a table file must have been built with to be read
LAYOUT = tuple(float(v) for p in PATCHES for v in (*p.eta1_range, *p.delta_range, p.n_eta1, p.n_delta, p.s_max,
                                                     *p.resolutions)) + (MARGIN_CELLS, NEAR_CUSP_CELLS, MU_W)


def resolutions(n: int) -> tuple[int, int, int]:
    """The three marches of a curve at resolution n: n/2 (estimates only), n, 2n (Richardson)."""
    return n // 2, n, 2 * n


def delta_of(eta1: float, eta2: float) -> float:
    """delta = eta2 / sqrt(eta2^2 + 4 eta1), the loss of Hoelder exponent per axis passage."""
    return eta2 / math.sqrt(eta2 * eta2 + 4.0 * eta1)


def eta2_of(eta1: float, delta: float) -> float:
    """The eta2 with this delta at this eta1 (the inverse of ``delta_of``, |delta| < 1)."""
    return delta * math.sqrt(4.0 * eta1 / (1.0 - delta * delta))
