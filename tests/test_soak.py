"""The soak's verdicts (standoff.soak): what counts as growth, on health series built here."""
from __future__ import annotations

import numpy as np

from standoff.soak import verdicts


def _series(queued: np.ndarray, work: np.ndarray) -> dict[str, dict[str, np.ndarray]]:
    n = len(queued)
    return {"p": {"t": np.arange(n, dtype=float), "rss_mb": np.full(n, 70.0), "fds": np.full(n, 30.0),
                  "queued": queued.astype(float), "work_ms_p50": work, "work_ms_max": work}}


def test_a_queue_that_spikes_and_drains_is_flat_and_one_that_keeps_growing_is_not() -> None:
    calm, work = np.full(200, 2.0), np.full(200, 1.0)
    spike = calm.copy()
    spike[120] = 110  # a 2 s stall of a loaded machine, drained the next second
    v = verdicts(_series(spike, work), warmup=30.0, stretch=30.0)["p"]
    assert v["ok"] and v["queued_max"] == 110 and v["queued_last"] == 2.0, v
    growing = np.linspace(0.0, 400.0, 200)  # a process that falls behind
    v = verdicts(_series(growing, work), warmup=30.0, stretch=30.0)["p"]
    assert not v["ok"] and v["why"].startswith("queued_last"), v


def test_work_time_is_judged_only_when_the_run_had_the_machine_to_itself() -> None:
    work = np.concatenate([np.full(100, 1.0), np.full(100, 2.0)])  # twice the work per iteration at the end
    series = _series(np.full(200, 2.0), work)
    v = verdicts(series, warmup=30.0, stretch=30.0)["p"]
    assert not v["ok"] and v["why"] == "work_ratio 2.0 > 1.5", v
    v = verdicts(series, warmup=30.0, stretch=30.0, timing=False)["p"]
    assert v["ok"] and v["work_ratio"] == 2.0, v  # still reported
