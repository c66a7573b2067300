"""How ROS 2 names its topics and types on the wire, shared by the DDS and rmw_zenoh backends (no dependencies).

- ``/<ns>/<name>`` is the DDS topic ``rt/<ns>/<name>``;
- ``pkg/msg/Name`` is the DDS (and rmw_zenoh) type name ``pkg::msg::dds_::Name_``;
- rmw_zenoh writes names inside liveliness tokens *mangled*: every ``/`` becomes ``%``.
"""

from __future__ import annotations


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
