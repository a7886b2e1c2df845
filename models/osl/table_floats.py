"""The OSL table read and evaluated in plain Python: a one-shot prediction without numpy.

``models.osl.tabulated`` answers from the precomputed wall traces (``models.osl.table``) with numpy.  A
fresh process that wants a few values (``daq predict --model osl``) would spend most of its time
importing numpy and loading the npz; this module answers the same request from the same file with
floats, ``array`` and ``struct`` alone, and gives f0 with its error estimate, converged flag and converged
range as ``tabulated.curve`` does (the same arithmetic in the same order, so they agree to rounding:
about 1e-15 on the values, see the test).

It reads ``osl_table.npz`` itself: an uncompressed zip of ``.npy`` members, so the central directory
(``struct``) gives each member's byte range, and a ``.npy`` member is a short text header followed by
the raw little-endian array, which a ``memoryview`` of the memory-mapped file takes as it is (no copy;
only the pages of the answering patch's traces are read).  One file and one reader of it serve both
evaluators: ``read_arrays`` is also how ``models.osl.table`` loads it, wrapping the views in numpy arrays.  (The
mapping lives as long as the process; ``build_table`` writes a new file and renames it over the old one, so a
process that mapped the old file keeps reading it whole.)

Only what a prediction without overload needs is computed: f0 (the values, the estimates of
``lattice_numpy.windowed_estimates`` and ``scan_depths`` on its M_e, the table's bound).  ``curve`` returns None where
this path does not hold the request, and the caller takes the numpy path, which marches where the table
does not hold it either: another wall friction, a 2D column, resolutions the table lacks, parameters in
no patch or deeper than a patch, the Janssen limit, points beyond the validity depth, no points.
Overloads (their tension check needs the march's stress field) and too many points are the caller's
refusals (``models.registry``).

The patches' layout is ``models.osl.table_layout``'s, as for the numpy evaluator: the file's own layout
record must match it or nothing is read.
"""

from __future__ import annotations

import math
import mmap
import struct
import sys
from collections.abc import Sequence
from functools import lru_cache
from operator import mul

from models.osl.params import characteristics, m_inf_unit, singular_depths
from models.osl.table_layout import (  # the layout both evaluators read (plain Python)
    LAYOUT,
    MU_W,
    NEAR_CUSP_CELLS,
    PATCHES,
    TABLE_PATH,
    Patch,
)

# the solver's constants that decide a request's extent (= solver.X_CAP, _NODE_BUDGET, _JANSSEN_LIMIT_RATIO)
X_CAP = 60.0
NODE_BUDGET = 4.0e7
JANSSEN_LIMIT_RATIO = 0.01
WINDOW_STEPS = 9  # = lattice_numpy._WINDOW_STEPS


def depth_class(s: float, n: int, classes: int) -> int:
    """``table.depth_class`` of one depth s (round trips) at resolution n."""
    k = round(s)  # half to even, as numpy's rint
    near = k >= 1 and abs(s - k) <= NEAR_CUSP_CELLS / n
    trip = k if near else math.floor(s)
    return min(max(2 * trip + near, 0), classes - 1)


# --- reading the file ---------------------------------------------------------------------------

_SUMPROD = getattr(math, "sumprod", None)
_EOCD = struct.Struct("<4sHHHHIIH")  # end of central directory, 22 bytes
_CENTRAL = struct.Struct("<4sHHHHHHIIIHHHHHII")  # central directory entry, 46 bytes
_LOCAL = struct.Struct("<4sHHHHHIIIHH")  # local file header, 30 bytes
_TYPECODES = {"<f4": "f", "<f8": "d"}


