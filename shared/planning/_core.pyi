"""Types of the compiled search core (`_core.pyx`)."""

from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

class Search:
    expanded: int
    def __init__(
        self, problem: dict[str, Any], bound: dict[str, Any], root: tuple[int, int, int, int]
    ) -> None: ...
    def run(
        self,
        clock: Callable[[], float],
        deadline: float,
        max_expansions: int,
        tips_per_iteration: int,
    ) -> bool: ...
    @property
    def lower_bound(self) -> float: ...
    @property
    def node_count(self) -> int: ...
    def best(
        self, pos: int, visited: int, open_mask: int, blocked_mask: int
    ) -> tuple[int, int, int] | None: ...
    def heuristic(self, pos: int, visited: int, open_mask: int, blocked_mask: int) -> float: ...

def held_karp(
    dist: npt.NDArray[np.float64], target_pos: npt.NDArray[np.int64], home: int
) -> npt.NDArray[np.float64]: ...
def toll_table(
    table: npt.NDArray[np.float64], leg: npt.NDArray[np.float64], via: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]: ...
def insert_edges(
    dist: npt.NDArray[np.float64],
    ends: npt.NDArray[np.int64],
    costs: npt.NDArray[np.float64],
    active: npt.NDArray[np.uint8],
) -> npt.NDArray[np.float64]: ...
def tour_changes(
    det: npt.NDArray[np.float64],
    ends: npt.NDArray[np.int64],
    costs: npt.NDArray[np.float64],
    p_block: npt.NDArray[np.float64],
    stop_pos: npt.NDArray[np.int64],
) -> npt.NDArray[np.float64]: ...
def bound_tables(
    det: npt.NDArray[np.float64],
    ends: npt.NDArray[np.int64],
    costs: npt.NDArray[np.float64],
    blocked_costs: npt.NDArray[np.float64],
    conditioned: npt.NDArray[np.int64],
    stop_pos: npt.NDArray[np.int64],
) -> tuple[
    npt.NDArray[np.uint8],
    npt.NDArray[np.int64],
    npt.NDArray[np.int64],
    npt.NDArray[np.float64],
    npt.NDArray[np.float64],
]: ...
def all_pairs(
    dense: npt.NDArray[np.float64],
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.int64], int]: ...
