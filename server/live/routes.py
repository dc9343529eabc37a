"""Boats, executions and their live state: REST in from the boat, WebSocket out to maps.

A boat posts states with increasing `seq`; a state already stored (a resend after a Wi-Fi
drop) is ignored, so posting is idempotent. A map client connects to the WebSocket with the
last `seq` it has; it is sent the history after it, then every new state. The stream is woken
by posts in this process and polls the database as well, so it also carries states that
reached another server process.
"""

import asyncio
import contextlib
import time
from typing import Annotated, Any

from fastapi import (
    APIRouter,
    HTTPException,
    Query,
    Request,
    Response,
    WebSocket,
    WebSocketDisconnect,
)
from fastapi.concurrency import run_in_threadpool
from sqlalchemy.orm import Session

from server.api.admission import DatabaseGate
from server.api.checks import ERROR_RESPONSES, CheckedRoute
from server.api.deps import (
    MAX_ID,
    Admin,
    Credentials,
    Operator,
    RowId,
    SessionDep,
    Viewer,
    authorize,
    unprocessable,
)
from server.branches import branch_routes, branches_geojson
from server.db.engine import session_scope
from server.db.models import (
    Execution,
    ExecutionCommand,
    Policy,
)
from server.errors import NotFound
from server.live import service
from server.live.hub import LiveHub, State
from server.live.schemas import (
    BoatIn,
    BoatOut,
    CommandIn,
    ExecutionIn,
    ExecutionOut,
    LiveAuth,
    ReplanOut,
    StatesIn,
)
from server.live.service import json_array, read_states, store_states
from shared.messages import (
    EdgePath,
    ExecutionPackage,
    OperatorCommand,
    PackageExecution,
)
from shared.planning.instance import Instance as PcctpInstance
from shared.planning.policy import Policy as PcctpPolicy
from shared.planning.policy import policy_sha256
from shared.signing import CommandSigner

__all__ = ["router"]

router = APIRouter(prefix="/v1", route_class=CheckedRoute, responses=ERROR_RESPONSES)
POLL_S = 1.0
AUTH_TIMEOUT_S = 5.0


@router.post("/boats", status_code=201, response_model=BoatOut)
def create_boat(body: BoatIn, session: SessionDep, _: Admin) -> BoatOut:
    boat = service.add_boat(session, body.name)
    return BoatOut(id=boat.id, name=boat.name)


def _execution_out(
    session: Session, execution: Execution, digests: dict[int, str] | None = None
) -> ExecutionOut:
    """The execution as the API shows it; `digests` remembers each policy's hash across a
    list (twenty executions of one policy hash it once)."""
    digests = {} if digests is None else digests
    digest = digests.get(execution.policy_id)
    if digest is None:
        policy = PcctpPolicy.model_validate(service.policy_document(session, execution))
        digest = digests[execution.policy_id] = policy_sha256(policy)
    last = service.last_state(session, execution.id)
    return ExecutionOut(
        id=execution.id,
        boat=service.boat_name(session, execution),
        policy_id=execution.policy_id,
        policy_sha256=digest,
        status=execution.status,
        started_at=execution.started_at,
        last_seq=last["seq"] if last else None,
        mode=last.get("mode") if last else None,
    )


@router.post("/executions", status_code=201, response_model=ExecutionOut)
def create_execution(body: ExecutionIn, session: SessionDep, _: Operator) -> ExecutionOut:
    boat = service.boat_named(session, body.boat)
    if boat is None:
        raise unprocessable("boat", f"boat {body.boat!r} does not exist; register it first")
    if session.get(Policy, body.policy_id) is None:
        raise unprocessable("policy_id", f"policy {body.policy_id} does not exist")
    return _execution_out(session, service.add_execution(session, boat, body.policy_id))


@router.get("/executions", response_model=list[ExecutionOut])
def list_executions(
    session: SessionDep,
    _: Viewer,
    policy_id: Annotated[int | None, Query(ge=1, le=2**63 - 1)] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
) -> list[ExecutionOut]:
    """Executions, newest first; `policy_id` keeps those of one policy."""
    digests: dict[int, str] = {}
    rows = service.executions(session, policy_id, limit)
    return [_execution_out(session, e, digests) for e in rows]


