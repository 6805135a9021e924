"""The role-transition function D(Phi) of SPEC sect. 3, exactly as tabled."""
from __future__ import annotations

from typing import Iterable

# Phi = (s(1,t), s(1,t-1), s(2,t), s(2,t-1)) -> D
#   1 / 2: that UAV becomes Master; 0: keep the last valid decision; -1: invalid/undecidable.
D_TABLE: dict[tuple[int, int, int, int], int] = {
    (0, 0, 1, 1): 2,
    (0, 1, 1, 0): 2,
    (0, 1, 1, 1): 2,
    (1, 0, 0, 1): 1,
    (1, 0, 1, 1): 2,
    (1, 1, 0, 0): 1,
    (1, 1, 0, 1): 1,
    (1, 1, 1, 0): 1,
    (1, 1, 1, 1): 0,
}

KEEP = 0
INVALID = -1


def decide(phi: tuple[int, int, int, int]) -> int:
    """D(Phi); every combination not in the table is -1."""
    return D_TABLE.get(tuple(int(x) for x in phi), INVALID)  # type: ignore[arg-type]


def master_of(d: int, lower: int, higher: int) -> int:
    """The Master id that D names (1: the UAV in the first slots, the lower id; 2: the higher); 0 otherwise."""
    return lower if d == 1 else higher if d == 2 else 0


def bootstrap_master(seers: Iterable[int], current: int) -> int:
    """Before the first valid decision: the lowest id that sees the target (nobody sees: keep `current`).

    Our rule where SPEC is silent (docs/DESIGN.md): without it two UAVs that both see the
    target from the start would sit at D = 0 ("keep") with nothing to keep.
    """
    return min(seers, default=current)
