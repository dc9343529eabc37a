"""Types for what people and programs send in: requests, instance documents, the command line.

- `StrictInput`: a model whose numbers and booleans are strict. Pydantic's lax mode takes
  `false` for 0 and `0` for false, so `{"learn": 0}` switched learning off without a word and
  `{"cost": true}` was an edge of 1 m. Here a number field takes a JSON number (an integer
  where an integer is asked for) and a boolean field takes `true` or `false`; strings, lists
  and dates keep their ordinary parsing (a JSON array is still a tuple).
- `Longitude`, `Latitude`, `LonLat`: degrees, range-checked wherever they enter (`parse_lonlat`
  for the command line), so no coordinate reaches a projection that cannot take it.
- `NodeName`, `EdgeName`, `misnamed`: what a graph node may be called (letters, digits, `_`
  and `.`), checked where a graph enters: an instance posted or read from a file, commands,
  states. Documents stored before the rule are still read (and shown as text).
"""

from __future__ import annotations

import re
import types
from collections.abc import Iterable
from typing import Annotated, Any, Union, get_args, get_origin

from pydantic import BaseModel, Field, Strict, TypeAdapter, ValidationError

from shared.errors import VoyageurError

__all__ = [
    "EDGE_PATTERN",
    "NODE_PATTERN",
    "EdgeName",
    "Latitude",
    "LonLat",
    "Longitude",
    "NodeName",
    "StrictInput",
    "misnamed",
    "parse_lonlat",
]

NODE_PATTERN = r"^[A-Za-z0-9_.]{1,64}$"
"""A node's name: 1 to 64 letters, digits, `_` or `.`; nothing a page could render as markup.
Not `-`: it joins an edge's two ends (`"u-v"`, split at the first `-` on board)."""

EDGE_PATTERN = r"^[A-Za-z0-9_.]{1,64}-[A-Za-z0-9_.]{1,64}$"
"""An edge's name, `u-v`: two node names joined by `-`."""

NodeName = Annotated[str, Field(pattern=NODE_PATTERN)]
EdgeName = Annotated[str, Field(pattern=EDGE_PATTERN)]


def misnamed(names: Iterable[object]) -> list[str]:
    """The string names among `names` that are not node names (integers always are)."""
    return [n for n in names if isinstance(n, str) and not _NODE.match(n)]


_NODE = re.compile(NODE_PATTERN)

Longitude = Annotated[float, Strict(), Field(ge=-180, le=180, allow_inf_nan=False)]
Latitude = Annotated[float, Strict(), Field(ge=-90, le=90, allow_inf_nan=False)]
LonLat = tuple[Longitude, Latitude]
"""A point as longitude, latitude in degrees (WGS84)."""

_SCALARS = (bool, int, float)


def _is_scalar(annotation: Any) -> bool:
    """A bool, int or float, or an optional one (`float | None`)."""
    if annotation in _SCALARS:
        return True
    if get_origin(annotation) in (Union, types.UnionType):
        rest = [a for a in get_args(annotation) if a is not type(None)]
        return len(rest) == 1 and rest[0] in _SCALARS
    return False


class StrictInput(BaseModel):
    """A model whose bool, int and float fields (optional ones too) are strict."""

    @classmethod
    def __pydantic_init_subclass__(cls, **kwargs: Any) -> None:
        super().__pydantic_init_subclass__(**kwargs)
        changed = False
        for field in cls.model_fields.values():
            if _is_scalar(field.annotation) and not any(
                isinstance(m, Strict) for m in field.metadata
            ):
                field.metadata.append(Strict())
                changed = True
        if changed:
            cls.model_rebuild(force=True)


_LONLAT = TypeAdapter(LonLat)


def parse_lonlat(text: str, option: str) -> tuple[float, float]:
    """LON,LAT in degrees from the command line, checked as the API checks them."""
    try:
        lon, lat = (float(v) for v in text.split(","))
    except ValueError:
        raise VoyageurError(f"{option} {text!r}: give LON,LAT in degrees, e.g. 7.05,46.2") from None
    try:
        return _LONLAT.validate_python((lon, lat))
    except ValidationError:
        raise VoyageurError(
            f"{option} {text!r}: longitude within ±180, latitude within ±90 (finite)"
        ) from None
