"""The docs site opens on a getting-started page whose every ``daq`` command is one daq accepts."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from daq.cli import build_parser

DOCS = Path(__file__).resolve().parents[1] / "docs"
PAGE = DOCS / "getting-started.md"


def _nav(pages: Path) -> list[str]:
    return [line.strip()[2:] for line in pages.read_text().splitlines() if line.strip().startswith("- ")]


def test_getting_started_leads_the_site():
    assert _nav(DOCS / ".pages")[:2] == ["index.md", "getting-started.md"]  # first after the home page
    assert "(getting-started.md)" in (DOCS / "index.md").read_text().split("## ")[0]  # linked before any section


def _commands() -> list[str]:
    blocks = re.findall(r"```sh\n(.*?)```", PAGE.read_text(), flags=re.S)
    lines = [line.split("#")[0].strip() for block in blocks for line in block.splitlines()]
    return [line for line in lines if line.startswith("daq ")]


def test_the_page_shows_the_main_steps():
    words = {shlex.split(c)[1] for c in _commands()}
    assert {"run", "runs", "show", "demo", "serve", "export"} <= words


@pytest.mark.parametrize("command", _commands())
def test_every_daq_command_on_the_page_parses(command):
    argv = shlex.split(command)[1:]
    args = build_parser(only=argv[0]).parse_args(argv)  # raises UsageError (one line) on a bad option
    assert args.command == argv[0]
