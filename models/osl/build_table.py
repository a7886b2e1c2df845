"""Build the OSL table (``models/osl/osl_table.npz``): ``python -m models.osl.build_table``.

At each of the 12 x 22 Chebyshev-Lobatto nodes in (log eta1, delta) (``models.osl.table``) the
marches of the tabulated curves (N = 32, 64, 128, 256) run down to S_MAX round trips plus a margin, and their wall
traces sigma_rz(R, j h) are turned into Chebyshev coefficients, node by node.  Nodes past the
admissible edge mu_w eta2 < 1 (the corner of the box at large eta1 and delta) are marched all the
same: the march does not need admissibility, and the series needs its nodes; such parameters are
never answered.

Then the check: at ``--check`` parameter points drawn at random inside the box (admissible, none a
build node) and at random depths down to S_MAX round trips, the table's curve is compared with the
march's (``solver._lattice_curve``, which never reads the table).  The bound written into the table
is four times the largest difference seen, for f0 and for fQ (fQ above its field-unbounded depth,
the only place it can be converged), in each depth class (``table.depth_class``: each round trip,
and the few cells around each front return, where the table is least accurate); the build prints
them, the worst error-estimate ratio and how many converged flags differ.  About a minute on a 2-core machine.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from models.osl import lattice, solver, table

BOUND_FACTOR = 4.0


def node_traces(patch: table.Patch, eta1: float, eta2: float) -> np.ndarray:
    """The patch's wall traces at one parameter set, concatenated."""
    from models.osl.params import characteristics

    ch = characteristics(eta1, eta2)
    out = []
    none = np.zeros(0)
    for n in patch.trace_resolutions:
        count = patch.trace_nodes(n)
        z_max = (count - 1) * ch.round_trip_depth / n
        trace = solver._march(eta1, eta2, table.MU_W, 3, n, z_max, none, none, none, lattice)
        if trace.s.size < count:
            raise RuntimeError(f"march at N = {n} gave {trace.s.size} nodes, {count} needed")
        out.append(trace.s[:count])
    return np.concatenate(out)


def coefficients(patch: table.Patch, values: np.ndarray) -> np.ndarray:
    """Chebyshev coefficients (n_eta1 * n_delta, nodes) of values at the patch's Lobatto nodes (same shape)."""
    va = np.polynomial.chebyshev.chebvander(table.chebyshev_nodes(patch.n_eta1), patch.n_eta1 - 1)
    vd = np.polynomial.chebyshev.chebvander(table.chebyshev_nodes(patch.n_delta), patch.n_delta - 1)
    grid = values.reshape(patch.n_eta1, patch.n_delta, -1)
    coef = np.einsum("ik,jl,kln->ijn", np.linalg.inv(va), np.linalg.inv(vd), grid)
    return coef.reshape(patch.n_eta1 * patch.n_delta, -1)


def check_points(patch: table.Patch, count: int, seed: int) -> list[tuple[float, float]]:
    """Admissible random parameter points inside the patch (off its build nodes), none in an earlier patch
    (which answers them)."""
    rng = np.random.default_rng(seed)
    out: list[tuple[float, float]] = []
    earlier = table.PATCHES[:table.PATCHES.index(patch)]
    while len(out) < count:
        eta1 = math.exp(rng.uniform(math.log(patch.eta1_range[0]), math.log(patch.eta1_range[1])))
        eta2 = table.eta2_of(eta1, rng.uniform(*patch.delta_range))
        if table.MU_W * eta2 < 1.0 - 1e-3 and not any(p.holds(eta1, eta2) for p in earlier):
            out.append((eta1, eta2))
    return out


