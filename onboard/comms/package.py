"""The execution package: downloaded once over the link, verified, cached; then no link needed.

A package (`shared.messages.ExecutionPackage`) holds the policy, its instance, each edge's
waterway, the local frame and the executor's parameters. It is accepted only when its policy
hashes to the SHA-256 the server announced for the execution; the cache is validated again
each time it is read, so a corrupted file never runs.
"""

from __future__ import annotations

import os
from pathlib import Path

import httpx

from shared.errors import PolicyError
from shared.messages import ExecutionPackage

__all__ = ["fetch_package", "load_package"]


def fetch_package(
    server: str,
    token: str,
    execution_id: int,
    out: str | Path,
    *,
    client: httpx.Client | None = None,
) -> ExecutionPackage:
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
    package = ExecutionPackage.parse(got.content, server)
    expected = announced.json()["policy_sha256"]
    if package.policy_sha256 != expected:
        raise PolicyError(
            f"{server}: the package's policy hashes to {package.policy_sha256[:16]}…, the "
            f"server announced {expected[:16]}…; refusing it (fetch the package again)"
        )
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_bytes(got.content)
    os.replace(tmp, out)
    return package


def load_package(path: str | Path) -> ExecutionPackage:
    """A cached package, validated and checked against the hash it was announced with."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise PolicyError(
            f"{path}: no package here; fetch it with `voyageur onboard fetch`"
        ) from None
    return ExecutionPackage.parse(data, str(path))
