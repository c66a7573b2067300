"""How ROS 2 names its topics and types on the wire, shared by the DDS and rmw_zenoh backends (no dependencies).

- ``/<ns>/<name>`` is the DDS topic ``rt/<ns>/<name>``;
- ``pkg/msg/Name`` is the DDS (and rmw_zenoh) type name ``pkg::msg::dds_::Name_``;
- rmw_zenoh writes names inside liveliness tokens *mangled*: every ``/`` becomes ``%``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

MAX_DOMAIN_ID = 232
"""The largest DDS domain id whose ports fit the standard port mapping (ROS 2 uses 0..101 and 215..232)."""


def dds_type_name(ros_type: str) -> str:
    """``pkg/msg/Name`` -> ``pkg::msg::dds_::Name_``, the name ROS 2 gives the type on DDS and in rmw_zenoh keys."""
    pkg, kind, name = ros_type.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def fully_qualified(namespace: str, name: str) -> str:
    """``/<namespace>/<name>`` (``/<name>`` for an empty namespace): a ROS 2 fully qualified topic name."""
    ns = namespace.strip("/")
    return f"/{ns}/{name}" if ns else f"/{name}"


def dds_topic(namespace: str, name: str) -> str:
    """The DDS topic of the ROS 2 topic ``/<namespace>/<name>``: ``rt/<namespace>/<name>``."""
    return "rt" + fully_qualified(namespace, name)


def mangle(name: str) -> str:
    """rmw_zenoh's mangling of names in liveliness tokens: ``/`` becomes ``%`` (``/tb3_0/odom`` -> ``%tb3_0%odom``)."""
    return name.replace("/", "%")


def demangle(name: str) -> str:
    return name.replace("%", "/")


def ros_domain(configured: int, options: Mapping[str, Any], env: Mapping[str, str] | None = None) -> int:
    """The ROS 2 domain of a robot: ``options["domain_id"]``, else the fleet file's ``ros_domain_id``; where that
    is left at ROS's default 0, ``ROS_DOMAIN_ID`` from the environment (as every ROS 2 process reads it).

    Raises ``ValueError`` naming the value when it is not an integer 0..232.
    """
    value: Any = options.get("domain_id", configured)
    if "domain_id" not in options and configured == 0:
        raw = (os.environ if env is None else env).get("ROS_DOMAIN_ID", "").strip()
        if raw:
            value = int(raw) if raw.isdigit() else raw
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_DOMAIN_ID:
        raise ValueError(f"domain id must be an integer 0..{MAX_DOMAIN_ID}, got {value!r}")
    return value


def ros_namespace(robot: str, options: Mapping[str, Any]) -> str:
    """The ROS namespace of a robot's topics: ``options["namespace"]`` if given (``""``: none), else its name."""
    ns = options.get("namespace", robot)
    if not isinstance(ns, str):
        raise ValueError(f"namespace must be a string, got {ns!r}")
    return ns.strip("/")