def _readable_execution(
    session: Session, execution_id: int, found: tuple[str, str | None] | None
) -> Execution:
    """The execution, if the caller may read it: anyone with read access, or its own boat."""
    boat_of_token = found[1] if found is not None and found[0] == "boat" else None
    return service.readable_execution(session, execution_id, boat_of_token)


@router.get("/executions/{execution_id}", response_model=ExecutionOut)
async def get_execution(
    execution_id: RowId, request: Request, credentials: Credentials
) -> ExecutionOut:
    found = await authorize(request, credentials, "viewer", allow_roles=("boat",))

    def load() -> ExecutionOut:
        with session_scope(request.app.state.sessions) as session:
            return _execution_out(session, _readable_execution(session, execution_id, found))

    return await run_in_threadpool(load)


@router.get("/executions/{execution_id}/package", response_model=ExecutionPackage)
async def get_package(
    execution_id: RowId, request: Request, credentials: Credentials
) -> ExecutionPackage:
    """Everything the boat needs to sail with no link: the policy, its instance, each edge's
    waterway, the local frame and the executor's parameters (`ExecutionPackage`)."""
    found = await authorize(request, credentials, "viewer", allow_roles=("boat",))

    def load() -> ExecutionPackage:
        with session_scope(request.app.state.sessions) as session:
            execution = _readable_execution(session, execution_id, found)
            policy, instance, graph = service.package_documents(session, execution)
            out = _execution_out(session, execution)
            return ExecutionPackage.build(
                PackageExecution.model_validate(out.model_dump()),
                PcctpPolicy.model_validate(policy),
                PcctpInstance.model_validate(instance),
                paths=EdgePath.from_graph_geojson(graph),
            )

    return await run_in_threadpool(load)


@router.get("/executions/{execution_id}/replans", response_model=list[ReplanOut])
def get_replans(execution_id: RowId, session: SessionDep, _: Viewer) -> list[ReplanOut]:
    """The policies the boat solved on board, oldest first, each with its branches mapped on
    the execution's lake (what the live page draws once the boat follows one)."""
    execution = session.get(Execution, execution_id)
    if execution is None:
        raise NotFound(f"execution {execution_id} does not exist")
    _policy, instance, graph = service.package_documents(session, execution)
    lake = PcctpInstance.model_validate(instance)
    out = []
    for row in service.replans(session, execution_id):
        try:
            routes = branch_routes(lake, PcctpPolicy.model_validate(row.document), graph)
            mapped: dict[str, Any] | None = branches_geojson(routes)
        except (ValueError, KeyError):  # no lon, lat: nothing to map
            mapped = None
        out.append(
            ReplanOut(
                number=row.number,
                reason=row.reason,
                node=row.node,
                status=row.status,
                expected_cost_m=row.expected_cost_m,
                policy_sha256=row.policy_sha256,
                dropped_targets=row.dropped_targets,
                received_at=row.received_at,
                policy=row.document,
                branches=mapped,
            )
        )
    return out


@router.post("/executions/{execution_id}/states")
async def post_states(
    execution_id: RowId, body: StatesIn, request: Request, credentials: Credentials
) -> dict[str, int]:
    """States from the boat (its boat token) or an operator; resends are ignored."""
    found = await authorize(request, credentials, "boat", allow_roles=("operator", "admin"))
    boat = found[1] if found is not None and found[0] == "boat" else None
    result = await run_in_threadpool(
        store_states, request.app.state.sessions, execution_id, boat, body.states
    )
    if result["stored"]:
        request.app.state.live.publish(execution_id)
    return result


HISTORY_PAGE = 1000
MAX_SEQ = 2**62


def _states_after(request: Any, execution_id: int, after_seq: int) -> list[State]:
    with session_scope(request.app.state.sessions) as session:
        return read_states(session, execution_id, after_seq, HISTORY_PAGE)


