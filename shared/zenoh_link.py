"""Zenoh sessions as every Voyageur process opens them: explicit endpoints, no multicast.

Scouting by multicast is off everywhere: on a boat's network and on loopback in tests, peers
find each other only through the endpoints they are given.
"""

from __future__ import annotations

import json

import zenoh

__all__ = ["zenoh_config"]


def zenoh_config(listen: list[str], connect: list[str], mode: str = "peer") -> zenoh.Config:
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("scouting/multicast/enabled", "false")
    if listen:
        config.insert_json5("listen/endpoints", json.dumps(listen))
    if connect:
        config.insert_json5("connect/endpoints", json.dumps(connect))
    return config
