"""Operator commands signed by the server (Ed25519), verified by the boat.

A boat accepts a command only when its signature verifies against the server's public key,
pinned in the boat's configuration: a peer that can publish on the command key but does not
hold the server's private key cannot pause, turn or stop the boat. The signature covers the
command's canonical JSON (sorted keys, no spaces) without the signature itself.
"""

from __future__ import annotations

import base64
import json
import os
from pathlib import Path

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from shared.messages import OperatorCommand

__all__ = ["CommandSigner", "CommandVerifier"]


def _canonical(command: OperatorCommand) -> bytes:
    body = command.model_dump(mode="json", exclude={"signature"})
    return json.dumps(body, sort_keys=True, separators=(",", ":")).encode()


class CommandSigner:
    """The server's signing key, kept in a file readable by its owner only."""

    def __init__(self, key: Ed25519PrivateKey) -> None:
        self.key = key

    @classmethod
    def load_or_create(cls, path: str | Path) -> CommandSigner:
        path = Path(path)
        if path.exists():
            key = serialization.load_pem_private_key(path.read_bytes(), password=None)
            if not isinstance(key, Ed25519PrivateKey):
                raise ValueError(f"{path} is not an Ed25519 private key")
            return cls(key)
        key = Ed25519PrivateKey.generate()
        path.parent.mkdir(parents=True, exist_ok=True)
        pem = key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )
        tmp = path.with_name(f".{path.name}.tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with open(fd, "wb") as f:
            f.write(pem)
        tmp.replace(path)
        return cls(key)

    @property
    def public_key(self) -> str:
        """The public key as base64 of its 32 raw bytes: what a boat pins."""
        raw = self.key.public_key().public_bytes(
            serialization.Encoding.Raw, serialization.PublicFormat.Raw
        )
        return base64.b64encode(raw).decode()

    def sign(self, command: OperatorCommand) -> OperatorCommand:
        signature = base64.b64encode(self.key.sign(_canonical(command))).decode()
        return command.model_copy(update={"signature": signature})


class CommandVerifier:
    def __init__(self, public_key: str) -> None:
        try:
            self.key = Ed25519PublicKey.from_public_bytes(base64.b64decode(public_key))
        except ValueError as exc:
            raise ValueError(
                f"the command key is not a base64 Ed25519 public key ({exc}); copy it from "
                "GET /v1/command-key"
            ) from None

    def verify(self, command: OperatorCommand) -> bool:
        if not command.signature:
            return False
        try:
            self.key.verify(base64.b64decode(command.signature), _canonical(command))
        except (InvalidSignature, ValueError):
            return False
        return True