@router.get(
    "/executions/{execution_id}/states",
    response_model=list[dict[str, Any]],
    response_class=Response,
    responses={200: {"content": {"application/json": {}}}},
)
async def get_states(
    execution_id: RowId,
    request: Request,
    credentials: Credentials,
    after_seq: Annotated[int, Query(ge=-1, le=MAX_SEQ)] = -1,
    limit: Annotated[int, Query(ge=1, le=HISTORY_PAGE)] = HISTORY_PAGE,
) -> Response:
    """The history after `after_seq`, oldest first, at most `limit` (a page: ask again after
    the last seq for the next): what a client missed while away."""
    await authorize(request, credentials, "viewer")

    def load() -> list[State]:
        with session_scope(request.app.state.sessions) as session:
            if not service.execution_exists(session, execution_id):
                raise NotFound(f"execution {execution_id} does not exist")
            return read_states(session, execution_id, after_seq, limit)

    rows = await run_in_threadpool(load)
    return Response(json_array([text for _seq, text in rows]), media_type="application/json")


async def _socket_token(websocket: WebSocket) -> str | None:
    """The stream's token: the Authorization header (scripts) or the first message (browsers,
    which cannot set headers on a WebSocket). Never the URL, which access logs keep."""
    header = websocket.headers.get("authorization", "")
    if header.lower().startswith("bearer "):
        return header[7:].strip()
    if "token" in websocket.query_params:
        raise HTTPException(
            401, 'send the token as the first message ({"token": ...}), not in the URL'
        )
    try:
        async with asyncio.timeout(AUTH_TIMEOUT_S):
            first = await websocket.receive_text()
    except TimeoutError:
        raise HTTPException(
            401, f'no {{"token": ...}} message within {AUTH_TIMEOUT_S:.0f} s'
        ) from None
    try:
        return LiveAuth.model_validate_json(first).token
    except ValueError:
        raise HTTPException(401, 'the first message must be {"token": "..."}') from None


async def _until_disconnect(websocket: WebSocket) -> None:
    """Read (and drop) what the client sends until it leaves, so a quiet stream notices."""
    with contextlib.suppress(WebSocketDisconnect, RuntimeError):
        while (await websocket.receive())["type"] != "websocket.disconnect":
            pass


def _stream_start(text: str) -> int:
    """The stream's `after_seq`: an integer within the seq column, or a 422 saying so."""
    try:
        after_seq = int(text)
    except ValueError:
        after_seq = None
    if after_seq is None or not -1 <= after_seq <= MAX_SEQ:
        raise HTTPException(422, f"after_seq must be an integer from -1 to 2^62, not {text[:40]!r}")
    return after_seq


@router.websocket("/executions/{execution_id}/live")
async def live_states(websocket: WebSocket, execution_id: str, after_seq: str = "-1") -> None:
    """History after `after_seq`, then every new state, as JSON messages.

    The socket is accepted first, so refusals reach the client as close codes: 4401 (no,
    unknown, expired or revoked token; also when a token is revoked mid-stream), 4403 (the
    role may not read), 4404 (no such execution), 4422 (an `after_seq` or execution id that is
    not an integer in range); uvicorn's 1012 when the server shuts down.
    """
    await websocket.accept()
    token: str | None = None
    try:
        start = _stream_start(after_seq)
        if not execution_id.isdigit() or not 1 <= int(execution_id) <= MAX_ID:
            raise HTTPException(422, f"no execution is numbered {execution_id[:40]!r}")
        execution = int(execution_id)
        token = await _socket_token(websocket)
        await authorize(websocket, None, "viewer", token_text=token)  # type: ignore[arg-type]

        def exists() -> bool:
            with session_scope(websocket.app.state.sessions) as session:
                return service.execution_exists(session, execution)

        if not await websocket.app.state.stream_gate.run(exists):
            raise HTTPException(404, f"execution {execution} does not exist")
    except HTTPException as exc:
        code = {401: 4401, 403: 4403, 404: 4404, 422: 4422}.get(exc.status_code, 4400)
        with contextlib.suppress(WebSocketDisconnect, RuntimeError):
            await websocket.close(code=code, reason=str(exc.detail)[:120])
        return
    except WebSocketDisconnect:
        return
    await _stream(websocket, execution, start, token)


