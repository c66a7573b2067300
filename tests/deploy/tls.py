"""The deploy's mutual TLS on loopback, for tests: certificates from ``deploy/make-certs.sh`` (real openssl) and a
real Zenoh router that requires them, with the access control of :func:`bridge.security.fleet_policy`."""

from __future__ import annotations

import contextlib
import subprocess
from collections.abc import Iterator
from pathlib import Path

from agent import keys
from agent.zconfig import TlsSettings
from bridge.security import RobotIdentity, fleet_policy
from tests.loopback import free_port, zenoh_session

REPO = Path(__file__).resolve().parents[2]
MAKE_CERTS = REPO / "deploy" / "make-certs.sh"


def make_certs(out: Path, names: list[str], *sans: str) -> None:
    """Sign a certificate for each of ``names`` with the CA in ``out`` (made on first use), SANs ``sans``."""
    args = ["bash", str(MAKE_CERTS), "-o", str(out), "-d", "2"]
    for s in sans:
        args += ["-s", s]
    subprocess.run([*args, *names], check=True, capture_output=True, timeout=60)


def fleet_certs(out: Path, identities: list[str]) -> Path:
    """A fleet CA in ``out``, the router's certificate (localhost, 127.0.0.1) and one per identity."""
    make_certs(out, ["router"], "DNS:localhost", "IP:127.0.0.1")
    make_certs(out, identities)
    return out


def client_tls(ca: Path, cert_dir: Path | None, name: str | None) -> TlsSettings:
    """A client's TLS: trusting ``ca``, and presenting ``name``'s certificate from ``cert_dir`` when given."""
    if cert_dir is None or name is None:
        return TlsSettings(root_ca_certificate=ca)
    return TlsSettings(
        root_ca_certificate=ca,
        connect_certificate=cert_dir / f"{name}.pem",
        connect_private_key=cert_dir / f"{name}.key",
        enable_mtls=True,
    )


@contextlib.contextmanager
def tls_router(certs: Path, fleet: str, robots: list[RobotIdentity], stop_channel: bool = False) -> Iterator[str]:
    """A router on a free loopback port requiring the fleet's certificates, with ``fleet``'s access control; its
    endpoint. ``stop_channel``: it holds the fleet's stop channel token, as ``triform router --fleet`` does."""
    endpoint = f"tls/localhost:{free_port()}"
    tls = TlsSettings(
        root_ca_certificate=certs / "ca.pem",
        listen_certificate=certs / "router.pem",
        listen_private_key=certs / "router.key",
        enable_mtls=True,
    )
    with zenoh_session("router", listen=[endpoint], tls=tls, access_control=fleet_policy(fleet, robots)) as r:
        token = r.liveliness().declare_token(keys.stop_channel(fleet)) if stop_channel else None
        try:
            yield endpoint
        finally:
            if token is not None:
                token.undeclare()
