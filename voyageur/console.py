"""What every command shares: its group's look, stderr for people, stdout for JSON.

Machine-readable results go to stdout as one JSON object per line; logs and progress go to
stderr, so that other tools can pipe the output. Nothing here imports more than Typer and Rich:
the command modules import it at start, and `voyageur --help` pays only for this.
"""

from __future__ import annotations

import json
import sys
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer
from rich.console import Console

from shared.errors import VoyageurError

if TYPE_CHECKING:
    from rich.progress import Progress

__all__ = [
    "command_group",
    "err",
    "example_instance_path",
    "frame_size",
    "print_json",
    "progress_bar",
    "write_json",
]

err = Console(stderr=True)


def command_group(help: str, **kwargs: Any) -> typer.Typer:
    """A group of commands whose help reads as Markdown: its paragraphs flow at any terminal
    width, `code` is set apart, and text in square brackets stays text (Typer's default, Rich
    markup, takes it for a style and drops it)."""
    return typer.Typer(
        help=help,
        no_args_is_help=True,
        rich_markup_mode="markdown",
        add_completion=False,
        **kwargs,
    )


def progress_bar(*, counted: bool = False) -> Progress:
    """A progress bar on stderr (stdout carries only results)."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
    )

    columns = [TextColumn("{task.description}"), BarColumn()]
    if counted:
        columns.append(MofNCompleteColumn())
    return Progress(*columns, TimeElapsedColumn(), console=err)


def print_json(payload: Any) -> None:
    """One result as one line of JSON on stdout."""
    sys.stdout.write(json.dumps(payload, indent=None, default=str) + "\n")
    sys.stdout.flush()


def write_json(path: Path, payload: Any) -> None:
    """Write atomically: a crash never leaves a half-written file behind."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(payload, indent=1, default=str) + "\n", encoding="utf-8")
    tmp.replace(path)


def example_instance_path() -> Path:
    """The bundled example lake instance."""
    return Path(str(resources.files("shared.planning") / "examples" / "example_lake.json"))


def frame_size(text: str, option: str) -> tuple[int, int]:
    """WIDTHxHEIGHT in pixels from the command line, checked."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise VoyageurError(f"{option} {text!r}: give WIDTHxHEIGHT, e.g. 640x480") from None
    if not (32 <= w <= 4096 and 32 <= h <= 4096):
        raise VoyageurError(f"{option} {text!r}: each side must be 32 to 4096 pixels")
    return w, h
