"""A self-signed certificate for the LAN https URL, made once and kept in the config dir."""

from __future__ import annotations

import datetime as dt
import ipaddress
import json
import os
import socket
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID


def config_dir() -> Path:
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "xrteach"


def lan_addresses() -> list[str]:
    """IPv4 addresses of this machine other than loopback (no packet is sent to find them)."""
    found: set[str] = set()
    try:
        for info in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET):
            found.add(str(info[4][0]))
    except OSError:
        pass
    try:  # the address of the default route's interface: connect() on UDP sends nothing
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("10.254.254.254", 9))
            found.add(s.getsockname()[0])
    except OSError:
        pass
    return sorted(a for a in found if not ipaddress.ip_address(a).is_loopback)


def ensure_certificate(directory: Path, hosts: list[str]) -> tuple[Path, Path]:
    """(cert, key) paths; a new certificate is made when missing, expiring or lacking a host."""
    directory.mkdir(parents=True, exist_ok=True, mode=0o700)
    cert_path, key_path, meta_path = (
        directory / "cert.pem",
        directory / "key.pem",
        directory / "cert.json",
    )
    wanted = sorted({"localhost", "127.0.0.1", *hosts})
    if cert_path.exists() and key_path.exists() and meta_path.exists():
        try:
            meta = json.loads(meta_path.read_text())
            expires = dt.datetime.fromisoformat(meta["expires"])
            still_good = expires - dt.datetime.now(dt.timezone.utc) > dt.timedelta(days=7)
            if still_good and set(wanted) <= set(meta["hosts"]):
                return cert_path, key_path
        except (ValueError, KeyError):
            pass
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "xrteach local server")])
    san: list[x509.GeneralName] = []
    for h in wanted:
        try:
            san.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            san.append(x509.DNSName(h))
    now = dt.datetime.now(dt.timezone.utc)
    expires = now + dt.timedelta(days=825)
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(expires)
        .add_extension(x509.SubjectAlternativeName(san), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .sign(key, hashes.SHA256())
    )
    pem = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    # 0600 from the first byte: a new file is created with those bits (never 0644, then chmod),
    # under a temporary name, and renamed over the old key.
    tmp = key_path.with_name(f".{key_path.name}.{os.getpid()}.tmp")
    tmp.unlink(missing_ok=True)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(pem)
    os.chmod(tmp, 0o600)  # in case a umask took bits away: never adds any to a world
    os.replace(tmp, key_path)
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    meta_path.write_text(json.dumps({"hosts": wanted, "expires": expires.isoformat()}))
    return cert_path, key_path
