"""Server-side ceilings on the work a request may ask for, checked and stated in OpenAPI.

Every job runs under a time limit: the one asked for, at most `VOYAGEUR_MAX_JOB_SECONDS`, and
that ceiling when none is asked for. A study's processes and its per-instance solver limit
have their own ceilings. The OpenAPI schema carries the configured values as `maximum`s, so
a client sees the server's limits before it is refused by them.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from fastapi import FastAPI

from server.api.deps import unprocessable
from server.settings import Settings

if TYPE_CHECKING:
    from server.jobs.params import SceneSearch

__all__ = ["at_most", "check_source", "state_limits_in_openapi"]


def _setting(settings: Settings, name: str) -> tuple[float, str]:
    return float(getattr(settings, name)), f"VOYAGEUR_{name.upper()}"


def at_most(value: float | None, settings: Settings, ceiling: str, field: str) -> None:
    """422 naming `field` when `value` is over the setting `ceiling`."""
    limit, variable = _setting(settings, ceiling)
    if value is not None and value > limit:
        raise unprocessable(
            field, f"{value:g} is over this server's ceiling of {limit:g} ({variable})"
        )


# (schema, property) -> the setting that bounds it.
CEILINGS = {
    ("PlanJobIn", "time_limit_s"): "max_job_seconds",
    ("MissionPlanIn", "time_limit_s"): "max_job_seconds",
    ("ComparisonJobIn", "time_limit_s"): "max_job_seconds",
    ("SolverParameters", "time_limit_s"): "max_job_seconds",
    ("StudyIn", "time_limit_s"): "max_instance_seconds",
    ("StudyIn", "processes"): "max_job_processes",
    ("LakeStudyIn", "time_limit_s"): "max_instance_seconds",
    ("LakeStudyIn", "processes"): "max_job_processes",
}


def _bound(spec: dict[str, Any], limit: float, variable: str) -> None:
    numeric = [s for s in spec.get("anyOf", [spec]) if s.get("type") in {"number", "integer"}]
    for branch in numeric:
        branch["maximum"] = int(limit) if branch["type"] == "integer" else limit
    said = spec.get("description", "")
    spec["description"] = f"{said} (at most {limit:g}: {variable})".strip()


def state_limits_in_openapi(app: FastAPI, settings: Settings) -> None:
    """Make the app's OpenAPI schema carry the configured ceilings as maximums."""
    plain = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = plain()
            components = schema.get("components", {}).get("schemas", {})
            for (model, prop), ceiling in CEILINGS.items():
                for name, component in components.items():
                    if name == model or name.startswith(f"{model}-"):
                        spec = component.get("properties", {}).get(prop)
                        if spec is not None:
                            _bound(spec, *_setting(settings, ceiling))
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]


def check_source(body: SceneSearch, settings: Settings) -> None:
    """Where a request's scenes come from must be an admin's choice: a STAC API from the
    allow-list (`VOYAGEUR_STAC_URLS`), or a static catalogue under an allowed root."""
    if body.stac_url is not None:
        allowed = [u.rstrip("/") for u in settings.stac_urls]
        if body.stac_url.rstrip("/") not in allowed:
            raise unprocessable(
                "stac_url",
                "this server searches only "
                + (", ".join(allowed) or "no STAC API")
                + "; an admin adds others to VOYAGEUR_STAC_URLS",
            )
    if body.catalog is None:
        return
    where = Path(body.catalog).expanduser().resolve()
    roots = settings.allowed_catalog_roots
    if not any(where.is_relative_to(r.resolve()) for r in roots):
        raise unprocessable(
            "catalog", "catalogues must lie under " + ", ".join(str(r) for r in roots)
        )
