"""The random streams of a scenario: every draw comes from a generator seeded from the scenario's
seed and a stream number, ``default_rng(SeedSequence([seed, stream]))``: stream 0 is the
measurement noise, stream 1 + i the i-th item of the ``faults`` list."""

from __future__ import annotations

import numpy as np

NOISE_STREAM = 0
FAULT_STREAM_BASE = 1


def rng_for(seed: int, stream: int) -> np.random.Generator:
    """The generator of one random stream of a scenario (0: noise, 1 + i: ``faults[i]``)."""
    return np.random.default_rng(np.random.SeedSequence([seed, stream]))
