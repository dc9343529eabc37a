"""Where the GPS's NMEA sentences come from: a UDP port (a network bridge, or the simulator)
or a serial port (`/dev/ttyUSB0[:BAUD]`, through `pyserial`).

`GpsPort.lines()` never blocks: it returns the complete sentences that arrived since the last
call, so the Atom's control loop reads the GPS between two steps without waiting on it.
"""

from __future__ import annotations

import socket

import serial

__all__ = ["GpsPort"]

MAX_BUFFER = 64 * 1024  # a stream with no line end for this long is noise, not NMEA


class GpsPort:
    def __init__(self, address: str) -> None:
        self.address = address
        self._buffer = b""
        self._udp: socket.socket | None = None
        self._serial: serial.Serial | None = None
        if address.startswith("udp:"):
            host, _, port = address[4:].rpartition(":")
            if not host or not port.isdigit():
                raise ValueError(f"--gps {address}: write a UDP GPS as udp:HOST:PORT to listen on")
            self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                self._udp.bind((host, int(port)))
            except OSError as exc:
                self._udp.close()
                raise ValueError(f"--gps {address}: cannot listen there ({exc.strerror})") from None
            self._udp.setblocking(False)
        else:
            path, _, baud = address.partition(":")
            if baud and not baud.isdigit():
                raise ValueError(f"--gps {address}: write a serial GPS as /dev/ttyUSB0[:BAUD]")
            try:
                self._serial = serial.Serial(path, int(baud) if baud else 9600, timeout=0)
            except serial.SerialException as exc:
                raise ValueError(f"--gps {address}: cannot open the serial port ({exc})") from None

    def lines(self) -> list[str]:
        """The complete sentences received since the last call (none: an empty list)."""
        if self._udp is not None:
            while True:
                try:
                    self._buffer += self._udp.recv(4096) + b"\n"  # a datagram ends its lines
                except BlockingIOError:
                    break
        elif self._serial is not None:
            waiting = self._serial.in_waiting
            if waiting:
                self._buffer += self._serial.read(waiting)
        *complete, self._buffer = self._buffer.split(b"\n")
        if len(self._buffer) > MAX_BUFFER:
            self._buffer = b""
        return [text for raw in complete if (text := raw.decode("ascii", "replace").strip())]

    def close(self) -> None:
        if self._udp is not None:
            self._udp.close()
        if self._serial is not None:
            self._serial.close()
