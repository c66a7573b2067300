"""The fleet's access-control policy for the base-station router (Zenoh ``access_control``, deny by default).

Identities are the common names of the certificates ``deploy/make-certs.sh`` signs with the fleet CA; with
mutual TLS a client without one cannot even connect. Three kinds of identity:

- a **robot** (``tb3_0``): whatever runs on that robot and connects to the base (its agent and bridge when
  triform runs on the robot, its zenoh-bridge-ros2dds, its rmw_zenoh router). It may *publish* only its own
  keys: the fleet keys ``<fleet>/<robot>/**`` (its pose, its agent's command ``u``, its relative position,
  statuses, presence), its ROS keys ``<robot>/**`` (zenoh-bridge-ros2dds) and ``<domain>/<robot>/**``
  (rmw_zenoh), and rmw_zenoh graph tokens of entities in its own namespace. It may *receive* only what its
  agent and bridge need (least privilege): its own keys, every robot's relative position ``<fleet>/*/rel/out``
  (its neighbours', and any robot's that comes near it; so every neighbour set a live reshape can give it,
  whatever formation of the same robots, is already allowed) and under every grid cell ``<fleet>/*/rel/near/**``
  (proximity by region, :mod:`agent.region`), the operator's channel ``<fleet>/_ops/**``, every
  process's presence token ``<fleet>/*/alive/*``, and its own ROS keys; not another robot's pose, command,
  status or ROS side.
- an **operator** (``operator``): ``triform fleet stop|resume|shape|move`` and dashboards; publishes only on the
  operator's channel and receives everything. No other identity may publish there: only an operator stops or
  resumes the fleet.
- the **base** (``base``): the base station's agents and bridges when the whole fleet runs on one laptop;
  one of "the fleet's agents", so it may publish and receive everything, every robot's ``cmd_vel`` included, but
  the operator's channel (a deny rule, which Zenoh puts before every allow).
- a **monitor** (``monitor``): the doctor, recorders, dashboards; receives everything, publishes nothing.

So a robot's ``cmd_vel`` (and its agent command ``u``) can be put only by that robot's own identity or the
base: another robot's certificate is refused at the router, and so is anyone without a fleet certificate.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from agent import keys

PUBLISH = ["put", "delete"]
DECLARE = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query", "query"]
EVERY_MESSAGE = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
]
RECEIVE_DATA = ["put", "delete", "liveliness_token", "reply"]
"""Egress (router -> subject) of data: what a subject may read."""
RECEIVE_DECLARATIONS = ["declare_subscriber", "declare_liveliness_subscriber"]
"""Egress of others' subscriptions: what a subject needs to route its own puts and tokens to them (a base
subscribing to ``FLEET/**`` must reach a robot's own router for that router to forward the robot's keys)."""
RECEIVE = [*RECEIVE_DATA, *RECEIVE_DECLARATIONS]

BASE_IDENTITY = "base"
MONITOR_IDENTITY = "monitor"
OPERATOR_IDENTITY = "operator"
ROUTER_IDENTITY = "router"


@dataclass(frozen=True)
class RobotIdentity:
    """One robot as the policy sees it: its name (certificate CN), ROS namespace and ROS domain.

    ``namespace`` is the ROS namespace of its topics (default: the name); ``""`` for a robot whose topics are
    not namespaced (then its ROS domain must be its own: every key of the domain is the robot's).
    """

    name: str
    domain_id: int = 0
    namespace: str | None = None

    @property
    def ns(self) -> str:
        return (self.name if self.namespace is None else self.namespace).strip("/")

    def ros_keys(self) -> list[str]:
        """Key expressions of this robot's ROS side: zenoh-bridge-ros2dds keys and rmw_zenoh data keys."""
        if not self.ns:
            return [f"{self.name}/**", f"{self.domain_id}/**"]
        return [f"{self.ns}/**", f"{self.domain_id}/{self.ns}/**"]

    def graph_tokens(self) -> list[str]:
        """rmw_zenoh liveliness tokens of entities in this robot's namespace (any session, node, entity, enclave)."""
        if not self.ns:
            return [f"@ros2_lv/{self.domain_id}/**"]
        mangled = "%" + self.ns.replace("/", "%")
        return [f"@ros2_lv/{self.domain_id}/*/*/*/*/*/{mangled}/**"]


def _rule(
    rule_id: str, flows: list[str], messages: list[str], key_exprs: list[str], permission: str = "allow"
) -> dict[str, Any]:
    return {"id": rule_id, "permission": permission, "flows": flows, "messages": messages, "key_exprs": key_exprs}


def fleet_policy(
    fleet: str,
    robots: Sequence[RobotIdentity],
    base: Sequence[str] = (BASE_IDENTITY,),
    monitors: Sequence[str] = (MONITOR_IDENTITY,),
    operators: Sequence[str] = (OPERATOR_IDENTITY,),
    routers: Sequence[str] = (),
) -> dict[str, Any]:
    """The ``access_control`` section of the base router for ``fleet`` (see the module docstring).

    ``routers``: the identities of the fleet's routers when there are several, linked to each other (each router's
    policy lets the others carry everything: what comes over a link was judged by the router it entered at)."""
    names = [r.name for r in robots]
    clash = sorted(set(names) & (set(base) | set(monitors) | set(operators) | {ROUTER_IDENTITY, *routers}))
    if clash or len(set(names)) != len(names):
        raise ValueError(
            f"identities must be distinct (robots {names}, base {list(base)}, monitors {list(monitors)}, "
            f"operators {list(operators)})"
        )
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    domains = sorted({r.domain_id for r in robots})
    for r in robots:
        own = [f"{fleet}/{r.name}/**", *r.ros_keys()]
        needs = [f"{fleet}/{r.name}/**", keys.all_rel_out(fleet), keys.all_rel_near(fleet), keys.ops(fleet),
                 keys.all_alive(fleet), *r.ros_keys()]  # fmt: skip
        ids = [f"{r.name}: publish own keys", f"{r.name}: own graph tokens", f"{r.name}: subscribe",
               f"{r.name}: receive", f"{r.name}: routes"]  # fmt: skip
        rules += [
            _rule(ids[0], ["ingress"], PUBLISH, own),
            _rule(ids[1], ["ingress"], ["liveliness_token"], [f"{fleet}/{r.name}/**", *r.graph_tokens()]),
            _rule(ids[2], ["ingress"], DECLARE, [*needs, f"@ros2_lv/{r.domain_id}/**"]),
            _rule(ids[3], ["egress"], RECEIVE_DATA, [*needs, f"@ros2_lv/{r.domain_id}/**"]),
            _rule(
                ids[4], ["egress"], RECEIVE_DECLARATIONS, [f"{fleet}/**", *r.ros_keys(), f"@ros2_lv/{r.domain_id}/**"]
            ),
        ]
        subjects.append({"id": f"robot {r.name}", "cert_common_names": [r.name]})
        policies.append({"id": f"robot {r.name}", "rules": ids, "subjects": [f"robot {r.name}"]})
    everything = ["**", *(f"@ros2_lv/{d}/**" for d in domains or [0])]
    if base:
        rules += [
            _rule("base: everything", ["ingress", "egress"], EVERY_MESSAGE, everything),
            _rule("base: not the operator's", ["ingress"], PUBLISH, [keys.ops(fleet)], permission="deny"),
        ]
        subjects.append({"id": "base", "cert_common_names": list(base)})
        policies.append({"id": "base", "rules": ["base: everything", "base: not the operator's"], "subjects": ["base"]})
    if operators:
        rules += [
            _rule("operator: publish", ["ingress"], [*PUBLISH, "liveliness_token"], [keys.ops(fleet)]),
            _rule("operator: subscribe", ["ingress"], DECLARE, everything),
            _rule("operator: receive", ["egress"], RECEIVE, everything),
        ]
        subjects.append({"id": "operator", "cert_common_names": list(operators)})
        ops_rules = ["operator: publish", "operator: subscribe", "operator: receive"]
        policies.append({"id": "operator", "rules": ops_rules, "subjects": ["operator"]})
    if monitors:
        rules += [
            _rule("monitor: subscribe", ["ingress"], DECLARE, everything),
            _rule("monitor: receive", ["egress"], RECEIVE, everything),
        ]
        subjects.append({"id": "monitor", "cert_common_names": list(monitors)})
        policies.append({"id": "monitor", "rules": ["monitor: subscribe", "monitor: receive"], "subjects": ["monitor"]})
    if routers:
        rules.append(_rule("routers: everything", ["ingress", "egress"], EVERY_MESSAGE, everything))
        subjects.append({"id": "routers", "cert_common_names": list(routers)})
        policies.append({"id": "routers", "rules": ["routers: everything"], "subjects": ["routers"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}
