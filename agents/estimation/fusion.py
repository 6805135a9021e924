"""Fusion of a peer's estimate with one's own when their correlation is unknown.

Peers share *fused* estimates (each has already absorbed the other's earlier shares), so
a Kalman update would count the same information twice and grow overconfident. Covariance
intersection is consistent for any correlation:
    P^-1 = w P1^-1 + (1 - w) P2^-1,   x = P (w P1^-1 x1 + (1 - w) P2^-1 x2),
with w in closed form (Franken & Hupper 2005, "improved fast CI"):
    w = (det I1 - det I2 + det(I1 + I2)) / (2 det(I1 + I2)),  I = P^-1,
which needs no search, so it vectorises over runs x UAVs.
"""
from __future__ import annotations

import numpy as np

from agents.geometry import Array

_IU = {4: np.triu_indices(4), 5: np.triu_indices(5)}  # [x, y, vx, vy] and with the turn rate omega
_DIM_OF = {10: 4, 15: 5}  # entries of the upper triangle -> dimension


def covariance_intersection(x1: Array, P1: Array, x2: Array, P2: Array) -> tuple[Array, Array, Array]:
    """(x, P, w) fused from two estimates (..., 4) / (..., 4, 4) of unknown correlation."""
    # one call each for both inputs (numpy's per-call cost is most of the work on one track)
    I1, I2 = np.linalg.inv(np.stack(np.broadcast_arrays(P1, P2)))
    d1, d2, d12 = np.linalg.det(np.stack([I1, I2, I1 + I2]))
    w = np.clip((d1 - d2 + d12) / (2.0 * d12), 0.0, 1.0)
    wi = w[..., None, None]
    Iinv = wi * I1 + (1.0 - wi) * I2
    P = np.linalg.inv(Iinv)
    rhs = wi[..., 0] * np.einsum("...ij,...j->...i", I1, x1) + (1.0 - wi[..., 0]) * np.einsum("...ij,...j->...i", I2, x2)
    x = np.einsum("...ij,...j->...i", P, rhs)
    return x, 0.5 * (P + np.swapaxes(P, -1, -2)), w


def pack_cov(P: Array) -> tuple[float, ...]:
    """The upper-triangle entries of a 4x4 (10) or 5x5 (15, with the turn rate) covariance, row by row
    (what a TargetShare carries)."""
    P = np.asarray(P)
    return tuple(P[_IU[P.shape[-1]]].tolist())  # Python floats, as the codec wants


def unpack_cov(c: tuple[float, ...]) -> Array | None:
    """The covariance from its 10 or 15 entries; None unless it is a valid (symmetric positive definite) one."""
    n = _DIM_OF.get(len(c))
    if n is None:
        return None
    P = np.zeros((n, n))
    P[_IU[n]] = c
    P.T[_IU[n]] = c  # the lower triangle mirrors the upper
    if not np.isfinite(P).all():
        return None
    try:
        np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        return None
    return P