def _members(buf: bytes | mmap.mmap) -> dict[str, tuple[int, int]]:
    """{member name: (offset of its data, size)} of an uncompressed zip file (ValueError otherwise)."""
    end = len(buf)
    sig, _, _, _, count, cd_size, cd_offset, _ = _EOCD.unpack(buf[end - _EOCD.size:end])
    if sig != b"PK\x05\x06" or cd_offset == 0xFFFFFFFF:
        raise ValueError("not a plain zip (comment or zip64 directory)")
    cd = buf[cd_offset:cd_offset + cd_size]
    out, pos = {}, 0
    for _ in range(count):
        (sig, _, _, _, method, _, _, _, csize, usize, nlen, elen, clen, _, _, _,
         local) = _CENTRAL.unpack_from(cd, pos)
        name = cd[pos + _CENTRAL.size: pos + _CENTRAL.size + nlen].decode()
        if sig != b"PK\x01\x02" or method != 0 or csize != usize or 0xFFFFFFFF in (csize, local):
            raise ValueError(f"member {name}: compressed or zip64")
        pos += _CENTRAL.size + nlen + elen + clen
        # the data starts after the local header and its own extra field
        sig, *_, nlen, elen = _LOCAL.unpack(buf[local:local + _LOCAL.size])
        if sig != b"PK\x03\x04":
            raise ValueError(f"member {name}: bad local header")
        out[name] = (local + _LOCAL.size + nlen + elen, usize)
    return out


def _npy_header(text: str) -> dict:
    """A ``.npy`` header, a dict literal: read with string methods where it has the form numpy writes,
    ``{'descr': '<f4', 'fortran_order': False, 'shape': (288, 1744), }``, else by ``ast.literal_eval``
    (imported only then: ``ast`` costs a fresh process some 5 ms, and ``daq predict`` needs it for nothing else)."""
    body = text.strip()
    head, tail = "{'descr': '", "), }"
    if body.startswith(head) and body.endswith(tail):
        descr, _, rest = body[len(head):-len(tail)].partition("', 'fortran_order': ")
        order, _, dims = rest.partition(", 'shape': (")
        sizes = [d.strip() for d in dims.split(",")]
        if sizes[-1] == "" and len(sizes) > 1:
            sizes.pop()  # (20,): the one-element tuple's comma
        if ("'" not in descr and order in ("True", "False") and all(d.isdigit() for d in sizes if d)
                and (sizes == [""] or all(sizes))):
            return {"descr": descr, "fortran_order": order == "True", "shape": tuple(int(d) for d in sizes if d)}
    import ast  # any other form numpy may write

    return ast.literal_eval(text)


def _npy(buf: bytes | mmap.mmap, span: tuple[int, int]) -> tuple[Sequence[float], tuple[int, ...]]:
    """The array of one ``.npy`` member (float32 or float64, C order), flat, and its shape: a memoryview of the
    file's mapped bytes (no copy; iterating it gives floats) on a little-endian machine, else a byte-swapped
    ``array``."""
    lo, hi = span[0], span[0] + span[1]
    head = buf[lo:min(lo + 12, hi)]
    if head[:6] != b"\x93NUMPY":
        raise ValueError("not an npy member")
    if head[6] == 1:
        (size,), start = struct.unpack_from("<H", head, 8), lo + 10
    else:
        (size,), start = struct.unpack_from("<I", head, 8), lo + 12
    header = _npy_header(buf[start:start + size].decode("latin1"))
    if header["fortran_order"] or header["descr"] not in _TYPECODES:
        raise ValueError(f"unexpected npy header {header}")
    code = _TYPECODES[header["descr"]]
    out: Sequence[float]
    if sys.byteorder == "little":
        out = memoryview(buf)[start + size:hi].cast(code)  # type: ignore[call-overload]  # 'f' or 'd' (typeshed: literals)
    else:
        from array import array  # only here: on a little-endian machine the mapped bytes are read as they are

        swapped = array(code)
        swapped.frombytes(buf[start + size:hi])
        swapped.byteswap()
        out = swapped
    shape = tuple(header["shape"])
    if len(out) != math.prod(shape):
        raise ValueError("npy member of the wrong size")
    return out, shape


