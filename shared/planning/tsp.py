"""Exact Held-Karp tours over a few targets, vectorised over many metrics ("worlds") at once.

Positions index rows and columns of a distance matrix; targets are a subset of positions and a
mask over targets is an integer whose bit `i` stands for `target_pos[i]`.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from shared.planning.native import core

__all__ = ["held_karp_table", "masks_by_popcount", "tour_cost", "tour_order"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

_MASK_CACHE: dict[int, list[IntArray]] = {}


def masks_by_popcount(n_targets: int) -> list[IntArray]:
    """All masks over `n_targets` bits, grouped by how many bits they set (index = popcount)."""
    if n_targets not in _MASK_CACHE:
        masks = np.arange(1 << n_targets, dtype=np.int64)
        counts = np.zeros_like(masks)
        for bit in range(n_targets):
            counts += (masks >> bit) & 1
        _MASK_CACHE[n_targets] = [masks[counts == k] for k in range(n_targets + 1)]
    return _MASK_CACHE[n_targets]


def held_karp_table(
    dist: FloatArray, target_pos: IntArray, home_pos: int, *, compiled: bool = True
) -> FloatArray:
    """Cheapest walk from each position through every target of each mask, ending at home.

    `dist` has shape (W, P, P) (or (P, P) for one world) and must be a metric closure (shortest
    path distances, `inf` where unreachable). Returns `F` with shape (W, 2**T, P) (or
    (2**T, P)) where `F[w, mask, p]` is the cost of the best such walk in world `w`.
    The compiled core builds it when it can; `compiled=False` runs this NumPy reference.
    """
    single = dist.ndim == 2
    d = dist[None] if single else dist
    if compiled and core is not None:
        # The same sums and minima in C++ (`_core.held_karp`), so the same table.
        table: FloatArray = core.held_karp(
            np.ascontiguousarray(d, dtype=np.float64),
            np.ascontiguousarray(target_pos, dtype=np.int64),
            int(home_pos),
        )
        return table[0] if single else table
    n_worlds, n_pos, _ = d.shape
    n_targets = len(target_pos)
    table = np.full((n_worlds, 1 << n_targets, n_pos), np.inf)
    table[:, 0, :] = d[:, :, home_pos]
    groups = masks_by_popcount(n_targets)
    # to_target[w, p, i]: distance from position p to target i in world w.
    to_target = d[:, :, target_pos]
    for size in range(1, n_targets + 1):
        masks = groups[size]
        best = np.full((n_worlds, len(masks), n_pos), np.inf)
        for i in range(n_targets):
            bit = 1 << i
            has = masks[(masks & bit) != 0]
            if has.size == 0:
                continue
            rows = np.searchsorted(masks, has)
            # Arrive at target i, then finish the rest of the mask from there.
            rest = table[:, has ^ bit, target_pos[i]]  # (W, m)
            candidate = to_target[:, None, :, i] + rest[:, :, None]  # (W, m, P)
            np.minimum(best[:, rows, :], candidate, out=candidate)
            best[:, rows, :] = candidate
        table[:, masks, :] = best
    return table[0] if single else table


def _bits_of(mask: int) -> IntArray:
    return np.array([i for i in range(mask.bit_length()) if mask >> i & 1], dtype=np.int64)


def tour_cost(table: FloatArray, first_leg: FloatArray, mask: int) -> float:
    """Cheapest walk from anywhere through `mask` home, over a stops table.

    `table` is a one-world (2**T, S) table over stops (0 = home, 1 + i = target i);
    `first_leg[s]` is the distance from where the walk starts to stop `s`.
    """
    if not mask:
        return float(first_leg[0])
    idx = _bits_of(mask)
    return float(np.min(first_leg[1 + idx] + table[mask ^ (1 << idx), 1 + idx]))


def tour_order(
    table: FloatArray, first_leg: FloatArray, stop_dist: FloatArray, mask: int
) -> list[int]:
    """The target order of the walk `tour_cost` prices (indices of targets)."""
    order: list[int] = []
    leg = first_leg
    while mask:
        idx = _bits_of(mask)
        i = int(idx[np.argmin(leg[1 + idx] + table[mask ^ (1 << idx), 1 + idx])])
        order.append(i)
        mask ^= 1 << i
        leg = stop_dist[1 + i]
    return order
