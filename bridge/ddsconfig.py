"""Cyclone DDS settings in one place: the loopback-only configuration, Fast DDS 3 interoperability, the domain
id, and the optional import.

A real robot on a LAN needs no Cyclone configuration: the defaults (multicast discovery on the LAN interface)
find a stock ROS 2 node, Cyclone or Fast DDS alike. Rehearsals on one machine and the tests use
:data:`LOOPBACK_XML` instead: the loopback interface only, no multicast, unicast discovery to 127.0.0.1
(Cyclone's only multicast then is a TTL-0 self-test on the loopback interface, which never leaves the host).
Cyclone reads ``CYCLONEDDS_URI`` when a process creates its first participant of a domain, so it must be set
before that, and child processes inherit it. It takes a comma-separated list of sources, each adding to the ones
before, which is how :func:`use_fastdds3_compat` adds to whatever configuration a site already has.

Fast DDS 3 (ROS 2 Kilted and later) announces XTypes type information with every endpoint, Fast DDS 2 (Humble,
Jazzy) none. For types with a fixed array (``nav_msgs/Odometry``: the ``double[36]`` covariances) its minimal
type identifier differs from Cyclone's (Twist's are the same), so Cyclone asks Fast DDS's type lookup service
for the minimal type object; Fast DDS 3.2 answers with the complete one only (whose plain-array header Cyclone
rejects as invalid), the writer's type stays unresolved and the endpoints never match: no odometry, and no
error either. Telling Cyclone to ignore type information from eProsima's vendor id (1.15) makes it match Fast DDS 3
endpoints by type name and QoS, as it does Fast DDS 2's; the CDR itself is the same.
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


FASTDDS_VENDOR_ID = "1.15"
"""eProsima's RTPS vendor id (Fast DDS)."""
FASTDDS3_COMPAT_XML = (
    '<CycloneDDS xmlns="https://cdds.io/config"><Domain Id="any"><Compatibility>'
    f"<IgnoreTypeInformation>{FASTDDS_VENDOR_ID}</IgnoreTypeInformation>"
    "</Compatibility></Domain></CycloneDDS>"
)
"""Match Fast DDS endpoints by type name, ignoring their XTypes type information (see the module docstring)."""
FASTDDS3_MIN_CYCLONEDDS = (11, 0)
"""The first cyclonedds release checked to know ``Compatibility/IgnoreTypeInformation``."""
FASTDDS3_UNSUPPORTED = (
    "cyclonedds {version} cannot read nav_msgs/Odometry from Fast DDS 3 (ROS 2 Kilted+) robots: "
    "pip install 'cyclonedds>=11'"
)

INSTALL_HINT = "the dds backend needs the cyclonedds package: pip install 'triform[dds]'"


def use_loopback(env: MutableMapping[str, str] | None = None) -> None:
    """Point Cyclone DDS at the loopback configuration in ``env`` (default ``os.environ``) unless a configuration
    is already set (other than the Fast DDS 3 setting alone, which is kept)."""
    target = os.environ if env is None else env
    current = target.get("CYCLONEDDS_URI", "")
    rest = current.replace(FASTDDS3_COMPAT_XML, "").strip(", ")
    if not rest:  # nothing but (maybe) the Fast DDS 3 setting, which adds to any base
        compat = f",{FASTDDS3_COMPAT_XML}" if FASTDDS3_COMPAT_XML in current else ""
        target["CYCLONEDDS_URI"] = LOOPBACK_XML + compat


def cyclonedds_version() -> tuple[int, ...]:
    """The installed cyclonedds release as numbers (``()`` when unknown)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        text = version("cyclonedds")
    except PackageNotFoundError:
        return ()
    parts = []
    for piece in text.split("."):
        digits = "".join(ch for ch in piece if ch.isdigit())
        if not digits:
            break
        parts.append(int(digits))
    return tuple(parts)


def fastdds3_problem(version: tuple[int, ...] | None = None) -> str | None:
    """Why this cyclonedds cannot exchange Odometry with Fast DDS 3 robots (one line), or ``None`` if it can."""
    found = cyclonedds_version() if version is None else version
    if found and found >= FASTDDS3_MIN_CYCLONEDDS:
        return None
    return FASTDDS3_UNSUPPORTED.format(version=".".join(map(str, found)) or "(unknown version)")


def use_fastdds3_compat(env: MutableMapping[str, str] | None = None, version: tuple[int, ...] | None = None) -> bool:
    """Add :data:`FASTDDS3_COMPAT_XML` to ``CYCLONEDDS_URI`` in ``env`` (default ``os.environ``), once.

    Does nothing (and returns ``False``) with a cyclonedds that would reject the setting; call it before the
    process's first participant of a domain.
    """
    if fastdds3_problem(version) is not None:
        return False
    target = os.environ if env is None else env
    current = target.get("CYCLONEDDS_URI", "")
    if FASTDDS3_COMPAT_XML not in current:
        target["CYCLONEDDS_URI"] = f"{current},{FASTDDS3_COMPAT_XML}" if current.strip() else FASTDDS3_COMPAT_XML
    return True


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