class PatchData:
    """One patch's coefficients (float32, node-interleaved rows as shipped) and bounds, on floats."""

    def __init__(self, patch: Patch, coef: Sequence[float], shape: tuple[int, ...], bound_f0: Sequence[float]) -> None:
        self.patch = patch
        self.coef, self.columns = coef, shape[1]
        self.start: dict[int, int] = {}
        col = 0
        for v in patch.trace_resolutions:
            self.start[v] = col
            col += patch.trace_nodes(v)
        if shape != (patch.n_eta1 * patch.n_delta, col):
            raise ValueError(f"coefficients of shape {shape}")
        k = patch.depth_classes
        self.bound_f0 = {n: list(bound_f0[i * k:(i + 1) * k]) for i, n in enumerate(patch.resolutions)}

    def weights(self, eta1: float, eta2: float) -> list[float]:
        """The products T_i(a) T_j(d) of the Chebyshev bases, in the coefficients' row order."""
        a, d = self.patch.coordinates(eta1, eta2)
        ta, td = _basis(a, self.patch.n_eta1), _basis(d, self.patch.n_delta)
        return [x * y for x in ta for y in td]

    def trace(self, w: list[float], n: int, count: int) -> list[float]:
        """The first ``count`` nodes of the wall trace of the march at resolution n (a held trace)."""
        coef, stride, col = self.coef, self.columns, self.start[n]
        # a node's coefficients are a column (every stride-th float): a strided view, summed in C
        if _SUMPROD is not None:  # Python 3.12+: twice as fast (and rounded once, not per term)
            return [_SUMPROD(w, coef[col + j::stride]) for j in range(count)]
        return [sum(map(mul, w, coef[col + j::stride])) for j in range(count)]


def _basis(t: float, n: int) -> list[float]:
    theta = math.acos(min(max(t, -1.0), 1.0))
    return [math.cos(k * theta) for k in range(n)]


def read_arrays(names: Sequence[str],
                path: str = TABLE_PATH) -> dict[str, tuple[Sequence[float], tuple[int, ...]]] | None:
    """The named arrays of the table file (member ``name + ".npy"``), each flat (``_npy``: a view of the file's
    mapped bytes) with its shape; None where the file is absent, not readable this way, lacks a member, or
    records another layout than ``LAYOUT``.  The one reader of the file's zip layout: ``models.osl.table``
    wraps these views in numpy arrays (``numpy.frombuffer``), no copy and no ``zipfile``.  Each call maps the
    file anew (a mapping costs some tens of microseconds): a table rebuilt since (``build_table`` renames a
    new file over the old one) is read as it now is, and an older mapping keeps the file it mapped."""
    try:
        with open(path, "rb") as f:
            try:  # mapped: only the pages that are read are loaded, and nothing is copied
                buf: bytes | mmap.mmap = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
            except (OSError, ValueError):
                buf = f.read()
        members = _members(buf)
        layout, _ = _npy(buf, members["layout.npy"])
        if tuple(layout) != LAYOUT:
            return None
        return {name: _npy(buf, members[f"{name}.npy"]) for name in names}
    except (OSError, KeyError, ValueError, SyntaxError, struct.error):
        return None


@lru_cache(maxsize=len(PATCHES))
def load_patch(index: int) -> PatchData | None:
    """Patch ``index`` of the shipped table (None: not built, another layout, or not readable this way)."""
    got = read_arrays((f"coef_{index}", f"bound_f0_{index}"))
    if got is None:
        return None
    (coef, shape), (bound, _) = got[f"coef_{index}"], got[f"bound_f0_{index}"]
    try:
        return PatchData(PATCHES[index], coef, shape, bound)
    except ValueError:
        return None


# --- the curve ------------------------------------------------------------------------------------

class FloatCurve:
    """f0 at the requested x from the table, as ``tabulated.curve`` gives it (without fQ)."""

    __slots__ = ("f0", "f0_error", "f0_converged", "f0_converged_to_x", "m_inf_unit", "undefined_from_x")

    def __init__(self, f0: tuple[float, ...], f0_error: tuple[float, ...], f0_converged: tuple[bool, ...],
                 f0_converged_to_x: float, m_inf_unit: float, undefined_from_x: float) -> None:
        self.f0, self.f0_error, self.f0_converged = f0, f0_error, f0_converged
        self.f0_converged_to_x, self.m_inf_unit, self.undefined_from_x = f0_converged_to_x, m_inf_unit, undefined_from_x


