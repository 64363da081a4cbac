"""Helpers for the deploy/ tests: the deploy folder, a unit-file parser, and a throw-away fleet
PKI made with openssl.

A plain module (not conftest.py) so that test modules can import it by a unique name.
"""

from __future__ import annotations

import subprocess
from dataclasses import dataclass
from pathlib import Path

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


@dataclass(frozen=True)
class Identity:
    """A certificate and its private key (PEM files)."""

    cert: Path
    key: Path


@dataclass(frozen=True)
class Pki:
    """A fleet CA with leaf certificates by common name, and a stranger CA with one leaf."""

    ca: Path
    leaves: dict[str, Identity]
    stranger_ca: Path
    stranger: Identity


def _openssl(*args: str | Path) -> None:
    subprocess.run(["openssl", *map(str, args)], check=True, capture_output=True, timeout=30)


def _make_ca(folder: Path, name: str) -> tuple[Path, Path]:
    key, cert = folder / f"{name}.key", folder / f"{name}.pem"
    _openssl("genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", key)
    _openssl(
        "req",
        "-x509",
        "-new",
        "-key",
        key,
        "-days",
        "2",
        "-subj",
        f"/CN={name}",
        "-addext",
        "basicConstraints=critical,CA:TRUE",
        "-addext",
        "keyUsage=critical,keyCertSign,cRLSign",
        "-out",
        cert,
    )
    return cert, key


def _make_leaf(folder: Path, ca: tuple[Path, Path], cn: str, server: bool) -> Identity:
    """A CA-signed leaf; the router's also serves (serverAuth, SAN 127.0.0.1 and localhost)."""
    key, csr, ext, cert = (folder / f"{cn}.{s}" for s in ("key", "csr", "ext", "pem"))
    _openssl("genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", key)
    _openssl("req", "-new", "-key", key, "-subj", f"/CN={cn}", "-out", csr)
    usage = "serverAuth,clientAuth" if server else "clientAuth"
    san = "IP:127.0.0.1,DNS:localhost" if server else f"DNS:{cn}"
    ext.write_text(
        "basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\n"
        f"extendedKeyUsage={usage}\nsubjectAltName={san}\n"
    )
    _openssl(
        "x509",
        "-req",
        "-in",
        csr,
        "-CA",
        ca[0],
        "-CAkey",
        ca[1],
        "-CAcreateserial",
        "-days",
        "2",
        "-extfile",
        ext,
        "-out",
        cert,
    )
    return Identity(cert, key)


def make_pki(folder: Path) -> Pki:
    """Fleet certificates as deploy/README.md describes them: CN = robot id or role."""
    fleet_ca = _make_ca(folder, "fleet-ca")
    leaves = {
        cn: _make_leaf(folder, fleet_ca, cn, server=cn == "fleet-router")
        for cn in (
            "fleet-router",
            "fleet-manager",
            "fleet-monitor",
            "z250-01",
            "z250-01-base",  # the robot's base controller: publishes its wheel odometry
            "z250-02-base",  # another robot's base: a fleet member, but not this robot's
        )
    }
    stranger_ca = _make_ca(folder, "stranger-ca")
    # Same CN as the manager, but not signed by the fleet CA: a name alone must not be enough.
    stranger_dir = folder / "stranger"
    stranger_dir.mkdir()
    stranger = _make_leaf(stranger_dir, stranger_ca, "fleet-manager", server=False)
    return Pki(fleet_ca[0], leaves, stranger_ca[0], stranger)


def parse_unit(text: str) -> dict[str, dict[str, list[str]]]:
    """Sections → key → every value in order (systemd keys may repeat)."""
    sections: dict[str, dict[str, list[str]]] = {}
    current: dict[str, list[str]] | None = None
    for raw in text.replace("\\\n", " ").splitlines():
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("[") and line.endswith("]"):
            current = sections.setdefault(line[1:-1], {})
            continue
        assert current is not None, f"key outside a section: {line}"
        key, _, value = line.partition("=")
        current.setdefault(key.strip(), []).append(value.strip())
    return sections
