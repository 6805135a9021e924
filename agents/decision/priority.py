"""Role arbitration for any n >= 2: the D(Phi) table generalised by a priority rule.

Pure, vectorised over leading (batch) dimensions, so the agent (one decision), the
metrics (ideal decisions over a whole trace) and the Monte Carlo runner (runs x UAVs)
call the same function. For n = 2 it returns exactly what SPEC's table gives
(tests/test_decision_table.py enumerates the 16 combinations).

Each UAV's state on a decision tick is (s(t), s(t-1)) and its *streak*, the number of
consecutive decision ticks it has had s = 1 (its observability history). Classes:
    C  continuous:     s(t) = s(t-1) = 1
    A  just acquired:  s(t) = 1, s(t-1) = 0
    L  just lost:      s(t) = 0, s(t-1) = 1
The rule, in order (n = 2 row of the table in brackets):
    1. exactly one UAV in C          -> it is Master         [(1,1,0,x), (1,1,1,0), ...]
    2. two or more in C              -> keep, if the Master is one of them or there is
                                        none yet; else the best of C   [(1,1,1,1) -> 0]
    3. none in C, some in A and L    -> the best of A        [(1,0,0,1) -> 1, (0,1,1,0) -> 2]
    4. otherwise                     -> undecidable (-1): the last valid decision stays
                                        [(1,0,0,0), (1,0,1,0), (0,x,0,x) -> -1]
"Best" is the longest streak, then the lowest id: one deterministic order that every UAV
computes identically from the same tuples. UAVs not heard (silent peers) take no part;
with fewer than two UAVs heard nothing can be arbitrated (-1), as for a silent peer at n = 2.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.geometry import any_last, sum_last

KEEP = 0
INVALID = -1

IntArray = NDArray[np.int64]


def _best(members: NDArray[np.bool_], streak: IntArray, ids: IntArray) -> IntArray:
    """Id of the member with the longest streak, then the lowest id (0 where there are no members)."""
    score = np.where(members, streak * 1024 - ids, np.iinfo(np.int64).min)  # ids <= 64 < 1024: the streak dominates
    return np.where(any_last(members), ids[np.argmax(score, axis=-1)], 0)


def arbitrate(s_now: ArrayLike, s_prev: ArrayLike, streak: ArrayLike, ids: ArrayLike,
              heard: ArrayLike, master: ArrayLike) -> IntArray:
    """The decision: the new Master's id (> 0), KEEP (0) or INVALID (-1).

    s_now, s_prev, streak, heard: (..., n) per UAV, in the order of `ids` (n,);
    master: (...) the Master currently held by the deciding UAV (0: none yet).
    """
    ids_a = np.asarray(ids, dtype=np.int64)
    h = np.asarray(heard, dtype=bool)
    now = (np.asarray(s_now) == 1) & h
    prev = np.asarray(s_prev) == 1
    st = np.asarray(streak, dtype=np.int64)
    m = np.asarray(master, dtype=np.int64)
    cont, acq, lost = now & prev, now & ~prev, h & ~now & prev
    n_cont = sum_last(cont)
    master_cont = any_last(cont & (ids_a == m[..., None]))
    best_c, best_a = _best(cont, st, ids_a), _best(acq, st, ids_a)
    d = np.where(n_cont == 1, best_c,
        np.where(n_cont >= 2, np.where(master_cont | (m == 0), KEEP, best_c),
        np.where(any_last(acq) & any_last(lost), best_a, INVALID)))
    return np.where(sum_last(h) >= 2, d, INVALID).astype(np.int64)


def arbitrate_one(s_now: list[int], s_prev: list[int], streak: list[int], ids: list[int], master: int) -> int:
    """arbitrate for one decision, every UAV in `ids` heard, on Python ints: the agent's decision tick (on numpy,
    arbitrate was 22 % of the agents' step time in a cProfile of 100 s of S3 in-process). The same rule;
    tests/test_decision_table.py checks both agree on every state of two and three UAVs."""
    if len(ids) < 2:
        return INVALID
    cont = [i for i, a, b in zip(ids, s_now, s_prev) if a == 1 and b == 1]
    score = {i: k * 1024 - i for i, k in zip(ids, streak)}  # as _best: the streak, then the lowest id

    def best(members: list[int]) -> int:
        return max(members, key=score.__getitem__)

    if len(cont) == 1:
        return cont[0]
    if len(cont) >= 2:
        return KEEP if (master in cont or master == 0) else best(cont)
    acq = [i for i, a, b in zip(ids, s_now, s_prev) if a == 1 and b != 1]
    lost = any(a != 1 and b == 1 for a, b in zip(s_now, s_prev))
    return best(acq) if acq and lost else INVALID


def next_streak(streak: ArrayLike, s_now: ArrayLike) -> IntArray:
    """Streak after a decision tick with observability s_now: +1 while seeing, 0 otherwise."""
    return np.where(np.asarray(s_now) == 1, np.asarray(streak, dtype=np.int64) + 1, 0)
