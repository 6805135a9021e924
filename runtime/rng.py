"""One seeded random generator per noise source, so adding a source never shifts another's stream."""
from __future__ import annotations

import numpy as np

STREAM_SENSOR = 1  # per UAV: sensor noise
STREAM_LINK = 2  # per directed link: delay, jitter, drops
STREAM_WIND = 3  # the world's gusts (every UAV's, in one generator)


def stream(seed: int, kind: int, *ids: int) -> np.random.Generator:
    """Generator for source (kind, ids...) of a run seeded with `seed`."""
    return np.random.default_rng([seed, kind, *ids])
