"""Blue Robotics sonars through `bluerobotics-ping`: the Ping360 scanner and the Ping1D
echosounder, over UDP (the boat's Ethernet bridge) or a serial port.

`Ping360Scanner.scan(angle)` returns what `LocalAutonomy.observe_sonar` takes: the beam's
bearing from the bow, its intensities and its range. `EchoSounder.depth()` gives the depth
under the boat for the grid's shallow-water margin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from brping import Ping1D, Ping360, definitions

__all__ = ["EchoSounder", "Ping360Scanner", "SonarBeam", "gradians", "range_of"]

SPEED_OF_SOUND_MPS = 1480.0  # fresh water
SAMPLE_PERIOD_TICK_S = 25e-9  # the Ping360 counts its sample period in 25 ns ticks


def gradians(bearing_rad: float) -> int:
    """The Ping360's angle (0-399 gradians, 0 = ahead, clockwise) for a bearing from the
    bow (radians, counter-clockwise)."""
    return round(-bearing_rad / (2 * math.pi) * 400) % 400


def range_of(sample_period: int, samples: int, speed_mps: float = SPEED_OF_SOUND_MPS) -> float:
    """The range a scan covers: the echo's two-way travel over its samples."""
    return sample_period * SAMPLE_PERIOD_TICK_S * samples * speed_mps / 2


@dataclass(frozen=True)
class SonarBeam:
    angle_rad: float  # from the bow, counter-clockwise
    profile: npt.NDArray[np.float64]
    max_range_m: float


class DeviceError(RuntimeError):
    pass


def _connect(device: Ping1D | Ping360, address: str) -> None:
    """`udp:HOST:PORT` or a serial device path (`/dev/ttyUSB0[:BAUD]`)."""
    if address.startswith("udp:"):
        host, _, port = address[4:].rpartition(":")
        if not host or not port.isdigit():
            raise DeviceError(f"{address}: write a UDP sonar as udp:HOST:PORT")
        device.connect_udp(host, int(port))
    else:
        path, _, baud = address.partition(":")
        device.connect_serial(path, int(baud) if baud else 115200)
    try:
        answered = device.initialize()
    except OSError:  # UDP: the port refused (ICMP); serial: the port vanished
        answered = False
    if not answered:
        raise DeviceError(f"{address}: no Ping device answered (check power, cable, address)")


class Ping360Scanner:
    def __init__(self, address: str) -> None:
        self.device = Ping360(payload_dict=definitions.payload_dict_ping360)
        _connect(self.device, address)
        self.address = address

    def scan(self, bearing_rad: float) -> SonarBeam:
        """Transmit along a bearing from the bow; the beam's intensities."""
        reply = self.device.transmitAngle(gradians(bearing_rad))
        if reply is None or not hasattr(reply, "data"):
            raise DeviceError(f"{self.address}: the Ping360 did not answer a transmit")
        profile = np.frombuffer(bytes(reply.data), dtype=np.uint8).astype(np.float64)
        angle = -(reply.angle % 400) / 400 * 2 * math.pi
        return SonarBeam(
            math.remainder(angle, 2 * math.pi),
            profile,
            range_of(reply.sample_period, reply.number_of_samples),
        )


class EchoSounder:
    def __init__(self, address: str, min_confidence: int = 50) -> None:
        # Its own message table: with brping's default (every device's messages merged) the
        # Ping1D's distance_simple (1211) is decoded as another sonar's "altitude".
        self.device = Ping1D(payload_dict=definitions.payload_dict_ping1d)
        _connect(self.device, address)
        self.address, self.min_confidence = address, min_confidence

    def depth(self) -> float | None:
        """Metres under the transducer, or None when the echo is not trustworthy."""
        reply = self.device.get_distance_simple()
        if reply is None:
            raise DeviceError(f"{self.address}: the Ping1D did not answer")
        if reply["confidence"] < self.min_confidence:
            return None
        return float(reply["distance"]) / 1000.0
