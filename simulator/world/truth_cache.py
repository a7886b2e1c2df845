"""The truth's OSL tables kept on disk between processes (a saving only: never an error).

A simulated rig of an OSL scene computes its truth tables when it opens: about 0.9 s of CPU for
scene ``paper`` (34 density nodes, two marches each), paid again by every new process (each
``daq run --sim``, ``daq demo``, ``python -m simulator``).  The tables are a pure function of the
truth's setup and of the code that computes them, so they are kept as small JSON files under

``$SILOLAB_TRUTH_CACHE`` (``off`` or empty: not kept), else ``$XDG_CACHE_HOME/silolab/truth-tables``,
else ``~/.cache/silolab/truth-tables``.

A file's name is the SHA-256 of the node's key and of the bytes of every source file of
``models`` and of the truth itself, so that a change to the models (or to how the tables are
made) is a miss, never a stale table.  Files are written atomically (a reader sees a whole file
or none); one that cannot be read or does not match its key is computed again.  The newest
``FILES_KEPT`` are kept (pruned at a process's first write).
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

CACHE_ENV = "SILOLAB_TRUTH_CACHE"
FILES_KEPT = 4096  # about 10 kB each: tens of scenes of a few dozen nodes


def cache_dir() -> Path | None:
    """The folder the tables are kept in, or None (not kept); see the module docstring."""
    given = os.environ.get(CACHE_ENV)
    if given is not None:
        return None if given.strip() in ("", "off") else Path(given)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "silolab" / "truth-tables"


@functools.cache
def code_fingerprint() -> str:
    """SHA-256 of the sources the tables depend on: the ``models`` package and this folder's truth."""
    import models

    roots = [Path(models.__file__).parent, Path(__file__).parent]
    digest = hashlib.sha256()
    for root in roots:
        for path in sorted(root.rglob("*")):
            if path.is_file() and "__pycache__" not in path.parts:
                digest.update(str(path.relative_to(root)).encode())
                digest.update(path.read_bytes())
    return digest.hexdigest()


def _file(key: str) -> Path | None:
    folder = cache_dir()
    if folder is None:
        return None
    name = hashlib.sha256(f"{code_fingerprint()}\n{key}".encode()).hexdigest()[:32]
    return folder / f"{name}.json"


def load(key: str) -> dict[str, Any] | None:
    """The table kept under ``key``, or None (not kept, unreadable, or another key's)."""
    file = _file(key)
    if file is None:
        return None
    try:
        kept = json.loads(file.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(kept, dict) or kept.get("key") != key or not isinstance(kept.get("table"), dict):
        return None
    return kept["table"]


def store(key: str, table: dict[str, Any]) -> None:
    """Keep ``table`` (JSON-able; inf allowed) under ``key`` for the next process, atomically."""
    file = _file(key)
    if file is None:
        return
    tmp = None
    try:
        file.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=file.parent, prefix=".truth.")
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            json.dump({"key": key, "table": table}, handle)
        os.replace(tmp, file)
        tmp = None
        _prune_once(file.parent)
    except OSError:
        pass  # a read-only or full cache folder: the next process computes the table again
    finally:
        if tmp is not None:  # written in part (a full disk): not left behind
            Path(tmp).unlink(missing_ok=True)


_PRUNED: set[Path] = set()


def _prune_once(folder: Path) -> None:
    """Keep the newest FILES_KEPT files of ``folder``, once per process (a rig's first open stores a few
    dozen nodes; listing the folder after each would be that many listings of up to FILES_KEPT files)."""
    if folder in _PRUNED:
        return
    _PRUNED.add(folder)
    kept = sorted(folder.glob("*.json"), key=lambda f: f.stat().st_mtime)
    for stale in kept[:-FILES_KEPT]:
        stale.unlink(missing_ok=True)