def compare(patch: table.Patch, points: list[tuple[float, float]], seed: int, n: int,
            depths: int = 120) -> dict[str, Any]:
    """Largest |table - march| of f0 and fQ at resolution n over the points, and how the estimates and
    converged flags compare."""
    from models.osl import tabulated
    from models.osl.params import characteristics, m_inf_unit

    rng = np.random.default_rng(seed + n)
    f0_worst, fq_worst = np.zeros(patch.depth_classes), np.zeros(patch.depth_classes)
    flags_differ, values, estimate_ratio = 0, 0, 0.0
    tol = solver.DEFAULT_TOLERANCE
    for eta1, eta2 in points:
        ch = characteristics(eta1, eta2)
        m_inf = m_inf_unit(eta1, eta2, table.MU_W, 3)
        x = np.sort(rng.uniform(0.0, patch.s_max, depths)) * ch.round_trip_depth / m_inf
        ours = tabulated.curve(x, eta1, eta2, table.MU_W, 3, n, tol)
        found = table.find(eta1, eta2, table.MU_W, 3, n, patch.s_max)
        if ours is None or found is None or found.patch is not patch:
            raise RuntimeError(f"the table does not cover its own check point ({eta1}, {eta2})")
        march = solver._lattice_curve(x, eta1, eta2, table.MU_W, 3, n, tol, ())
        bounded = x < march.singular.field_unbounded_from_x
        cls = table.depth_class(x * m_inf / ch.round_trip_depth, n, patch.depth_classes)
        np.maximum.at(f0_worst, cls, np.abs(ours.f0 - march.f0))
        np.maximum.at(fq_worst, cls[bounded], np.abs(ours.fq - march.fq)[bounded])
        flags = (ours.f0_converged != march.f0_converged) | (ours.fq_converged != march.fq_converged)
        flags_differ += int(flags.sum())
        values += x.size
        # above 1: the table's estimate is the lower (counted where it matters: march estimates above tol / 100)
        relevant = march.f0_error > 0.01 * tol
        ratio = march.f0_error[relevant] / ours.f0_error[relevant]
        estimate_ratio = max(estimate_ratio, float(ratio.max(initial=0.0)))
    return {"f0": f0_worst, "fq": fq_worst, "flags": flags_differ, "values": values, "estimate_ratio": estimate_ratio}


def _save(coefs: list[np.ndarray], bounds: list[dict[int, tuple[np.ndarray, np.ndarray]]]) -> None:
    arrays: dict[str, Any] = {"layout": np.array(table.LAYOUT, dtype=np.float64)}
    for i, (patch, coef, bound) in enumerate(zip(table.PATCHES, coefs, bounds)):
        arrays[f"coef_{i}"] = coef
        arrays[f"bound_f0_{i}"] = np.stack([bound[n][0] for n in patch.resolutions])
        arrays[f"bound_fq_{i}"] = np.stack([bound[n][1] for n in patch.resolutions])
    # a new file renamed over the old one, never the old one rewritten: a process that has the table
    # memory-mapped (``table_floats``) keeps reading the file it mapped, and a failed build leaves no half
    # table behind
    path = Path(table.TABLE_PATH)
    partial = path.with_name(f".{path.name}.{os.getpid()}.partial.npz")
    try:
        np.savez(partial, **arrays)
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)
    table.load.cache_clear()


def build(check: int = 200, seed: int = 23) -> list[dict[int, dict[str, Any]]]:
    """Build the table, check each patch at each of its resolutions, write it; returns the check's figures."""
    coefs = []
    for patch in table.PATCHES:
        values = np.stack([node_traces(patch, e1, e2) for e1, e2 in table.node_parameters(patch)])
        coefs.append(coefficients(patch, values).astype(np.float32))  # 1e-7 relative: far below the bounds
    # the check runs on the coefficients as shipped, with zero bounds
    _save(coefs, [{n: (np.zeros(p.depth_classes),) * 2 for n in p.resolutions} for p in table.PATCHES])
    figures, bounds = [], []
    for i, patch in enumerate(table.PATCHES):
        points = check_points(patch, check, seed + i)
        got = {n: compare(patch, points, seed + i, n) for n in patch.resolutions}
        figures.append(got)
        # a class the check never sampled gets the largest bound seen in the patch
        bounds.append({n: tuple(np.maximum(BOUND_FACTOR * np.where(f[k] > 0, f[k], f[k].max()), 1e-10)
                                for k in ("f0", "fq")) for n, f in got.items()})
    _save(coefs, bounds)
    return figures


def main(argv: list[str] | None = None) -> int:
    """Build, check and write the table; print the check's figures."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--check", type=int, default=200, help="random parameter points of the check (default 200)")
    parser.add_argument("--seed", type=int, default=23)
    a = parser.parse_args(argv)
    figures = build(a.check, a.seed)
    print(f"{table.TABLE_PATH.name}: {table.TABLE_PATH.stat().st_size / 1e6:.2f} MB")
    for patch, got in zip(table.PATCHES, figures):
        print(f"patch eta1 in {patch.eta1_range}, delta in {patch.delta_range}, {patch.n_eta1} x {patch.n_delta} "
              f"nodes, down to {patch.s_max:g} round trips")
        for n, f in got.items():
            print(f"  resolution {n}: {a.check} parameter points x 120 depths off the build grid, against the march")
            for k in ("f0", "fq"):
                print(f"    largest |table - march| of {k} by depth class (trip 0, -, trip 1, return 1, trip 2, "
                      f"...; written x{BOUND_FACTOR:g}): " + " ".join(f"{v:.1e}" for v in f[k]))
            print(f"    converged flags that differ: {int(f['flags'])} of {int(f['values'])}; largest march "
                  f"estimate / table estimate (march estimates above 1e-6): {f['estimate_ratio']:.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
