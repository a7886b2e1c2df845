"""The truth's OSL tables kept on disk (simulator.world.truth_cache): what is read back is what was computed.

The reference is the march itself: a node computed with the cache off, in the same process.
"""

from __future__ import annotations

import json

import pytest

from simulator.rig import parse_scene
from simulator.world import truth, truth_cache
from simulator.world.truth import TruthModel

NODE = 310  # 1.550 g/cm3, inside scene 'paper''s densities


def fresh_node(monkeypatch, folder):
    """Node ``NODE`` of scene 'paper' from a new process's point of view: no in-memory tables."""
    monkeypatch.setattr(truth, "_TABLES", {})
    monkeypatch.setenv(truth_cache.CACHE_ENV, str(folder))
    return TruthModel(parse_scene("paper")).node(NODE)


@pytest.fixture
def computed(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))  # where it would go if 'off' were ignored
    return fresh_node(monkeypatch, "off")


def test_a_kept_node_is_read_back_bit_for_bit_and_not_computed_again(monkeypatch, tmp_path, computed):
    assert fresh_node(monkeypatch, tmp_path) == computed  # computed, and kept
    [kept] = tmp_path.glob("*.json")

    def no_march(self, rho):
        raise AssertionError("the node was computed again")

    monkeypatch.setattr(TruthModel, "_compute_node", no_march)
    assert fresh_node(monkeypatch, tmp_path) == computed
    assert json.loads(kept.read_text())["key"].startswith("(('osl'")


def test_a_changed_model_source_is_a_miss(monkeypatch, tmp_path, computed):
    fresh_node(monkeypatch, tmp_path)
    monkeypatch.setattr(truth_cache, "code_fingerprint", lambda: "another version of models")
    assert fresh_node(monkeypatch, tmp_path) == computed
    assert len(list(tmp_path.glob("*.json"))) == 2  # kept beside the old one, under another name


def test_a_damaged_file_is_computed_again_and_replaced(monkeypatch, tmp_path, computed):
    fresh_node(monkeypatch, tmp_path)
    [kept] = tmp_path.glob("*.json")
    kept.write_text('{"key": "truncated')
    assert fresh_node(monkeypatch, tmp_path) == computed
    assert json.loads(kept.read_text())["table"]["gravity_g"] == list(computed.gravity_g)


def test_off_keeps_nothing_and_an_unwritable_folder_is_no_error(monkeypatch, tmp_path, computed):
    assert not any(tmp_path.iterdir())  # the 'off' fixture wrote nowhere: not here, nor in the default folder
    blocked = tmp_path / "a file, not a folder"
    blocked.write_text("")
    assert fresh_node(monkeypatch, blocked / "cache") == computed
