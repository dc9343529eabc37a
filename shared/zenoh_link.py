"""Zenoh sessions as every Voyageur process opens them: explicit endpoints, no multicast, and on
a real boat TLS with mutual authentication and access control.

Scouting by multicast is off everywhere: on a boat's network and on loopback in tests, peers
find each other only through the endpoints they are given.

With a key folder (`voyageur onboard keys`) a session speaks only TLS, shows its own
certificate and accepts only peers whose certificate the boat's CA signed: a process without
one cannot connect at all. The boat's hub (the Atom PC, `atom`) also enforces who may say
what, by the certificate's common name: the boat's nodes (`atom`, `jetson`) anything under
`voyageur/`; the ground (`laptop`, `server`) may watch every topic, ask the history and send
commands (which the boat still checks for the server's signature), but never publish thrust,
perception or states.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from shared.errors import ConfigError

__all__ = ["BOAT_NODES", "GROUND", "ROLES", "ZenohTls", "boat_access_control", "zenoh_config"]

BOAT_NODES = ("atom", "jetson")
GROUND = ("laptop", "server")
ROLES = BOAT_NODES + GROUND
HUB = "atom"  # the boat's Zenoh router: where access control is enforced

_EVERY_MESSAGE = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
]


@dataclass(frozen=True)
class ZenohTls:
    """This process's identity on the boat's network: the CA and its own certificate."""

    keys_dir: Path
    name: str  # one of ROLES: the certificate's common name

    def __post_init__(self) -> None:
        if self.name not in ROLES:
            raise ConfigError(f"no Zenoh role {self.name!r}; the roles are {', '.join(ROLES)}")
        missing = [str(p) for p in (self.ca, self.certificate, self.private_key) if not p.exists()]
        if missing:
            raise ConfigError(
                f"{', '.join(missing)}: missing; make the boat's keys with "
                f"`voyageur onboard keys --out-dir {self.keys_dir}` and copy them to this computer"
            )

    @property
    def ca(self) -> Path:
        return self.keys_dir / "ca.pem"

    @property
    def certificate(self) -> Path:
        return self.keys_dir / f"{self.name}.pem"

    @property
    def private_key(self) -> Path:
        return self.keys_dir / f"{self.name}.key"


def boat_access_control() -> dict[str, Any]:
    """The hub's access control: the boat's nodes say anything, the ground only watches,
    asks the history and sends commands; anyone else nothing (default deny)."""
    boat = "voyageur/**"
    command = "voyageur/boat/*/execution/*/command"
    history = "voyageur/boat/*/execution/*/history"
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [
            {
                "id": "boat nodes: everything",
                "messages": _EVERY_MESSAGE,
                "flows": ["ingress", "egress"],
                "permission": "allow",
                "key_exprs": [boat],
            },
            {
                "id": "ground: watch",
                "messages": ["declare_subscriber", "declare_liveliness_subscriber"],
                "flows": ["ingress"],
                "permission": "allow",
                "key_exprs": [boat],
            },
            {
                "id": "ground: hear",
                "messages": ["put", "reply"],
                "flows": ["egress"],
                "permission": "allow",
                "key_exprs": [boat],
            },
            {
                "id": "ground: ask the history",
                "messages": ["query"],
                "flows": ["ingress"],
                "permission": "allow",
                "key_exprs": [history],
            },
            {
                "id": "ground: send commands",
                "messages": ["put"],
                "flows": ["ingress"],
                "permission": "allow",
                "key_exprs": [command],
            },
        ],
        "subjects": [
            {"id": "boat nodes", "cert_common_names": list(BOAT_NODES)},
            {"id": "ground", "cert_common_names": list(GROUND)},
        ],
        "policies": [
            {"rules": ["boat nodes: everything"], "subjects": ["boat nodes"]},
            {
                "rules": [
                    "ground: watch",
                    "ground: hear",
                    "ground: ask the history",
                    "ground: send commands",
                ],
                "subjects": ["ground"],
            },
        ],
    }


def zenoh_config(
    listen: list[str], connect: list[str], mode: str = "peer", tls: ZenohTls | None = None
) -> zenoh.Config:
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("scouting/multicast/enabled", "false")
    if tls is not None:
        plain = [e for e in [*listen, *connect] if not e.startswith("tls/")]
        if plain:
            raise ConfigError(
                f"{', '.join(plain)}: with the boat's keys every endpoint is TLS; write it as "
                f"tls/{plain[0].partition('/')[2] or 'HOST:PORT'}"
            )
        settings = {
            "root_ca_certificate": str(tls.ca),
            "listen_certificate": str(tls.certificate),
            "listen_private_key": str(tls.private_key),
            "connect_certificate": str(tls.certificate),
            "connect_private_key": str(tls.private_key),
            "enable_mtls": True,
            # The boat's CA is its own: a certificate it signed is the identity, wherever
            # the computer's address is on the boat's network today.
            "verify_name_on_connect": False,
        }
        config.insert_json5("transport/link/tls", json.dumps(settings))
        if tls.name == HUB:
            config.insert_json5("access_control", json.dumps(boat_access_control()))
    if listen:
        config.insert_json5("listen/endpoints", json.dumps(listen))
    if connect:
        config.insert_json5("connect/endpoints", json.dumps(connect))
    return config
