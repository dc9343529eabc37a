"""The execution package: downloaded once over the link, verified, cached; then no link needed.

A package holds the policy, its instance and the lake graph. The policy is accepted only when
its canonical SHA-256 equals the one the server announced for the execution; the cache is
checked again each time it is read, so a corrupted file never runs.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import httpx

from shared.errors import PolicyError
from shared.planning.policy import document_sha256

__all__ = ["fetch_package", "load_package"]


def _check(package: dict[str, Any], announced: str, where: str) -> dict[str, Any]:
    actual = document_sha256(package["policy"])
    if actual != announced:
        raise PolicyError(
            f"{where}: the policy's sha256 is {actual[:16]}…, the server announced "
            f"{announced[:16]}…; refusing it (fetch the package again)"
        )
    return package


def fetch_package(
    server: str,
    token: str,
    execution_id: int,
    out: str | Path,
    *,
    client: httpx.Client | None = None,
) -> dict[str, Any]:
    """Download, verify and cache the package of an execution (boat token)."""
    headers = {"Authorization": f"Bearer {token}"}
    http = client or httpx.Client(base_url=server, timeout=30)
    try:
        announced = http.get(f"/v1/executions/{execution_id}", headers=headers)
        announced.raise_for_status()
        got = http.get(f"/v1/executions/{execution_id}/package", headers=headers)
        got.raise_for_status()
    except httpx.HTTPStatusError as exc:
        raise PolicyError(
            f"the server refused the package of execution {execution_id}: "
            f"{exc.response.status_code} {exc.response.text[:200]}"
        ) from None
    finally:
        if client is None:
            http.close()
    package = _check(got.json(), announced.json()["policy_sha256"], server)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(json.dumps(package), encoding="utf-8")
    os.replace(tmp, out)
    return package


def load_package(path: str | Path) -> dict[str, Any]:
    """A cached package, checked against the hash it was announced with."""
    path = Path(path)
    try:
        package: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise PolicyError(
            f"{path}: no package here; fetch it with `voyageur onboard fetch`"
        ) from None
    return _check(package, package["execution"]["policy_sha256"], str(path))