class _Trace:
    """A wall trace (its nodes, M_e by the wall balance, the nodal fQ) and its interpolation of M_e."""

    def __init__(self, s: list[float], h: float, last: int, m: list[float] | None = None) -> None:
        self.s, self.h, self.last = s, h, last  # last: the index of the full trace's last node (the clamp)
        if m is None:
            m = [0.0] * len(s)
            acc = 0.0
            for i in range(1, len(s)):  # numpy's cumsum of h (1 - (s_i + s_i+1)), in the same order
                acc += h * (1.0 - 1.0 * (s[i - 1] + s[i]))
                m[i] = acc
        self.m, self.fq = m, [1.0 - 2.0 * v for v in s]

    def mass(self, z: float) -> float:
        """M_e / mass unit at depth z (``lattice_numpy.interpolate``'s cubic Hermite, the same operations)."""
        h = self.h
        u = z / h
        k = min(int(u), self.last - 1)
        t = u - k
        h00 = (1.0 + 2.0 * t) * (1.0 - t) * (1.0 - t)
        h10 = t * (1.0 - t) * (1.0 - t)
        h01 = t * t * (3.0 - 2.0 * t)
        h11 = t * t * (t - 1.0)
        m, fq = self.m, self.fq
        return h00 * m[k] + h10 * h * fq[k] + h01 * m[k + 1] + h11 * h * fq[k + 1]

    def masses(self, zs: list[float]) -> list[float]:
        """``mass`` at each depth, inlined (the scan's inner loop), the same operations in the same order."""
        h, clamp, m, fq = self.h, self.last - 1, self.m, self.fq
        out = []
        for z in zs:
            u = z / h
            k = int(u)
            if k > clamp:
                k = clamp
            t = u - k
            r = 1.0 - t
            out.append((1.0 + 2.0 * t) * r * r * m[k] + t * r * r * h * fq[k] + t * t * (3.0 - 2.0 * t) * m[k + 1]
                       + t * t * (t - 1.0) * h * fq[k + 1])
        return out

    def grid_masses(self, j0: int, j1: int, per_cell: int) -> list[float]:
        """``mass`` at the depths j h / per_cell, j0 <= j < j1 (the grid of the windows, per_cell steps to a
        cell of this trace): the Hermite weights of each phase made once.  The same values as ``mass`` to
        rounding (its t = u - k can differ in the last bits, and a node itself can be reached from either side)."""
        h, m, fq = self.h, self.m, self.fq
        weights = []
        for phase in range(per_cell):
            t = phase / per_cell
            r = 1.0 - t
            weights.append(((1.0 + 2.0 * t) * r * r, t * r * r * h, t * t * (3.0 - 2.0 * t), t * t * (t - 1.0) * h))
        if (j1 - 1) // per_cell > self.last - 1:
            raise IndexError("past the trace")
        out = []
        for j in range(j0, j1):
            k, phase = divmod(j, per_cell)
            a, b, c, d = weights[phase]
            out.append(a * m[k] + b * fq[k] + c * m[k + 1] + d * fq[k + 1])
        return out


def _estimates(a: list[float], b: list[float], c: list[float], m_inf: float) -> list[float]:
    """The observed-order estimate of f0 (``lattice_numpy.windowed_estimates``) from the three marches' M_e
    (N/2, N, 2N) at the same depths."""
    out = []
    log2, isfinite = math.log2, math.isfinite
    for x, y, z in zip(a, b, c):
        d1, d2 = x - y, y - z
        p = 0.3
        if d1 * d2 > 0.0:
            r = abs(d1) / abs(d2)
            if isfinite(r):
                p = min(max(log2(r), 0.3), 2.0)
        out.append(max(abs(d2), 0.25 * abs(d1)) / (2.0**p - 1.0) / m_inf)
    return out


