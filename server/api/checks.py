"""Bad input gets a 4xx naming what is wrong, never a 5xx, and is never echoed back.

- `BodyLimit` counts a body's bytes as they arrive (with or without Content-Length) and
  answers 413 once it is over the limit, without reading the rest.
- `CheckedRoute` refuses query parameters the route does not take, and walks a JSON body
  before the route runs (after refusing a NUL or a byte that is not UTF-8 in the query
  string): a body nested deeper than `MAX_DEPTH`, a number that is not finite (NaN,
  Infinity, 1e999), a NUL or a lone UTF-16 surrogate in any string or key gets a 422 naming
  its place. Databases cannot store them (PostgreSQL refuses NUL and lone surrogates; JSON
  has no NaN), so without this SQLite and PostgreSQL answered differently, or 500.
- `validation_failed` answers 422 with each error's place, message and type: the input
  that failed is not echoed (it may be huge, or not encodable as JSON at all).
- `conflict` turns a uniqueness race lost at the database into 409.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Coroutine
from typing import Any
from urllib.parse import unquote_to_bytes

from fastapi import HTTPException, Request, Response
from fastapi.dependencies.models import Dependant
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.routing import APIRoute
from sqlalchemy.exc import IntegrityError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import compile_path
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.errors import Conflict, Forbidden, NotFound

__all__ = [
    "ERROR_RESPONSES",
    "BodyLimit",
    "CheckedRoute",
    "conflict",
    "method_not_allowed",
    "refused",
    "validation_failed",
]

MAX_ERRORS = 20
MAX_DEPTH = 64
"""The deepest a JSON body may nest: no document of this API needs a tenth of it, and one a
thousand deep once took Python's parser past its recursion limit (a 500)."""


_PROBLEM = {
    "application/json": {
        "schema": {
            "title": "Problem",
            "type": "object",
            "properties": {"detail": {"type": "string", "title": "Detail"}},
            "required": ["detail"],
        }
    }
}
# Given as content, not as a model: a route answering text/csv still refuses in JSON.
ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    code: {"description": description, "content": _PROBLEM}
    for code, description in (
        (400, "the request is malformed"),
        (401, "no token, or an unknown, expired or revoked one"),
        (403, "the token's role may not do this"),
        (404, "what the path names does not exist"),
        (409, "it conflicts with what is stored (a name taken)"),
        (413, "the body is over VOYAGEUR_MAX_REQUEST_BYTES"),
    )
}
"""The refusals every route may answer with, for the OpenAPI schema."""


class BodyLimit:
    """Refuse bodies over `max_bytes` with 413: by Content-Length before reading, and by
    counting while reading when there is none (chunked uploads)."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    def _why(self, size: str) -> str:
        return (
            f"request body of {size} is over the limit of {self.max_bytes} bytes "
            "(VOYAGEUR_MAX_REQUEST_BYTES)"
        )

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for name, value in scope["headers"]:
            if name == b"content-length" and value.isdigit() and int(value) > self.max_bytes:
                refusal = JSONResponse({"detail": self._why(f"{value.decode()} bytes")}, 413)
                await refusal(scope, receive, send)
                return
        seen = 0

        async def counted() -> Message:
            # Raised where the route reads its body: FastAPI passes HTTPExceptions through
            # as responses, and the rest of the body is never read.
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.max_bytes:
                    raise HTTPException(413, self._why(f"more than {seen} bytes"))
            return message

        await self.app(scope, counted, send)


def _bad_value(value: Any) -> str | None:
    if isinstance(value, float) and not math.isfinite(value):
        return "must be a finite number (not NaN, Infinity or beyond 1.8e308)"
    if isinstance(value, str):
        if "\x00" in value:
            return "must not contain a NUL character (\\u0000)"
        try:
            value.encode("utf-8")
        except UnicodeEncodeError:
            return "must not contain a lone UTF-16 surrogate (such as \\ud800): not valid text"
    return None


def _find_bad(value: Any, where: tuple[str | int, ...]) -> tuple[tuple[str | int, ...], str] | None:
    """The first place in a JSON document whose value no database can store, or that nests
    deeper than `MAX_DEPTH`, and why."""
    stack = [(value, where)]
    while stack:
        item, at = stack.pop()
        if len(at) > MAX_DEPTH + len(where):
            return at[: len(where) + 3], f"nests deeper than {MAX_DEPTH} levels"
        if isinstance(item, dict):
            for key, child in reversed(item.items()):
                if (why := _bad_value(key)) is not None:
                    return (*at, key), f"a key {why}"
                stack.append((child, (*at, key)))
        elif isinstance(item, list):
            stack.extend((child, (*at, i)) for i, child in reversed(list(enumerate(item))))
        elif (why := _bad_value(item)) is not None:
            return at, why
    return None


def _bad_query(raw: bytes) -> str | None:
    """Why a raw query string cannot be taken: a NUL, or bytes that are not UTF-8 (a lone
    surrogate is not: PostgreSQL refuses both, so SQLite must too)."""
    for part in raw.split(b"&"):
        decoded = unquote_to_bytes(part.replace(b"+", b" "))
        if b"\x00" in decoded:
            return "must not contain a NUL character (%00)"
        try:
            decoded.decode("utf-8")
        except UnicodeDecodeError:
            return "must be UTF-8 text (no lone UTF-16 surrogate such as %ED%A0%80)"
    return None


def _query_names(dependant: Dependant) -> set[str]:
    """The query parameters a route reads, its dependencies' included."""
    names = {p.alias for p in dependant.query_params}
    for sub in dependant.dependencies:
        names |= _query_names(sub)
    return names


