"""Errors of the server's pipeline; each names the input and the fix."""

from __future__ import annotations

from shared.errors import VoyageurError

__all__ = ["Conflict", "Forbidden", "GraphError", "ImageryError", "NotFound", "RasterError"]


class ImageryError(VoyageurError, ValueError):
    """A scene search or read failed in a way the user can fix (area, dates, catalogue)."""


class RasterError(VoyageurError, ValueError):
    """A raster is unusable as given: missing band, mismatched grid, no valid pixels."""


class GraphError(VoyageurError, ValueError):
    """A lake graph cannot be built as asked (a point on land, no water, ...)."""


class NotFound(VoyageurError, LookupError):
    """A stored thing asked for by id does not exist (the API answers 404)."""


class Forbidden(VoyageurError, PermissionError):
    """The caller may not do this to that thing (the API answers 403)."""


class Conflict(VoyageurError):
    """The request conflicts with what is stored: a name taken, a row still in use (409)."""
