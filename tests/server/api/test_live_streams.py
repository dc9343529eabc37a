"""A real `voyageur server serve` (uvicorn, loopback), SQLite and PostgreSQL: live streams' refusals
reach the client as close codes, no token reaches the log, revocation ends open streams,
streams notice clients that leave, and SIGTERM closes them at once; a chunked body over
the limit is refused while it streams."""

from __future__ import annotations

import contextlib
import json
import socket
import time
from collections.abc import Iterator

import httpx
import pytest
from sqlalchemy.orm import sessionmaker
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from server.api.security import create_token
from server.db.engine import make_engine, session_scope
from tests.fixtures.databases import issue_tokens
from tests.fixtures.instances import reference_cases
from tests.fixtures.servers import Server
from tests.fixtures.waiting import wait_until


@pytest.fixture(scope="module")
def server(tmp_path_factory, database_url) -> Iterator[Server]:
    data_dir = tmp_path_factory.mktemp("live-server")
    server = Server(
        data_dir, data_dir, database_url=database_url, env={"VOYAGEUR_MAX_REQUEST_BYTES": "200000"}
    )
    server.tokens = issue_tokens(
        server.database_url, "viewer", "planner", "operator", "admin", boat="ASV-1"
    )
    server.start()
    yield server
    server.kill()