class CheckedRoute(APIRoute):
    """A route whose JSON body is checked for values no database stores (see the module)."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()
        known = _query_names(self.dependant)

        async def checked(request: Request) -> Response:
            raw_query: bytes = request.scope.get("query_string", b"")
            if raw_query and (why := _bad_query(raw_query)) is not None:
                raise RequestValidationError(
                    [{"loc": ("query",), "msg": f"the query string {why}", "type": "value_error"}]
                )
            unknown = sorted(set(request.query_params) - known)
            if unknown:  # a typo (?after_sq=) would otherwise be ignored without a word
                takes = ", ".join(sorted(known)) or "no query parameters"
                raise RequestValidationError(
                    [
                        {
                            "loc": ("query", name),
                            "msg": f"unknown query parameter; this route takes {takes}",
                            "type": "extra_forbidden",
                        }
                        for name in unknown[:MAX_ERRORS]
                    ]
                )
            if request.method in {"POST", "PUT", "PATCH"} and "json" in request.headers.get(
                "content-type", ""
            ):
                try:
                    body = await request.json()  # cached: the route reads the same document
                except ValueError:
                    body = None  # FastAPI answers malformed JSON with its own 422
                except RecursionError:
                    raise RequestValidationError(
                        [
                            {
                                "loc": ("body",),
                                "msg": f"the JSON body nests deeper than {MAX_DEPTH} levels",
                                "type": "value_error",
                            }
                        ]
                    ) from None
                bad = _find_bad(body, ("body",))
                if bad is not None:
                    where, why = bad
                    raise RequestValidationError(
                        [{"loc": where, "msg": f"Value error, {why}", "type": "value_error"}]
                    )
            return await handler(request)

        return checked


def _safe(part: Any) -> str | int:
    if isinstance(part, int):
        return part
    text = str(part)
    return text.encode("utf-8", "backslashreplace").decode("utf-8")[:200]


async def validation_failed(request: Request, exc: Exception) -> JSONResponse:
    """422 in FastAPI's shape (loc, msg, type) without the input that failed."""
    assert isinstance(exc, RequestValidationError)
    errors = list(exc.errors())
    detail = [
        {
            "loc": [_safe(p) for p in error.get("loc", ())],
            "msg": _safe(error.get("msg", "")),
            "type": _safe(error.get("type", "value_error")),
        }
        for error in errors[:MAX_ERRORS]
    ]
    if len(errors) > MAX_ERRORS:
        detail.append(
            {"loc": ["body"], "msg": f"and {len(errors) - MAX_ERRORS} more", "type": "more"}
        )
    return JSONResponse(status_code=422, content={"detail": detail})


async def conflict(request: Request, exc: Exception) -> JSONResponse:
    """A write that lost a race at the database (a name taken a moment ago): 409."""
    assert isinstance(exc, IntegrityError)
    return JSONResponse(
        status_code=409,
        content={
            "detail": "this conflicts with something stored at the same moment (a name "
            "already taken, or a row just deleted); check and try again"
        },
    )


async def refused(request: Request, exc: Exception) -> JSONResponse:
    """A service's `NotFound` (404), `Forbidden` (403) or `Conflict` (409), in FastAPI's
    shape."""
    status = 404 if isinstance(exc, NotFound) else 403 if isinstance(exc, Forbidden) else 409
    assert isinstance(exc, NotFound | Forbidden | Conflict)
    return JSONResponse(status_code=status, content={"detail": str(exc)})


def _path_methods(app: Any) -> list[tuple[Any, set[str]]]:
    """(path regex, methods) for every path of the app's OpenAPI schema, compiled once."""
    table: list[tuple[Any, set[str]]] | None = getattr(app.state, "path_methods", None)
    if table is None:
        table = []
        for template, operations in app.openapi().get("paths", {}).items():
            methods = {m.upper() for m in operations}
            if "GET" in methods:
                methods.add("HEAD")
            table.append((compile_path(template)[0], methods))
        app.state.path_methods = table
    return table


async def method_not_allowed(request: Request, exc: Exception) -> Response:
    """405 with every method the path has (Starlette names only those of the first route
    that matched the path); other HTTP errors as FastAPI answers them."""
    assert isinstance(exc, StarletteHTTPException)
    if exc.status_code != 405:
        return await http_exception_handler(request, exc)
    methods: set[str] = set()
    for pattern, allowed_here in _path_methods(request.app):
        if pattern.match(request.url.path):
            methods |= allowed_here
    if not methods and exc.headers:
        methods = {m.strip() for m in exc.headers.get("Allow", "").split(",") if m.strip()}
    allowed = ", ".join(sorted(methods))
    return JSONResponse(
        {"detail": f"{request.method} is not allowed here; use {allowed}"},
        status_code=405,
        headers={"Allow": allowed},
    )
