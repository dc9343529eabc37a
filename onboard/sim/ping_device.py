"""A simulated Ping360 and Ping1D that speak the real Ping protocol over UDP.

The adapters in `onboard.hardware.ping` talk to it exactly as to the sonars on the boat, so
the same code is tested end to end on loopback: messages are parsed and built with
`bluerobotics-ping`'s own `PingParser` and `PingMessage`. The Ping360 answers a transmit with
a beam simulated against the world's obstacles (`onboard.sim.sonar.ping360_scan`); the
Ping1D answers distance requests with the depth under the boat.
"""

from __future__ import annotations

import math
import socket
import threading
from collections.abc import Callable, Sequence

import numpy as np
from brping import definitions
from brping.pingmessage import PingMessage, PingParser

from onboard.hardware.ping import SPEED_OF_SOUND_MPS, range_of
from onboard.sim.sonar import ping360_scan
from onboard.sim.world import Obstacle

__all__ = ["FakePingDevice"]

Pose = Callable[[], tuple[float, float, float]]  # (x, y, heading) of the boat


def _payloads(kind: str) -> dict[int, dict[str, object]]:
    """The device's own message table: ids overlap between devices (1211 is the Ping1D's
    distance_simple and another sonar's altitude)."""
    table = dict(definitions.payload_dict_common)
    table.update(
        definitions.payload_dict_ping360 if kind == "ping360" else definitions.payload_dict_ping1d
    )
    return table


def _message(payloads: dict[int, dict[str, object]], message_id: int, **fields: object) -> bytes:
    m = PingMessage(message_id, payload_dict=payloads)
    for name, value in fields.items():
        setattr(m, name, value)
    m.pack_msg_data()
    return bytes(m.msg_data)


class FakePingDevice:
    """`kind` "ping360" or "ping1d", listening on 127.0.0.1 (port 0: any free one)."""

    def __init__(
        self,
        kind: str,
        pose: Pose,
        obstacles: Sequence[Obstacle] = (),
        depth: Callable[[float, float], float] = lambda x, y: 5.0,
        port: int = 0,
        seed: int = 0,
    ) -> None:
        if kind not in {"ping360", "ping1d"}:
            raise ValueError(f"kind {kind!r}: a fake device is a ping360 or a ping1d")
        self.kind, self.pose, self.obstacles, self.depth = kind, pose, list(obstacles), depth
        self.rng = np.random.default_rng(seed)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.payloads = _payloads(kind)
        # 20 m over 400 samples at 1480 m/s: 2703 ticks of 25 ns per sample.
        self.samples, self.sample_period = 400, round(2 * 20.0 / (1480.0 * 400) / 25e-9)
        self.requests = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name=f"fake-{kind}", daemon=True)

    @property
    def address(self) -> str:
        return f"udp:127.0.0.1:{self.port}"

    def __enter__(self) -> FakePingDevice:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.sock.close()

    def _serve(self) -> None:
        parser = PingParser(payload_dict=self.payloads)
        while not self._stop.is_set():
            try:
                data, peer = self.sock.recvfrom(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            for byte in data:
                if parser.parse_byte(byte) == PingParser.NEW_MESSAGE:
                    reply = self._answer(parser.rx_msg)
                    if reply is not None:
                        self.requests += 1
                        self.sock.sendto(reply, peer)

    def _answer(self, msg: PingMessage) -> bytes | None:
        wanted = msg.message_id
        if wanted == definitions.COMMON_GENERAL_REQUEST:
            wanted = msg.requested_id
        elif msg.payload_length != 0 and wanted != definitions.PING360_TRANSDUCER:
            return None  # a setting we do not model
        if wanted == definitions.COMMON_PROTOCOL_VERSION:
            return _message(
                self.payloads, wanted, version_major=1, version_minor=0, version_patch=0, reserved=0
            )
        if wanted == definitions.COMMON_DEVICE_INFORMATION:
            kind = 2 if self.kind == "ping360" else 1
            return _message(
                self.payloads,
                wanted,
                device_type=kind,
                device_revision=1,
                firmware_version_major=3,
                firmware_version_minor=1,
                firmware_version_patch=0,
                reserved=0,
            )
        if wanted == definitions.PING1D_GENERAL_INFO:
            return _message(
                self.payloads,
                wanted,
                firmware_version_major=3,
                firmware_version_minor=29,
                voltage_5=5000,
                ping_interval=100,
                gain_setting=0,
                mode_auto=1,
            )
        if wanted == definitions.PING1D_DISTANCE_SIMPLE:
            x, y, _ = self.pose()
            return _message(
                self.payloads, wanted, distance=round(self.depth(x, y) * 1000), confidence=100
            )
        if wanted in (definitions.PING360_DEVICE_DATA, definitions.PING360_TRANSDUCER):
            angle = int(getattr(msg, "angle", 0)) % 400
            return self._beam(angle)
        return None

    def _beam(self, angle: int) -> bytes:
        x, y, heading = self.pose()
        bearing = heading - angle / 400 * 2 * math.pi  # gradians run clockwise from the bow
        reach = range_of(self.sample_period, self.samples, SPEED_OF_SOUND_MPS)
        profile = ping360_scan(
            x, y, bearing, self.obstacles, self.rng, max_range_m=reach, samples=self.samples
        )
        return _message(
            self.payloads,
            definitions.PING360_DEVICE_DATA,
            mode=1,
            gain_setting=0,
            angle=angle,
            transmit_duration=32,
            sample_period=self.sample_period,
            transmit_frequency=740,
            number_of_samples=self.samples,
            data=bytes(profile.astype(np.uint8)),
        )
