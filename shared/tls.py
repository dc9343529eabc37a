"""The boat's own certificate authority: one CA per boat, one certificate per process.

`issue_boat_keys` makes (or completes) a key folder: `ca.pem` and `ca.key`, and for each role
(`shared.zenoh_link.ROLES`) `ROLE.pem` and `ROLE.key`, its common name the role. Keys are EC
P-256; private keys are written readable by their owner only. An existing CA is kept, so a
lost laptop certificate is replaced without re-keying the boat; `ca.key` need not travel to
the boat at all (keep it on the computer that issues certificates).
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

__all__ = ["issue_boat_keys"]

CA_DAYS = 3650
CERT_DAYS = 825


def _write_key(key: ec.EllipticCurvePrivateKey, path: Path) -> None:
    data = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    os.fchmod(fd, 0o600)  # a key written over an older one keeps no looser mode of its
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _name(common_name: str, boat: str) -> x509.Name:
    return x509.Name(
        [
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, f"Voyageur boat {boat}"),
            x509.NameAttribute(NameOID.COMMON_NAME, common_name),
        ]
    )


def _ca(folder: Path, boat: str) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    cert_path, key_path = folder / "ca.pem", folder / "ca.key"
    if cert_path.exists() and key_path.exists():
        key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
        if not isinstance(key, ec.EllipticCurvePrivateKey):
            raise ValueError(f"{key_path}: not an EC private key; move the folder aside")
        return x509.load_pem_x509_certificate(cert_path.read_bytes()), key
    if cert_path.exists():
        raise ValueError(
            f"{cert_path} is here without ca.key: certificates for it cannot be issued; "
            "bring ca.key back, or start a new folder (and re-key every process)"
        )
    key = ec.generate_private_key(ec.SECP256R1())
    now = dt.datetime.now(dt.UTC)
    name = _name(f"{boat} CA", boat)
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=CA_DAYS))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                key_cert_sign=True,
                crl_sign=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .sign(key, hashes.SHA256())
    )
    _write_key(key, key_path)
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return cert, key


def issue_boat_keys(
    folder: str | Path,
    roles: tuple[str, ...],
    *,
    boat: str = "boat",
    hosts: tuple[str, ...] = (),
    replace: bool = False,
) -> list[Path]:
    """Make the CA if it is missing and a certificate for each role that lacks one (or every
    role, with `replace`); `hosts` (names or IP addresses) go into the certificates' subject
    alternative names beside localhost. Returns the files written."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    had_ca = (folder / "ca.pem").exists()
    ca_cert, ca_key = _ca(folder, boat)
    written = [] if had_ca else [folder / "ca.pem", folder / "ca.key"]
    names: list[x509.GeneralName] = [x509.DNSName("localhost")]
    for host in ("127.0.0.1", *hosts):
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            names.append(x509.DNSName(host))
    now = dt.datetime.now(dt.UTC)
    for role in roles:
        cert_path, key_path = folder / f"{role}.pem", folder / f"{role}.key"
        if cert_path.exists() and key_path.exists() and not replace:
            continue
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (
            x509.CertificateBuilder()
            .subject_name(_name(role, boat))
            .issuer_name(ca_cert.subject)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5))
            .not_valid_after(now + dt.timedelta(days=CERT_DAYS))
            .add_extension(x509.SubjectAlternativeName(names), critical=False)
            .add_extension(
                x509.ExtendedKeyUsage(
                    [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
                ),
                critical=False,
            )
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .sign(ca_key, hashes.SHA256())
        )
        _write_key(key, key_path)
        cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        written += [cert_path, key_path]
    return written
