"""The API page of ``models`` lists every name the package exports (``models.__all__``).

mkdocstrings renders what griffe finds by reading the source, and two things hide an export from it:
a name that is also a submodule (griffe sees the module: why ``predict`` lives in ``models.prediction``)
and a constant with no docstring.  Each export must be a documented non-module member of ``models``, or have its own
``:::`` directive on the page.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import models

griffe = pytest.importorskip("griffe", reason="griffe comes with the docs extra (mkdocstrings)")

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "api" / "models.md"


def test_every_export_of_models_is_on_its_api_page() -> None:
    package = griffe.load("models", search_paths=[str(ROOT)])
    own_directives = set(re.findall(r"^::: models\.[\w.]*?(\w+)$", PAGE.read_text(encoding="utf-8"), re.M))
    assert re.search(r"^::: models$", PAGE.read_text(encoding="utf-8"), re.M), "the page renders the package"
    missing = []
    for name in models.__all__:
        if name in own_directives:
            continue
        member = package.members.get(name)
        if member is None or member.is_module:
            missing.append(f"{name} (griffe sees {'a submodule' if member is not None else 'nothing'})")
        elif not member.docstring:
            missing.append(f"{name} (no docstring: mkdocstrings hides it)")
    assert not missing, f"not rendered on {PAGE.name}: {', '.join(missing)}"
