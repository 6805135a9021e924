"""Communication graphs of the formation: who each UAV listens to for phase consensus (a_ij = 1).

A graph maps each UAV id to the ids whose LOS angle enters its consensus term. State
tuples and target shares still reach every UAV (the bus broadcasts); the graph says whose
phase each UAV coordinates with, as SPEC's adjacency A does.
"""
from __future__ import annotations

Graph = dict[int, tuple[int, ...]]  # uav id -> neighbours it listens to


def complete(ids: tuple[int, ...]) -> Graph:
    return {i: tuple(j for j in ids if j != i) for i in ids}


def ring(ids: tuple[int, ...]) -> Graph:
    """Each UAV listens to its two neighbours in id order (one for n = 2)."""
    n = len(ids)
    return {ids[k]: tuple(sorted({ids[(k - 1) % n], ids[(k + 1) % n]} - {ids[k]})) for k in range(n)}


def from_edges(ids: tuple[int, ...], edges: list[tuple[int, int]]) -> Graph:
    """Directed edges (from, to): `to` listens to `from`."""
    g: dict[int, set[int]] = {i: set() for i in ids}
    for src, dst in edges:
        g[dst].add(src)
    return {i: tuple(sorted(v)) for i, v in g.items()}


def strongly_connected(g: Graph) -> bool:
    """Every UAV's phase reaches every other along the edges (needed for the consensus to agree)."""
    ids = list(g)
    if len(ids) <= 1:
        return True

    def reach(start: int, nxt: dict[int, set[int]]) -> set[int]:
        seen, todo = {start}, [start]
        while todo:
            for j in nxt[todo.pop()]:
                if j not in seen:
                    seen.add(j)
                    todo.append(j)
        return seen

    listens = {i: set(g[i]) for i in ids}
    heard_by = {i: {j for j in ids if i in g[j]} for i in ids}
    return reach(ids[0], listens) == set(ids) == reach(ids[0], heard_by)
