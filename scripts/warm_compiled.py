"""Compile the numba kernels once, into their on-disk cache, before the test suite starts.

The models' compiled kernels (the OSL lattice march, its values-only call for fits and its
regularised grid, the IFE march by characteristics) are cached next to their sources
(``numba.njit(cache=True)``). A fresh clone has no cache, and each pytest-xdist worker that
reaches one of these kernels first compiles it itself: measured on this 2-core machine, about
22 s of CPU for the IFE march, 5 s for OSL's march, about 6 s more for its one-call curve
(``lattice.curve``) and 7 s for its values-only call, paid once per worker. ``.ci/run`` runs
this on the second core while docs, ruff and mypy keep the first one busy, so the workers load the
kernels from the cache instead::

    python -m scripts.warm_compiled     # prints what it compiled and how long each took

It calls the models' public functions on small problems, forcing the compiled OSL march (the
solver would otherwise use its numpy march for a small job), so that every signature the
library uses is compiled. It also opens the simulator's most used scenes, whose truth tables are
kept on disk (``simulator.world.truth_cache``), so that no worker marches them first. Running it
twice costs only the loading.
"""

from __future__ import annotations

import time
from collections.abc import Callable


def _osl_lattice() -> None:
    from models.osl import solver

    solver.KERNELS = "compiled"  # the solver's own switch: numba's march even for a small job
    try:
        solver.osl_curve([0.5, 1.0, 2.0], eta1=0.64, eta2=0.5, mu_w=0.4, overloads_over_m_inf=(0.5,))
        solver.osl_curve([0.5, 1.0], eta1=0.64, eta2=0.5, mu_w=0.4, dimension=2)
    finally:
        solver.KERNELS = "auto"


def _osl_values() -> None:
    from models.osl import solver

    solver.osl_values([0.5, 1.0, 2.0], eta1=0.64, eta2=0.5, mu_w=0.4)  # a fit's inner loop: always compiled
    solver.osl_values([0.5, 1.0], eta1=0.64, eta2=0.5, mu_w=0.4, dimension=2)


def _osl_regularised() -> None:
    from models.osl import solver

    solver.osl_curve([0.5, 1.0], eta1=0.64, eta2=0.5, mu_w=0.4, axis_length_r=0.5)


def _ife_characteristics() -> None:
    from models.ife.moc import ife_moc_apparent_mass

    ife_moc_apparent_mass([20.0, 60.0], phi_deg=30.0, phi_w_deg=22.0, density_g_cm3=1.5, diameter_cm=3.8)
    ife_moc_apparent_mass([20.0], phi_deg=30.0, phi_w_deg=22.0, density_g_cm3=1.5, diameter_cm=3.8,
                          overload_g=20.0)


def _truth_tables() -> None:
    import simulator

    for scene in ("ideal", "paper"):  # the scenes most tests and every recorded demo open
        simulator.open_rig("warm", scene=scene, seed=0)
        simulator.close_rig("warm")


KERNELS: dict[str, Callable[[], None]] = {
    "OSL lattice march": _osl_lattice,
    "OSL values-only march (fits)": _osl_values,
    "OSL regularised grid": _osl_regularised,
    "IFE march by characteristics": _ife_characteristics,
    "simulator truth tables (ideal, paper)": _truth_tables,
}


def main() -> int:
    """Compile (or load) every kernel; print one line each."""
    for name, warm in KERNELS.items():
        start = time.perf_counter()
        warm()
        print(f"{name}: {time.perf_counter() - start:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
