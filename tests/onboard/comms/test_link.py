"""The boat's link over real Zenoh sessions: a signed command is applied once and only while
fresh; a signed command played back later is refused and counted."""

from __future__ import annotations

import datetime as dt

import zenoh

from onboard.comms.link import BoatLink, LinkOptions
from shared.messages import OperatorCommand, command_key
from shared.net import free_port
from shared.signing import CommandSigner
from shared.zenoh_link import zenoh_config
from tests.fixtures.waiting import wait_until


def test_a_stale_signed_command_is_refused(tmp_path):
    server = CommandSigner.load_or_create(tmp_path / "server.pem")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    options = LinkOptions(
        state_dir=tmp_path / "boat", listen=(endpoint,), command_key=server.public_key
    )
    link = BoatLink("ASV-1", 1, options, resumed=False)
    operator = zenoh.open(zenoh_config([], [endpoint]))
    try:
        now = dt.datetime.now(dt.UTC)

        def put(number: int, issued: dt.datetime) -> None:
            command = OperatorCommand(id=number, execution_id=1, command="pause", issued_at=issued)
            operator.put(command_key("ASV-1", 1), server.sign(command).model_dump_json())

        received: list[OperatorCommand] = []

        def heard() -> list[int]:
            received.extend(link.pending_commands(0.0))
            return [c.id for c in received]

        def fresh_one_lands() -> list[int]:
            put(1, dt.datetime.now(dt.UTC))  # Zenoh connects in the background: resend
            return heard()

        wait_until(fresh_one_lands, 10, "a fresh command", poll_s=0.2)
        rejected = link.rejected
        put(2, now - dt.timedelta(minutes=10))  # signed by the server, ten minutes ago
        put(3, now + dt.timedelta(minutes=10))  # from a clock far ahead
        put(4, dt.datetime.now(dt.UTC))
        wait_until(lambda: 4 in heard(), 10, "command 4")
        assert {c.id for c in received} == {1, 4}
        assert link.rejected == rejected + 2
    finally:
        operator.close()
        link.close()
