"""Every repository path named in the docs, the docstrings and the comments exists.

A page or a comment that sends a reader to a file that has since moved (the relaxation criterion
once lived at the top of ``daq/``) is a small lie; mkdocs checks the site's links, this the rest:
every ``daq/…``, ``models/…``, ``service/…``, ``simulator/…``, ``tests/…``, ``benchmarks/…``,
``scripts/…`` or ``docs/…`` file name in a tracked text file, relative to the repository or to
the file that names it. Placeholders in capitals (``daq/instruments/NAME/driver.py``) are a
pattern, not a path."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PATH = re.compile(r"(?<![\w./-])((?:daq|models|service|simulator|tests|benchmarks|scripts|docs)/[\w./-]*\w"
                  r"\.(?:py|md|toml|txt|npz|html|js|yml|json|css|png|svg))")
PLACEHOLDER = re.compile(r"/[A-Z]+/")
TEXT = (".py", ".md", ".toml", ".yml", ".txt", ".pages")


def _tracked() -> list[str]:
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return [f for f in out.splitlines() if f.endswith(TEXT) and f != ".ci/constraints.txt"]


def test_the_pattern_finds_a_path_and_skips_placeholders() -> None:
    found = [m.group(1) for m in PATH.finditer("see ``daq/procedure/relax.py`` and daq/instruments/NAME/driver.py.")]
    assert found == ["daq/procedure/relax.py", "daq/instruments/NAME/driver.py"]
    assert PLACEHOLDER.search(found[1]) and not PLACEHOLDER.search(found[0])


def test_every_named_path_exists() -> None:
    missing = []
    for name in _tracked():
        text = (ROOT / name).read_text(errors="replace")
        for match in PATH.finditer(text):
            path = match.group(1)
            if PLACEHOLDER.search(path) or (ROOT / path).exists() or ((ROOT / name).parent / path).exists():
                continue
            missing.append(f"{name}:{text.count(chr(10), 0, match.start()) + 1}: {path}")
    assert not missing, "paths that do not exist:\n" + "\n".join(missing)
