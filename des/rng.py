"""Random streams: one SeedSequence per run, one independent stream per named process.

Streams are keyed by a stable name (e.g. ``"arrival/3"``), not by creation order, so adding a
target does not change the other targets' randomness and common random numbers work across
policies (docs/kernel.md).
"""

from __future__ import annotations

import zlib

import numpy as np


class RandomStreams:
    """Independent ``numpy.random.Generator`` streams spawned from one run seed."""

    def __init__(self, seed: int) -> None:
        if seed < 0:
            raise ValueError(f"seed: must be >= 0, got {seed}")
        self.seed = int(seed)

    def stream(self, name: str) -> np.random.Generator:
        key = zlib.crc32(name.encode("utf-8"))
        return np.random.Generator(np.random.PCG64(np.random.SeedSequence(self.seed, spawn_key=(key,))))
