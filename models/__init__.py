"""Pure numerical physics of the granular column: Janssen, OSL, IFE, empirical; fits.

No I/O, no clocks: every function maps numbers to numbers (docs/theory/).  The uniform
entry points are ``predict`` (any model's M_e with validity flags), ``fit_model`` (the paper's E
criterion), ``build_ensemble`` (averages at a target density) and ``overshoot`` / ``collapse``.

Names are loaded on first use (PEP 562): ``import models`` is cheap, and ``models.predict`` for a
closed-form model never loads the compiled solvers (numba) or the fitter (scipy.optimize).

The public names are declared once, in ``__init__.pyi`` beside this file: type checkers read it
as the package's interface, and this module reads its ``from .module import name as name``
lines to know which module defines each name (``_public``) and what ``__all__`` is, when a public name (or
``__all__``, or ``dir``) is first asked for: ``import models.osl.tabulated`` does not read the stub at all.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
from typing import Any


def _declared(stub: str | os.PathLike[str]) -> dict[str, str]:
    """Return public name -> defining module, from the stub's ``from .module import name as name`` lines.

    Read with string methods (``ast`` would cost a fresh process its import, some 5 ms on a loaded machine,
    before ``daq predict`` can answer): a statement is a line starting ``from .``, its names either on the
    line or in parentheses over the following lines (tests/test_models/test_lazy_loading.py checks it
    against ``ast``)."""
    where: dict[str, str] = {}
    name_of_stub = os.path.basename(stub)
    with open(stub, encoding="utf-8") as f:
        text = f.read()
    for chunk in ("\n" + text).split("\nfrom .")[1:]:
        module, sep, rest = chunk.partition(" import ")
        if not sep or not all(part.isidentifier() for part in module.split(".")):
            raise ImportError(f"{name_of_stub}: cannot read 'from .{chunk.splitlines()[0]}'")
        names = rest[1:rest.index(")")] if rest.startswith("(") else rest.split("\n", 1)[0]
        for item in " ".join(line.split("#")[0] for line in names.splitlines()).split(","):
            name, _, alias = item.strip().partition(" as ")
            if not name:
                continue
            if alias.strip() != name:  # in a stub only ``x as x`` re-exports; keep the two in step
                raise ImportError(f"{name_of_stub}: write 'from .{module} import {name} as {name}' so that {name} "
                                  f"is exported")
            where[name] = f"models.{module}"
    return where


_where: dict[str, str] = {}  # filled by the first _public()


def _public() -> dict[str, str]:
    """Public name -> defining module, read from the stub on first use (``os.path``, not ``pathlib``: a
    fresh process may not have loaded it)."""
    if not _where:
        _where.update(_declared(os.path.join(os.path.dirname(__file__), "__init__.pyi")))
    return _where


# No public name is also a submodule's (``predict`` lives in ``models.prediction``), so that nothing here
# is imported before it is asked for: ``import models.osl.tabulated`` loads neither the registry nor the
# other models, and a submodule's import can never rebind a public name to the module.


def __getattr__(name: str) -> Any:
    if name == "__all__":
        value: Any = sorted(_public())
    elif name not in _public():  # a submodule used as an attribute (models.table1), as eager imports allowed
        if importlib.util.find_spec(f"models.{name}") is None:
            raise AttributeError(f"module 'models' has no attribute {name!r}")
        return importlib.import_module(f"models.{name}")  # the import binds it here too
    else:
        value = getattr(importlib.import_module(_public()[name]), name)
    globals()[name] = value  # once loaded, a plain attribute
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_public()))
