"""Run a study's lakes as tasks: local processes by default, a Dask cluster when given one.
Each finished lake is handed to `on_lake` at once (the caller records it), so a study that is
interrupted keeps every lake it finished and resumes with the others."""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import traceback
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from server.lake_studies.lake import study_lake
from server.lake_studies.outlines import Lake
from server.lake_studies.spec import LakeStudySpec
from server.lifetime import die_with_parent

__all__ = ["guarded_lake", "run_lakes"]

log = logging.getLogger(__name__)

OnLake = Callable[[dict[str, Any]], None]


def guarded_lake(lake: Lake, spec: LakeStudySpec, folder: Path) -> dict[str, Any]:
    """`study_lake`, with a defect in the pipeline recorded as the lake's failure (with its
    traceback) instead of ending the study."""
    try:
        return study_lake(lake, spec, folder)
    except Exception as exc:
        log.exception("lake %s (%s)", lake.index, lake.name)
        return {
            "index": lake.index,
            "name": lake.name,
            "outline": lake.geojson,
            "bbox": list(lake.outline.bounds),
            "status": "failed",
            "reason": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(limit=6),
            "sets": [],
        }


def run_lakes(
    lakes: list[Lake],
    spec: LakeStudySpec,
    folder: Path,
    on_lake: OnLake,
    *,
    processes: int = 2,
    scheduler: Any = None,
) -> None:
    """Study every lake; `scheduler` is a Dask `Client` or a scheduler address (tcp://...),
    else `processes` local processes (1: in this process)."""
    if not lakes:
        return
    if scheduler is not None:
        for result in _on_dask(lakes, spec, folder, scheduler):
            on_lake(result)
    elif processes <= 1:
        for lake in lakes:
            on_lake(guarded_lake(lake, spec, folder))
    else:
        for result in _in_processes(lakes, spec, folder, processes):
            on_lake(result)


def _in_processes(
    lakes: list[Lake], spec: LakeStudySpec, folder: Path, processes: int
) -> Iterator[dict[str, Any]]:
    # Workers die with this process, so a cancelled or killed study leaves none behind. At
    # most `processes` lakes are in flight: a lake's result is recorded as soon as it ends.
    with ProcessPoolExecutor(
        processes,
        mp_context=mp.get_context("spawn"),
        initializer=die_with_parent,
        initargs=(os.getpid(),),
    ) as pool:
        waiting = iter(lakes)
        running: set[Future[dict[str, Any]]] = set()
        while True:
            while len(running) < processes and (lake := next(waiting, None)) is not None:
                running.add(pool.submit(guarded_lake, lake, spec, folder))
            if not running:
                return
            finished, running = wait(running, return_when=FIRST_COMPLETED)
            for future in finished:
                yield future.result()


def _on_dask(
    lakes: list[Lake], spec: LakeStudySpec, folder: Path, scheduler: Any
) -> Iterator[dict[str, Any]]:
    from distributed import Client, as_completed

    own = not isinstance(scheduler, Client)
    client = Client(scheduler, timeout=10) if own else scheduler  # type: ignore[no-untyped-call]
    try:
        futures = [client.submit(guarded_lake, lake, spec, folder, pure=False) for lake in lakes]
        for future in as_completed(futures):  # type: ignore[no-untyped-call]
            result: dict[str, Any] = future.result()
            future.release()
            yield result
    finally:
        if own:
            client.close()
