"""The run store shared by ``daq`` (writer) and ``service`` (reader). No serial I/O here.

The names below are loaded on first use (PEP 562): importing the run record
(``daq.store.record``, ``plausibility``, ``plate``, plain dataclasses and rules, all the
acquisition procedure reads) then loads neither SQLAlchemy nor the engine.  The imports under
``TYPE_CHECKING`` are the one list of the public names: type checkers read them, and
``_declared`` reads them to know which submodule defines each name.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # ``name as name``: an explicit re-export
    from .engine import DB_ENV_VAR as DB_ENV_VAR
    from .engine import DEFAULT_DB_URL as DEFAULT_DB_URL
    from .engine import make_engine as make_engine
    from .engine import resolve_db_url as resolve_db_url
    from .engine import utc_now as utc_now
    from .record import RunStatus as RunStatus
    from .schema import Base as Base
    from .schema import Campaign as Campaign
    from .schema import Meta as Meta
    from .schema import Reading as Reading
    from .schema import Rig as Rig
    from .schema import Run as Run
    from .schema import RunEvent as RunEvent
    from .schema import Step as Step


def _declared() -> dict[str, str]:
    """Return public name -> defining submodule, from this file's ``if TYPE_CHECKING:`` imports."""
    tree = ast.parse(Path(__file__).read_text(encoding="utf-8"))
    block = next(node for node in tree.body if isinstance(node, ast.If) and isinstance(node.test, ast.Name)
                 and node.test.id == "TYPE_CHECKING")
    return {alias.name: f"{__name__}.{node.module}" for node in block.body
            if isinstance(node, ast.ImportFrom) for alias in node.names}


_WHERE = _declared()
__all__ = sorted(_WHERE)

if not TYPE_CHECKING:  # hidden from type checkers, which see the names themselves above

    def __getattr__(name: str) -> Any:
        if name not in _WHERE:
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(_WHERE[name]), name)
        globals()[name] = value  # once loaded, a plain attribute
        return value

    def __dir__() -> list[str]:
        return sorted(set(globals()) | set(_WHERE))