async def _stream(
    websocket: WebSocket, execution_id: int, after_seq: int, token: str | None
) -> None:
    hub: LiveHub = websocket.app.state.live
    gate: DatabaseGate = websocket.app.state.stream_gate
    event = hub.subscribe(execution_id)
    gone = asyncio.create_task(_until_disconnect(websocket))

    async def read_after(seq: int) -> list[State]:
        return await gate.run(_states_after, websocket, execution_id, seq)

    last = after_seq
    checked = time.monotonic()
    try:
        while not gone.done():
            event.clear()  # before reading: a state stored during the read wakes the next wait
            shared = await hub.newer(execution_id, last, read_after)
            # Behind the shared feed: this watcher pages the history itself.
            fresh = shared if shared is not None else await read_after(last)
            for seq, text in fresh:
                await websocket.send_text(text)
                last = max(last, seq)
            if len(fresh) >= HISTORY_PAGE:
                continue  # more history to come: no wait
            woken = asyncio.create_task(event.wait())
            await asyncio.wait({gone, woken}, timeout=POLL_S, return_when="FIRST_COMPLETED")
            woken.cancel()
            if token is not None and time.monotonic() - checked >= POLL_S:
                # Cached for a few seconds: a revoked or expired token ends its streams
                # within the token cache's lifetime.
                checked = time.monotonic()
                try:
                    await authorize(websocket, None, "viewer", token_text=token)  # type: ignore[arg-type]
                except HTTPException as exc:
                    await websocket.close(code=4401, reason=str(exc.detail)[:120])
                    return
    except (WebSocketDisconnect, OSError):
        pass  # the client left while we were sending
    finally:
        gone.cancel()
        hub.unsubscribe(execution_id, event)


def _command_out(row: ExecutionCommand) -> OperatorCommand:
    return OperatorCommand(
        id=row.id,
        execution_id=row.execution_id,
        command=row.command,
        edge=row.edge,
        node=row.node,
        issued_at=row.issued_at,
        issued_by=row.issued_by,
    )


@router.post("/executions/{execution_id}/commands", status_code=201, response_model=OperatorCommand)
def send_command(
    execution_id: RowId, body: CommandIn, request: Request, session: SessionDep, who: Operator
) -> OperatorCommand:
    """Pause, resume, return home, mark an edge blocked or add a target (a graph node): stored,
    and sent over Zenoh when the server has a Zenoh link; a boat without one fetches it with
    GET."""
    issued_by = who.name if who is not None else ""
    execution = session.get(Execution, execution_id)
    if execution is not None and (
        why := service.unknown_place(session, execution, body.node, body.edge)
    ):
        raise unprocessable(*why)
    row, boat = service.add_command(
        session, execution_id, body.command, body.edge, issued_by, node=body.node
    )
    signer: CommandSigner = request.app.state.signer
    command = signer.sign(_command_out(row))
    bridge = request.app.state.zenoh
    if bridge is not None and boat is not None:
        bridge.send_command(boat, command)
    return command


@router.get("/executions/{execution_id}/commands", response_model=list[OperatorCommand])
async def get_commands(
    execution_id: RowId,
    request: Request,
    credentials: Credentials,
    after_id: Annotated[int, Query(ge=0, le=2**62)] = 0,
) -> list[OperatorCommand]:
    """Commands after `after_id`, oldest first: the boat's own (boat token) or anyone's who may
    read."""
    found = await authorize(request, credentials, "viewer", allow_roles=("boat",))

    def load() -> list[OperatorCommand]:
        with session_scope(request.app.state.sessions) as session:
            _readable_execution(session, execution_id, found)
            rows = service.commands_after(session, execution_id, after_id)
            return [signer.sign(_command_out(r)) for r in rows]

    signer = request.app.state.signer
    return await run_in_threadpool(load)


@router.get("/command-key")
def get_command_key(request: Request) -> dict[str, str]:
    """The server's public key (base64 Ed25519) that boats pin to verify operator commands."""
    return {"public_key": request.app.state.signer.public_key, "algorithm": "Ed25519"}