def curve(xs: list[float], e1: float, e2: float, mu_w: float, n: int, tol: float) -> FloatCurve | None:
    """f0 of the 3D curve at resolution n at the points xs (x = M_t / M_inf), its error estimates (the march's
    from the three tabulated traces, plus the table's bound), converged flags and converged range, as
    ``tabulated.curve``; None where this path does not hold the request (the caller takes the numpy path)."""
    if not xs or abs(mu_w - MU_W) > 1e-12 * MU_W:
        return None
    m_inf = m_inf_unit(e1, e2, mu_w, 3)
    sing = singular_depths(e1, e2, mu_w, 3)
    ch = characteristics(e1, e2)
    z_trip = ch.round_trip_depth
    if math.isinf(sing.undefined_from_x) and z_trip / m_inf < JANSSEN_LIMIT_RATIO:
        return None  # the Janssen limit: the solver's closed form
    # ``solver._plan``
    h = z_trip / n
    z_budget = NODE_BUDGET / (2 * n + 1) * (h / 2.0) - 1.0 / ch.c_plus - 8.0 * h
    x_limit = min(sing.undefined_from_x, X_CAP, max(z_budget, 0.0) / m_inf)
    if max(xs) > x_limit:
        return None  # past the validity depth: the numpy path says so in its warnings
    z_march = min(max(xs) * m_inf, x_limit * m_inf)
    index = next((i for i, p in enumerate(PATCHES) if n in p.resolutions and z_march / z_trip <= p.s_max
                  and p.holds(e1, e2)), None)
    if index is None:
        return None
    data = load_patch(index)
    if data is None:
        return None
    patch = data.patch
    w = data.weights(e1, e2)
    zs = [min(x * m_inf, z_march) for x in xs]
    step = h / 4.0
    # the grid nodes j h/4 the windows can reach (a point's window ends within 9 steps past it, the points
    # are above z_march), and the deepest depth interpolated
    j_lim = int(z_march / step) + WINDOW_STEPS + 2
    z_top = j_lim * step + h
    traces = {}
    for v in (n // 2, n, 2 * n):
        full = patch.trace_nodes(v)
        count = min(full, int(z_top / (z_trip / v)) + 3)
        traces[v] = _Trace(data.trace(w, v, count), z_trip / v, full - 1)
    coarsest, coarse, fine = traces[n // 2], traces[n], traces[2 * n]
    # the values: Hermite on the Richardson trace (4 f(2N) - f(N)) / 3 on the coarse nodes
    k = min(len(coarse.s), (len(fine.s) + 1) // 2)
    rich = _Trace([(4.0 * fine.s[2 * i] - coarse.s[i]) / 3.0 for i in range(k)], h, coarse.last,
                  [(4.0 * fine.m[2 * i] - coarse.m[i]) / 3.0 for i in range(k)])
    f0 = tuple(rich.mass(z) / m_inf for z in zs)

    # the march's estimates on the fixed grid j h/4 (``lattice_numpy.windowed_estimates``), made as far as asked
    grid: list[float] = []

    def grid_to(j_max: int) -> list[float]:
        if j_max >= len(grid):
            # in chunks: the scan may stop early
            j0, j1 = len(grid), min(j_max + 65, j_lim + 1)
            grid.extend(_estimates(coarsest.grid_masses(j0, j1, 8), coarse.grid_masses(j0, j1, 4),
                                   fine.grid_masses(j0, j1, 2), m_inf))
        return grid

    reach = 2.0 * h + 1e-12

    def windowed(z: float) -> float:
        centre = round(z / step)
        g = grid_to(centre + WINDOW_STEPS)
        best = 0.0
        for o in range(-WINDOW_STEPS, WINDOW_STEPS + 1):
            j = max(centre + o, 0)
            if abs(j * step - z) <= reach:
                best = max(best, g[j])
        return max(_estimates(coarsest.masses([z]), coarse.masses([z]), fine.masses([z]), m_inf)[0], best)

    classes = patch.depth_classes
    bound = data.bound_f0[n]
    errors = tuple(windowed(z) + bound[depth_class(z / z_trip, n, classes)] for z in zs)
    converged = tuple(e <= tol and x <= x_limit for e, x in zip(errors, xs))
    # the converged range: ``lattice_numpy.scan_depths``, the windowed estimates at the grid's own nodes (there the
    # window is the nodes j - 8 .. j + 8: 8 steps of h / 4 are 2 h exactly), down to the first failure
    last_j = int(z_march / step)
    z_bad = last_j * step
    half = WINDOW_STEPS - 1  # 8 steps of h / 4 are within 2 h, the 9th is not
    # No window fails before it reaches a grid estimate above tol - (the largest bound): the scan starts there
    g = grid_to(last_j + half)
    threshold = tol - max(bound)
    first = next((i for i, e in enumerate(g[:last_j + half + 1]) if e > threshold), last_j + half + 1)
    for j in range(max(first - half, 0), last_j + 1):
        z = j * step
        if max(g[max(j - half, 0):j + half + 1]) + bound[depth_class(z / z_trip, n, classes)] > tol:
            z_bad = z
            break
    return FloatCurve(f0, errors, converged, min(z_bad, x_limit * m_inf) / m_inf, m_inf, sing.undefined_from_x)

