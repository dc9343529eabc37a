"""The web map's files, what it needs to know of the server, and who the caller is."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any
from urllib.parse import urlsplit

from fastapi import APIRouter, FastAPI, Query, Request
from fastapi.responses import HTMLResponse, PlainTextResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel

from server.api.checks import ERROR_RESPONSES, CheckedRoute
from server.api.deps import Credentials, authorize, bbox_query
from server.basemap import lakes_in
from server.settings import Settings

__all__ = ["content_security_policy", "mount_web", "router"]

router = APIRouter(route_class=CheckedRoute, responses=ERROR_RESPONSES)

VENDOR = {
    "leaflet": "leaflet/dist",
    "leaflet-polylinedecorator": "leaflet-polylinedecorator/dist",
    "chart.js": "chart.js/dist",
}


class ConfigOut(BaseModel):
    public_read: bool
    tile_url: str | None
    tile_attribution: str


class MeOut(BaseModel):
    role: str
    boat: str | None = None


@router.get("/v1/config", response_model=ConfigOut)
def get_config(request: Request) -> ConfigOut:
    """What the web map needs before it has a token."""
    settings: Settings = request.app.state.settings
    return ConfigOut(
        public_read=settings.public_read,
        tile_url=settings.tile_url,
        tile_attribution=settings.tile_attribution,
    )


@router.get("/v1/basemap/lakes")
def get_basemap_lakes(
    bbox: Annotated[str, Query(description="west,south,east,north in degrees: the view")],
) -> dict[str, Any]:
    """Bundled lake outlines (Natural Earth, public domain) that meet the view: the map's
    offline base. Public reference data, so no token is needed."""
    view = bbox_query(bbox)
    assert view is not None
    return lakes_in(view)


@router.get("/v1/me", response_model=MeOut)
async def get_me(request: Request, credentials: Credentials) -> MeOut:
    """The caller's role ("anonymous" on a public-read server without a token)."""
    found = await authorize(request, credentials, "viewer", allow_roles=("boat",))
    return MeOut(role="anonymous") if found is None else MeOut(role=found[0], boat=found[1])


def content_security_policy(tile_url: str | None) -> str:
    """Defence in depth for the map: scripts from this server only, no inline handlers, no
    plugins, no framing; images from here (overlays come as blob: URLs) and the tile server."""
    images = ["'self'", "data:", "blob:"]
    if tile_url:
        parts = urlsplit(tile_url)
        # Leaflet's {s} sub-domains (a., b., c.) become a wildcard.
        host = parts.netloc.replace("{s}", "*")
        images.append(f"{parts.scheme}://{host}")
    return "; ".join(
        [
            "default-src 'self'",
            "script-src 'self'",
            # Leaflet positions every marker and tile with inline styles.
            "style-src 'self' 'unsafe-inline'",
            "img-src " + " ".join(images),
            "connect-src 'self'",
            "object-src 'none'",
            "base-uri 'none'",
            "form-action 'self'",
            "frame-ancestors 'none'",
        ]
    )


def mount_web(app: FastAPI, web_dir: Path) -> None:
    """Serve the map at /map/ from `web_dir`, its npm packages at /map/vendor/."""
    modules = web_dir / "node_modules"
    missing = [name for name, sub in VENDOR.items() if not (modules / sub).is_dir()]

    @app.get("/", include_in_schema=False)
    def root() -> Response:
        return RedirectResponse("/map/")

    if missing or not (web_dir / "index.html").exists():
        why = (
            f"the web map is not installed in {web_dir} (missing: "
            f"{', '.join(missing) or 'index.html'}); run `make install` (npm ci in web/)"
        )

        @app.get("/map/{rest:path}", include_in_schema=False)
        def not_installed(rest: str) -> Response:
            return PlainTextResponse(why, status_code=503)

        return
    for name, sub in VENDOR.items():
        app.mount(f"/map/vendor/{name}", StaticFiles(directory=modules / sub), name=name)
    app.mount("/map/src", StaticFiles(directory=web_dir / "src"), name="web-src")
    index = (web_dir / "index.html").read_text(encoding="utf-8")
    settings: Settings = app.state.settings
    headers = {
        "Cache-Control": "no-cache",
        "Content-Security-Policy": content_security_policy(settings.tile_url),
        "X-Content-Type-Options": "nosniff",
        # The page's address may carry a token (`voyageur demo` prints one): never pass it on.
        "Referrer-Policy": "no-referrer",
    }

    @app.get("/map/", include_in_schema=False, response_class=HTMLResponse)
    def page() -> HTMLResponse:
        return HTMLResponse(index, headers=headers)
