"""NMEA 0183 GPS through `pynmea2`: GGA (position, fix quality, HDOP), RMC or VTG (speed
and course) and HDT (true heading, from a compass or IMU) sentences into the executor's
`Fix`, in the mission's local frame.

A receiver sends GGA and RMC once per epoch; `NmeaGps.feed(line)` keeps the latest course
and speed and returns a `Fix` on every GGA. Once an HDT has been heard, the heading is the
compass's (the bow's), not the course over ground, which wanders at low speed and with
drift. Sentences with a bad checksum are counted and dropped, never guessed at.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator

import pynmea2

from onboard.executor.arrival import Fix
from shared.geo import LocalFrame

__all__ = ["NmeaGps"]

KNOT_MPS = 1852.0 / 3600.0


class NmeaGps:
    def __init__(self, frame: LocalFrame) -> None:
        self.frame = frame
        self.heading_rad = 0.0
        self.speed_mps = 0.0
        self.bad = 0
        self.course_rad: float | None = None  # over ground (RMC, VTG): where the boat goes
        self.compass = False  # an HDT was heard: the heading is the bow's
        self.headings = 0  # HDT sentences heard

    def feed(self, line: str) -> Fix | None:
        """One sentence; a Fix when it was a GGA with a position."""
        try:
            sentence = pynmea2.parse(line.strip(), check=True)
        except (pynmea2.ParseError, pynmea2.ChecksumError, ValueError):
            self.bad += 1
            return None
        if isinstance(sentence, pynmea2.RMC) and sentence.status == "A":
            self._motion(sentence.spd_over_grnd, sentence.true_course)
            return None
        if isinstance(sentence, pynmea2.VTG):
            self._motion(sentence.spd_over_grnd_kts, sentence.true_track)
            return None
        if isinstance(sentence, pynmea2.HDT):
            if sentence.heading not in (None, ""):
                self.compass = True
                self.headings += 1
                self.heading_rad = _heading(float(sentence.heading))
            return None
        if isinstance(sentence, pynmea2.GGA):
            quality = int(sentence.gps_qual or 0)
            if quality == 0 or not sentence.lat or not sentence.lon:
                return Fix(math.nan, math.nan, 0, 99.0, self.heading_rad, self.speed_mps)
            x, y = self.frame.to_xy(sentence.longitude, sentence.latitude)
            hdop = float(sentence.horizontal_dil) if sentence.horizontal_dil else 99.0
            return Fix(x, y, quality, hdop, self.heading_rad, self.speed_mps, self.course_rad)
        return None

    def _motion(self, knots: float | None, course_deg: float | None) -> None:
        if knots is not None:
            self.speed_mps = float(knots) * KNOT_MPS
        if course_deg is not None:
            self.course_rad = _heading(float(course_deg))
            if not self.compass:
                self.heading_rad = self.course_rad

    def fixes(self, lines: Iterable[str]) -> Iterator[Fix]:
        for line in lines:
            fix = self.feed(line)
            if fix is not None:
                yield fix


def _heading(degrees_from_north: float) -> float:
    """NMEA's degrees clockwise from north as ours: radians counter-clockwise from east."""
    return math.remainder(math.radians(90.0 - degrees_from_north), math.tau)
