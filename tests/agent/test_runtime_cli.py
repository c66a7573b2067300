"""``triform router``: a listen endpoint that cannot be opened is one ``error:`` line and exit 2, at once."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest


def _router(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "triform", "router", *args], capture_output=True, text=True, timeout=60, check=False
    )


def test_a_port_in_use_is_reported_at_once() -> None:
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        port = held.getsockname()[1]
        res = _router("--listen", f"tcp/127.0.0.1:{port}")
    assert res.returncode == 2
    assert res.stderr.count("error:") == 1 and "Address already in use" in res.stderr
    assert "Traceback" not in res.stderr and ".rs:" not in res.stderr


@pytest.mark.parametrize(
    ("endpoint", "says"),
    [
        ("tcp/999.1.1.1:7000", "999.1.1.1 is not an IPv4 address"),
        ("tcp/127.0.0.1:99999", "a port from 1 to 65535"),
        ("tcp/127.0.0.1", "host:port"),
        ("carrier-pigeon/127.0.0.1:7447", "is not a Zenoh endpoint"),
    ],
)
def test_an_invalid_endpoint_is_one_line(endpoint: str, says: str) -> None:
    res = _router("--listen", endpoint)
    assert res.returncode == 2
    assert res.stderr.count("error:") == 1 and says in res.stderr and "Traceback" not in res.stderr
