"""Only the boat's own processes speak on the boat's network: Zenoh over TLS with mutual
authentication, certificates from `voyageur onboard keys`, and the Atom's access control.
Real Zenoh sessions on loopback: the Atom's link as the hub, the Jetson, a laptop, and
outsiders with no certificate or one from another CA."""

from __future__ import annotations

import datetime as dt
import json
import stat
import time

import pytest
import zenoh

from onboard.comms.link import BoatLink, LinkOptions
from shared.errors import ConfigError
from shared.messages import ExecutionState, OperatorCommand, command_key
from shared.net import free_port
from shared.signing import CommandSigner
from shared.tls import issue_boat_keys
from shared.zenoh_link import ROLES, ZenohTls, zenoh_config
from tests.fixtures.cli import voyageur
from tests.fixtures.waiting import wait_until

THRUST = "voyageur/boat/ASV-1/thrust"
WATERLINE = "voyageur/boat/ASV-1/perception/waterline"


@pytest.fixture(scope="module")
def keys(tmp_path_factory):
    folder = tmp_path_factory.mktemp("keys")
    made = voyageur("onboard", "keys", "--out-dir", str(folder), "--boat", "ASV-1")
    assert made.returncode == 0, made.stderr
    assert "atom.key" in json.loads(made.stdout)["written"]
    other = tmp_path_factory.mktemp("other-ca")
    issue_boat_keys(other, ROLES, boat="someone else's")
    return folder, other


def test_keys_are_made_once_and_private(keys):
    folder, _ = keys
    for role in ROLES:
        assert stat.S_IMODE((folder / f"{role}.key").stat().st_mode) == 0o600
    again = voyageur("onboard", "keys", "--out-dir", str(folder))
    assert again.returncode == 0 and json.loads(again.stdout)["written"] == []


def test_a_session_with_the_keys_refuses_plain_endpoints_and_missing_files(keys, tmp_path):
    folder, _ = keys
    with pytest.raises(ConfigError, match=r"write it as tls/127\.0\.0\.1:7447"):
        zenoh_config(["tcp/127.0.0.1:7447"], [], "router", ZenohTls(folder, "atom"))
    with pytest.raises(ConfigError, match="voyageur onboard keys"):
        ZenohTls(tmp_path, "laptop")


def _session(endpoint: str, folder=None, name: str = "laptop") -> zenoh.Session:
    tls = ZenohTls(folder, name) if folder is not None else None
    return zenoh.open(zenoh_config([], [endpoint], "peer", tls))


def test_only_the_boats_own_nodes_publish_thrust_and_perception(keys, tmp_path):
    folder, other_ca = keys
    endpoint = f"tls/127.0.0.1:{free_port()}"
    server = CommandSigner.load_or_create(tmp_path / "server.pem")
    hub = BoatLink(
        "ASV-1",
        1,
        LinkOptions(
            state_dir=tmp_path / "atom",
            listen=(endpoint,),
            command_key=server.public_key,
            tls_dir=folder,
        ),
        resumed=False,
    )
    heard: list[tuple[str, bytes]] = []
    hub.session.declare_subscriber(
        "voyageur/boat/ASV-1/**", lambda s: heard.append((str(s.key_expr), s.payload.to_bytes()))
    )
    jetson = _session(endpoint, folder, "jetson")
    laptop = _session(endpoint, folder, "laptop")
    stranger = _session(endpoint, other_ca, "laptop")  # a certificate, from another CA
    plain = zenoh.open(zenoh_config([], [f"tcp/{endpoint[4:]}"], "peer"))  # no TLS at all
    states: list[int] = []
    laptop.declare_subscriber(
        "voyageur/boat/ASV-1/execution/1/state",
        lambda s: states.append(ExecutionState.model_validate_json(s.payload.to_bytes()).seq),
    )
    try:
        wait_until(
            lambda: jetson.put(WATERLINE, b"jetson") or (WATERLINE, b"jetson") in heard,
            10,
            "the Jetson's waterline at the Atom",
            poll_s=0.2,
        )
        for session, who in ((laptop, b"laptop"), (stranger, b"stranger"), (plain, b"plain")):
            for _ in range(5):
                session.put(THRUST, who)
                session.put(WATERLINE, who)
        signed = server.sign(
            OperatorCommand(
                id=1, execution_id=1, command="pause", issued_at=dt.datetime.now(dt.UTC)
            )
        )
        wait_until(
            lambda: (
                laptop.put(command_key("ASV-1", 1), signed.model_dump_json())
                or hub.commands.qsize()
            ),
            10,
            "the laptop's signed command",
            poll_s=0.2,
        )
        state = ExecutionState(seq=7, time_utc=dt.datetime.now(dt.UTC), lon=7.0, lat=46.0)
        wait_until(
            lambda: hub.state_pub.put(state.model_dump_json()) or 7 in states,
            10,
            "the state at the laptop",
            poll_s=0.2,
        )
        history = list(stranger.get("voyageur/boat/ASV-1/execution/1/history", timeout=2.0))
        time.sleep(0.5)  # anything still in flight lands
    finally:
        for session in (jetson, laptop, stranger, plain):
            session.close()
        hub.close()
    outsiders = [(key, who) for key, who in heard if who in (b"laptop", b"stranger", b"plain")]
    assert outsiders == [], "thrust or perception from outside the boat was delivered"
    assert history == [], "a stranger read the boat's history"
