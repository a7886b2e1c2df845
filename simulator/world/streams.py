"""Independent, reproducible random streams, one per effect, created only when first used.

Two kinds of draws:

* :meth:`RandomStreams.generator` — a sequential numpy Generator for draws tied to events
  (one per fill, per tap, per command line). Same seed + same sequence of events = same numbers.
* :meth:`RandomStreams.normal_at` — a standard normal indexed by an integer (e.g. the balance's
  internal reading number), computed from a counter-based generator (Philox) so the value at
  index k does not depend on which other indices were asked for, or in what order.

Every stream is derived from the rig seed and the stream's name (CRC-32 of the name, never
Python's salted ``hash``). :attr:`RandomStreams.used` records the streams that drew anything:
an effect that is off must never appear there (tests check this).
"""

from __future__ import annotations

import zlib

import numpy as np

_BLOCK = 256  # normals per counter block of normal_at
_CACHED_BLOCKS = 4  # a reading window may straddle a block boundary


class RandomStreams:
    """Per-name random streams derived from one seed.

    Parameters
    ----------
    seed : int
        The rig seed (``seed=N`` in a sim:// URL), >= 0.
    """

    def __init__(self, seed: int) -> None:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed={seed!r} must be a whole number >= 0")
        self.seed = seed
        self.used: set[str] = set()
        self._generators: dict[str, np.random.Generator] = {}
        self._keys: dict[str, np.ndarray] = {}
        self._blocks: dict[str, dict[int, list[float]]] = {}

    def generator(self, name: str) -> np.random.Generator:
        """Return the sequential Generator of stream ``name`` (created on first use)."""
        gen = self._generators.get(name)
        if gen is None:
            self.used.add(name)
            gen = np.random.Generator(np.random.PCG64(self._sequence(name)))
            self._generators[name] = gen
        return gen

    def normal_at(self, name: str, index: int) -> float:
        """Return the standard normal number ``index`` (>= 0) of counter stream ``name``."""
        block, offset = divmod(index, _BLOCK)
        cache = self._blocks.get(name)
        if cache is None:
            cache = self._blocks[name] = {}
        values = cache.get(block)
        if values is None:
            if len(cache) >= _CACHED_BLOCKS:
                del cache[next(iter(cache))]  # oldest first: dicts keep insertion order
            # kept as Python floats (exactly the float64 values): indexing a list costs a tenth of numpy's
            values = cache[block] = self._block(name, block).tolist()
        return values[offset]

    def _block(self, name: str, block: int) -> np.ndarray:
        key = self._keys.get(name)
        if key is None:
            self.used.add(name)
            key = self._sequence(name).generate_state(2, np.uint64)
            self._keys[name] = key
        # The block number goes in the second counter word: the first one increments as the
        # block's numbers are drawn, so blocks never overlap.
        bitgen = np.random.Philox(key=key, counter=np.array([0, block, 0, 0], dtype=np.uint64))
        return np.random.Generator(bitgen).standard_normal(_BLOCK)

    def _sequence(self, name: str) -> np.random.SeedSequence:
        return np.random.SeedSequence(entropy=self.seed, spawn_key=(zlib.crc32(name.encode("utf-8")),))