def _headers(server: Server, role: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {server.tokens[role]}"}


@pytest.fixture(scope="module")
def execution(server) -> int:
    """A solved policy under way on ASV-1, through the API."""
    case = dict(reference_cases())["sparse_2"]
    with httpx.Client(base_url=server.url, timeout=30) as c:
        made = c.post("/v1/instances", json=case, headers=_headers(server, "planner"))
        job = c.post(
            "/v1/plan-jobs",
            json={"instance_id": made.json()["id"]},
            headers=_headers(server, "planner"),
        ).json()

        def solved():
            state = c.get(f"/v1/jobs/{job['id']}", headers=_headers(server, "viewer")).json()
            return state if state["status"] == "succeeded" else None

        job = wait_until(solved, 60, "the plan job", 0.2)
        c.post("/v1/boats", json={"name": "ASV-1"}, headers=_headers(server, "admin"))
        started = c.post(
            "/v1/executions",
            json={"boat": "ASV-1", "policy_id": job["result"]["policy_id"]},
            headers=_headers(server, "operator"),
        )
        assert started.status_code == 201, started.text
        return int(started.json()["id"])


@contextlib.contextmanager
def _open(server: Server, execution: int, token: str | None) -> Iterator[ClientConnection]:
    """A map client: the token goes in the first message."""
    with connect(
        f"ws://127.0.0.1:{server.port}/v1/executions/{execution}/live", open_timeout=10
    ) as ws:
        ws.send(json.dumps({"token": token}))
        yield ws


def _refused(server: Server, execution: int, token: str | None) -> int | None:
    with _open(server, execution, token) as ws:
        return _close_code(ws)


def _close_code(ws: ClientConnection, timeout: float = 10) -> int | None:
    """The close code the server ends the stream with (reading past any states)."""
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            ws.recv(timeout=deadline - time.monotonic())
    except ConnectionClosed as closed:
        return closed.rcvd.code if closed.rcvd else None
    except TimeoutError:
        return None
    return None


def _streams(server: Server) -> int:
    return int(httpx.get(f"{server.url}/healthz").json()["live_streams"])


def _wait_streams(server: Server, count: int, timeout: float = 10) -> int:
    wait_until(lambda: _streams(server) == count, timeout, f"{count} open streams", 0.2)
    return _streams(server)


def test_refusals_reach_the_client_as_the_documented_close_codes(server, execution):
    # Before the fix the handshake was refused with HTTP 403 whatever the reason.
    assert _refused(server, execution, "vy_not-a-token") == 4401
    assert _refused(server, execution, server.tokens["boat"]) == 4403
    assert _refused(server, 10**9, server.tokens["viewer"]) == 4404
    with connect(
        f"ws://127.0.0.1:{server.port}/v1/executions/{execution}/live",
        additional_headers=_headers(server, "viewer"),
    ) as scripted:
        assert _close_code(scripted, timeout=2) is None  # a script's header is enough
    with connect(f"ws://127.0.0.1:{server.port}/v1/executions/{execution}/live") as silent:
        assert _close_code(silent) == 4401  # no token message within 5 s


@pytest.mark.parametrize("after_seq", [str(2**63 + 5), "-2", "ten"])
def test_a_stream_start_out_of_range_is_refused_with_its_own_close_code(
    server, execution, after_seq
):
    """An after_seq above 2^63 once crashed the handler (the database's integer overflowed)
    and the socket closed without a code."""
    url = f"ws://127.0.0.1:{server.port}/v1/executions/{execution}/live?after_seq={after_seq}"
    with connect(url, open_timeout=10) as ws:
        with contextlib.suppress(ConnectionClosed):  # refused before the token is read
            ws.send(json.dumps({"token": server.tokens["viewer"]}))
        with pytest.raises(ConnectionClosed) as closed:
            ws.recv(timeout=10)
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 4422
    assert "after_seq must be an integer" in closed.value.rcvd.reason
    assert "Traceback" not in server.log


def test_no_token_reaches_the_server_log(server, execution):
    secret = server.tokens["operator"]
    httpx.get(f"{server.url}/map/", params={"token": secret})  # a printed live link
    with _open(server, execution, secret) as ws:
        assert _close_code(ws, timeout=1.5) is None
    # An old client that still puts it in the URL is refused, and the URL is redacted too.
    with connect(
        f"ws://127.0.0.1:{server.port}/v1/executions/{execution}/live?token={secret}"
    ) as old:
        assert _close_code(old) == 4401
    time.sleep(0.5)
    log = server.log
    # The access log shows the path without its query string; other lines redact secrets.
    assert '"GET /map/ HTTP/1.1" 200' in log
    assert secret not in log and secret[3:20] not in log


def test_revoking_a_token_ends_its_open_streams(server, execution):
    engine = make_engine(server.database_url)
    sessions = sessionmaker(engine)
    with session_scope(sessions) as s:
        doomed = create_token(s, "laptop-7", "viewer")
    with _open(server, execution, doomed) as ws:
        assert _close_code(ws, timeout=1.5) is None  # streaming
        from server.db.models import Token, utcnow

        with session_scope(sessions) as s:
            s.query(Token).filter(Token.name == "laptop-7").update({"revoked_at": utcnow()})
        revoked = time.monotonic()
        assert _close_code(ws, timeout=15) == 4401
        # The token cache's 5 s, a poll of the stream, and room for a loaded machine.
        assert time.monotonic() - revoked < 10
    engine.dispose()


def test_quiet_streams_notice_their_clients_leaving(server, execution):
    before = _streams(server)
    with contextlib.ExitStack() as stack:
        for _ in range(5):
            stack.enter_context(_open(server, execution, server.tokens["viewer"]))
        assert _wait_streams(server, before + 5) == before + 5
    # Before the fix a stream with no new states never noticed: 5 opened, 0 closed.
    assert _wait_streams(server, before) == before


def test_sigterm_closes_open_streams_and_the_server_exits_at_once(server, execution):
    before = _streams(server)
    with contextlib.ExitStack() as stack:
        clients = [
            stack.enter_context(_open(server, execution, server.tokens["viewer"])) for _ in range(5)
        ]
        assert _wait_streams(server, before + 5) == before + 5
        took = server.terminate()
        assert all(_close_code(ws, timeout=5) in {1001, 1012} for ws in clients)
    assert took < 15, f"voyageur server serve took {took:.0f} s to stop"  # was 40 s+ before the fix
    server.start()  # the module's server, for whoever runs after


def test_a_chunked_body_over_the_limit_is_refused_while_it_streams(server):
    """No Content-Length to refuse it by: the server counts as it reads, and stops."""
    limit = 200_000
    sent = 0
    with socket.create_connection(("127.0.0.1", server.port), timeout=5) as s:
        s.sendall(
            b"POST /v1/areas HTTP/1.1\r\nHost: 127.0.0.1\r\nTransfer-Encoding: chunked\r\n"
            b"Content-Type: application/json\r\n"
            + f"Authorization: Bearer {server.tokens['planner']}\r\n\r\n".encode()
        )
        piece = b"x" * 16_384
        chunk = b"%x\r\n%s\r\n" % (len(piece), piece)
        # 10 MB; before the fix all of it was read, parsed and echoed in a 422.
        with contextlib.suppress(OSError):
            while sent < 50 * limit:
                s.sendall(chunk)
                sent += len(piece)
        answer = b""
        with contextlib.suppress(OSError):
            while b"\r\n\r\n" not in answer or not answer.endswith(b"}"):
                more = s.recv(65_536)
                if not more:
                    break
                answer += more
    status = answer.split(b"\r\n", 1)[0]
    assert b" 413 " in status, answer[:300]
    assert b"VOYAGEUR_MAX_REQUEST_BYTES" in answer and len(answer) < 2000  # no echo
