"""The command line's groups, made alike."""

from __future__ import annotations

from typing import Any

import typer

__all__ = ["command_group"]


def command_group(help: str, **kwargs: Any) -> typer.Typer:
    """A group of commands whose help reads as Markdown: its paragraphs flow at any terminal
    width, `code` is set apart, and text in square brackets stays text (Typer's default, Rich
    markup, takes it for a style and drops it)."""
    return typer.Typer(help=help, no_args_is_help=True, rich_markup_mode="markdown", **kwargs)
