"""Cyclone DDS settings in one place: the loopback-only configuration, the domain id, and the optional import.

A real robot on a LAN needs no Cyclone configuration: the defaults (multicast discovery on the LAN interface)
find a stock ROS 2 node, Cyclone or Fast DDS alike. Rehearsals on one machine and the tests use
:data:`LOOPBACK_XML` instead: the loopback interface only, no multicast, unicast discovery to 127.0.0.1
(Cyclone's only multicast then is a TTL-0 self-test on the loopback interface, which never leaves the host).
Cyclone reads ``CYCLONEDDS_URI`` when a process creates its first participant of a domain, so it must be set
before that, and child processes inherit it.
"""

from __future__ import annotations

import os
import socket
from collections.abc import MutableMapping
from types import ModuleType

from bridge.errors import LinkError
from bridge.rosnames import MAX_DOMAIN_ID

LOOPBACK_XML = (
    '<CycloneDDS xmlns="https://cdds.io/config"><Domain Id="any">'
    "<General><Interfaces>"
    '<NetworkInterface address="127.0.0.1" multicast="false"/>'
    "</Interfaces><AllowMulticast>false</AllowMulticast></General>"
    "<Discovery><ParticipantIndex>auto</ParticipantIndex>"
    "<MaxAutoParticipantIndex>60</MaxAutoParticipantIndex>"
    '<Peers><Peer address="127.0.0.1"/></Peers></Discovery>'
    "</Domain></CycloneDDS>"
)
"""Inline Cyclone configuration (``CYCLONEDDS_URI`` accepts the XML itself). Participant index ``i`` of domain
``d`` listens on 7400 + 250 d + 10 + 2 i, so every domain 0..232 fits below port 65535 with 60 participants."""


INSTALL_HINT = "the dds backend needs the cyclonedds package: pip install 'triform[dds]'"


def use_loopback(env: MutableMapping[str, str] | None = None) -> None:
    """Point Cyclone DDS at the loopback configuration in ``env`` (default ``os.environ``) unless already set."""
    target = os.environ if env is None else env
    target.setdefault("CYCLONEDDS_URI", LOOPBACK_XML)


def check_domain(value: int, where: str) -> int:
    """``value`` if it is a usable DDS domain id, else :class:`LinkError` naming ``where``."""
    if not 0 <= value <= MAX_DOMAIN_ID:
        raise LinkError(f"{where}: domain id {value} is outside 0..{MAX_DOMAIN_ID}")
    return value


def require_cyclonedds() -> ModuleType:
    """The ``cyclonedds`` module, or :class:`LinkError` saying how to install it."""
    try:
        import cyclonedds
    except ImportError:
        raise LinkError(INSTALL_HINT) from None
    return cyclonedds


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def unused_domain_id(seed: int | None = None, low: int = 120, high: int = 214) -> int:
    """A DDS domain id in ``low..high`` that no participant on this host seems to use.

    Candidates start from ``seed`` (default: the process id) and a domain counts as used when the unicast
    discovery port of its first participant (7400 + 250 d + 10) is taken. For tests and rehearsals on one host,
    so that parallel runs do not see each other's robots; the default range avoids ROS 2's usual 0..101.
    """
    span = high - low + 1
    start = os.getpid() if seed is None else seed
    for k in range(span):
        domain = low + (start * 37 + k) % span
        if all(_port_free(7400 + 250 * domain + off) for off in (0, 10, 11)):
            return domain
    raise LinkError(f"no unused DDS domain id in {low}..{high} on this host")
