"""The fleet inventory (``deploy/inventory.example.yaml``) and the per-machine configuration rendered from it.

An inventory names the base station and each robot: its host, ROS 2 distro (Humble: ``Twist``; Jazzy:
``TwistStamped``), model, how the bridge reaches it (``backend``), its ROS domain and where its agent and
bridge run (``runs: robot`` with triform installed on the robot, or ``runs: base`` on the base station), and
whether they run as one process (``together``: ``triform-robot@NAME`` instead of ``triform-bridge@`` and
``triform-agent@``; the robot's certificate already covers the keys of both).
:func:`render` writes, under an output folder:

- ``base/``: ``fleet.yaml`` (TLS with the router's and the base's certificates, the access-control policy of
  :func:`bridge.security.fleet_policy`), ``operator.yaml`` (the operator's certificate: ``triform fleet stop
  --fleet base/operator.yaml``), ``router.json5`` (the same router for ``zenohd``), ``triform.env``
  and ``units.txt`` (the systemd units to enable there);
- ``<robot>/``: ``fleet.yaml`` when the robot runs its agent and bridge (``dds``: to the base with the robot's
  own certificate; ``ros2dds`` and ``rmw_zenoh``: to the robot's own router on loopback, which holds that
  certificate, so the bridge can still stop the robot when the base is lost),
  ``zenoh-bridge-ros2dds.json5`` (``ros2dds``) or ``rmw_zenohd.json5`` (``rmw_zenoh``), ``triform.env``,
  ``units.txt`` and ``BRINGUP.md``, the exact bring-up commands for that robot;
- ``<site>/``, for each further router of a fleet spread over several machines (``sites``: a second room, a
  second base station): ``router.json5`` (its router, with its own certificate, linked to the routers before it as
  ``site_links`` says, the same access control), ``fleet.yaml`` (the site station's processes, on its router with
  the site's certificate), ``triform.env`` and ``units.txt``; a robot with ``site: NAME`` joins that router (its
  own router links there, its off-robot processes run on that station);
- ``make-certs.sh``: the one command that makes the fleet CA and every certificate the inventory needs.

Every Zenoh configuration is made by :func:`agent.zconfig.config_dict` (the one place), as JSON (valid JSON5).
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from agent.codec import NAME_RE
from agent.defaults import RobotModel, repeated
from agent.errors import ConfigError
from agent.files import pydantic_problems, read_yaml
from agent.fleetfile import Fleet, build_fleet, load_fleet
from agent.zconfig import TlsSettings, config_dict
from bridge.ddsconfig import LOOPBACK_XML
from bridge.rosnames import MAX_DOMAIN_ID
from bridge.security import (
    BASE_IDENTITY,
    MONITOR_IDENTITY,
    OPERATOR_IDENTITY,
    ROUTER_IDENTITY,
    RobotIdentity,
    fleet_policy,
)

Distro = Literal["humble", "jazzy"]
RESERVED = (BASE_IDENTITY, MONITOR_IDENTITY, OPERATOR_IDENTITY, ROUTER_IDENTITY)
ROLES = ("bridge", "guard", "agent")
"""The triform units of each robot, where its agent and bridge run (the guard always beside the bridge)."""
TOGETHER_ROLES = ("robot", "guard")
"""The same for a robot with ``together``: its agent and bridge in one unit (``triform robot``), then its guard."""
CMD_VEL_OF: dict[str, Literal["Twist", "TwistStamped"]] = {"humble": "Twist", "jazzy": "TwistStamped"}


Host = Annotated[
    str,
    Field(
        min_length=1,
        max_length=253,
        pattern=r"^[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?$",
        description="a host name or an IPv4 address (letters, digits, dots and hyphens)",
    ),
]


class BaseStation(BaseModel):
    """The base station: the name or address robots use to reach its router (it must be in the router's
    certificate), and the router's port."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    host: Host
    port: int = Field(default=7447, gt=0, lt=65536)


def usable_name(v: str, kind: str, example: str) -> str:
    """``v`` if it can name a robot or site (an identity of the fleet's certificates), else ``ValueError``."""
    if not NAME_RE.match(v) or v in RESERVED:
        raise ValueError(f"{v!r} is not a usable {kind} name (like {example}; not base, monitor, operator or router)")
    return v


class Site(BaseStation):
    """A further machine with a router of the fleet: its name (its station's certificate; its router's is
    ``router-NAME``), the host name or address robots and the other routers use to reach it, the router's port."""

    name: str

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        return usable_name(v, "site", "lab2")

    @property
    def router_identity(self) -> str:
        return f"{ROUTER_IDENTITY}-{self.name}"


class Paths(BaseModel):
    """Where things live on every machine (the same layout on the base and on each robot)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    config: str = "/etc/triform"
    certs: str = "/etc/triform/certs"
    triform: str = "/opt/triform/bin/triform"
    zenoh_bridge_ros2dds: str = "/usr/bin/zenoh-bridge-ros2dds"


class InventoryRobot(BaseModel):
    """One robot of the inventory (see the module docstring)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    name: str
    host: Host
    distro: Distro
    model: RobotModel = "waffle_pi"
    backend: Literal["ros2dds", "rmw_zenoh", "dds"] = "ros2dds"
    ros_domain_id: int = Field(default=0, ge=0, le=MAX_DOMAIN_ID)
    runs: Literal["robot", "base"] = "base"
    local_port: int = Field(
        default=7447,
        gt=0,
        lt=65536,
        description="loopback port of the robot's own Zenoh router (zenoh-bridge-ros2dds or rmw_zenohd); with "
        "runs: robot the robot's agent and bridge connect there, so the bridge still reaches the robot when the base "
        "is lost",
    )
    site: str | None = Field(
        default=None, description="the site (of sites) whose router this robot joins; none: the base station's"
    )
    together: bool = Field(
        default=False,
        description="its agent and bridge as one process on one Zenoh session (triform robot, triform-robot@): the "
        "control point and command do not cross the router",
    )

    @property
    def roles(self) -> tuple[str, ...]:
        """Its triform units' roles (``triform-ROLE@NAME``), in the order they start."""
        return TOGETHER_ROLES if self.together else ROLES

    @property
    def on_zenoh(self) -> bool:
        """The robot's ROS side is reached through a Zenoh router (``ros2dds`` or ``rmw_zenoh``), not plain DDS."""
        return self.backend in ("ros2dds", "rmw_zenoh")

    @property
    def local_link(self) -> bool:
        """The agent and bridge run on the robot next to its own Zenoh router (``ros2dds`` or ``rmw_zenoh``)."""
        return self.runs == "robot" and self.on_zenoh

    def loopback(self) -> list[str]:
        """The endpoints of the robot's own router: its loopback only, so nothing on the LAN reaches it."""
        return [f"tcp/127.0.0.1:{self.local_port}", f"tcp/[::1]:{self.local_port}"]

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        return usable_name(v, "robot", "tb3_0")


class Inventory(BaseModel):
    """The inventory file as written: the fleet file it deploys, the base station, paths, robots."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    fleet: str = Field(description="the fleet file (formation, start poses, control); robots are matched by name")
    base: BaseStation
    paths: Paths = Paths()
    sites: list[Site] = Field(default_factory=list, description="further routers, one per machine (see the module)")
    site_links: Literal["chain", "mesh"] = Field(
        default="chain", description="chain: each site's router links to the one before (the base first); mesh: to all"
    )
    robots: list[InventoryRobot]

    @model_validator(mode="after")
    def _unique(self) -> Inventory:
        dup = repeated(r.name for r in self.robots)
        if dup:
            raise ValueError(f"robots: names must be unique, repeated: {', '.join(dup)}")
        dup = repeated([*(x.name for x in self.sites), *(r.name for r in self.robots)])
        if dup:
            raise ValueError(
                f"sites: names must differ from each other and from the robots', repeated: {', '.join(dup)}"
            )
        known = {x.name for x in self.sites}
        stray = sorted({r.site for r in self.robots if r.site is not None and r.site not in known})
        if stray:
            raise ValueError(
                f"robots: site {', '.join(stray)} is not one of sites ({', '.join(sorted(known)) or 'none'})"
            )
        return self

    def site(self, name: str | None) -> Site | None:
        return None if name is None else next(x for x in self.sites if x.name == name)

    def router_endpoint(self, site: str | None) -> str:
        """The endpoint of the base station's router (``None``) or of a site's."""
        x = self.site(site)
        return f"tls/{self.base.host}:{self.base.port}" if x is None else f"tls/{x.host}:{x.port}"

    def links(self, site: Site) -> list[str]:
        """The routers ``site``'s router connects to: the one before it (``chain``; the base first) or all before."""
        order: list[str | None] = [None, *(x.name for x in self.sites)]
        k = order.index(site.name)
        return [self.router_endpoint(o) for o in (order[:k] if self.site_links == "mesh" else order[k - 1 : k])]


def load_inventory(path: Path) -> tuple[Inventory, Fleet]:
    """The inventory and its fleet (robots' backend, cmd_vel, model and domain taken from the inventory)."""
    data = read_yaml(path, ConfigError)
    try:
        inv = Inventory.model_validate(data)
    except ValidationError as err:
        raise ConfigError(str(path), pydantic_problems(err)) from None
    fleet_path = Path(inv.fleet)
    if not fleet_path.is_absolute() and (path.parent / fleet_path).is_file():
        fleet_path = path.parent / fleet_path
    try:
        fleet = load_fleet(str(fleet_path))
    except ConfigError as err:
        raise ConfigError(str(path), [f"fleet: {line}" for line in str(err).splitlines()]) from None
    names = {r.name for r in inv.robots}
    if names != set(fleet.robot_names):
        raise ConfigError(
            str(path),
            [f"robots: {sorted(names)} in the inventory, {fleet.robot_names} in the fleet file {fleet.source}"],
        )
    return inv, deployed_fleet(inv, fleet)


def deployed_fleet(inv: Inventory, fleet: Fleet) -> Fleet:
    """``fleet`` as deployed: each robot's backend, cmd_vel, model and domain from ``inv``; agents talk directly."""
    data = fleet.as_data()
    by_name = {r.name: r for r in inv.robots}
    for entry in data["robots"]:
        r = by_name[entry["name"]]
        entry.update(
            backend=r.backend, cmd_vel=CMD_VEL_OF[r.distro], model=r.model, ros_domain_id=r.ros_domain_id
        )  # fmt: skip
        if r.backend == "rmw_zenoh" and r.distro == "humble":  # Humble's rmw_zenoh (0.1.x) has no type hashes
            entry["rmw_zenoh"] = {**entry.get("rmw_zenoh", {}), "type_hash": "none"}
    data["network"]["emulated"] = False
    data["ops"]["stop_channel"] = True  # the base's triform-router holds the stop channel's token
    data["zenoh"] = {"router": [f"tls/{inv.base.host}:{inv.base.port}"], "mode": "client"}
    return build_fleet(data, f"{fleet.source} (deployed)")


def _tls(inv: Inventory, identity: str, listen: bool, router: str = ROUTER_IDENTITY) -> TlsSettings:
    certs = Path(inv.paths.certs)
    return TlsSettings(
        root_ca_certificate=certs / "ca.pem",
        listen_certificate=certs / f"{router}.pem" if listen else None,
        listen_private_key=certs / f"{router}.key" if listen else None,
        connect_certificate=certs / f"{identity}.pem",
        connect_private_key=certs / f"{identity}.key",
        enable_mtls=True,
    )


def policy(inv: Inventory, fleet: Fleet) -> dict[str, Any]:
    robots = [RobotIdentity(r.name, r.ros_domain_id) for r in inv.robots]
    if not inv.sites:
        return fleet_policy(fleet.name, robots)
    stations = (BASE_IDENTITY, *(x.name for x in inv.sites))
    routers = (ROUTER_IDENTITY, *(x.router_identity for x in inv.sites))
    return fleet_policy(fleet.name, robots, base=stations, routers=routers)


def _fleet_yaml(
    fleet: Fleet, tls: TlsSettings | None, access_control: dict[str, Any] | None, router: list[str] | None = None
) -> str:
    """The fleet file of one machine: the base router over TLS with ``tls``, or (``router``) a local router."""
    data = fleet.as_data()
    if router is not None:
        data["zenoh"] = {"router": router, "mode": "client"}
    if tls is not None:
        data["zenoh"]["tls"] = tls.model_dump(mode="json", exclude_none=True)
    if access_control is not None:
        data["zenoh"]["access_control"] = access_control
    return "# Rendered by `triform deploy render`; edit the inventory, not this file.\n" + yaml.safe_dump(
        data, sort_keys=False
    )


def _json(cfg: dict[str, Any]) -> str:
    return json.dumps(cfg, indent=2) + "\n"


def _env(values: dict[str, str]) -> str:
    lines = ["# Rendered by `triform deploy render`: the environment of this machine's triform units."]
    lines += [f"{k}={shlex.quote(v)}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def robot_zenoh_config(
    inv: Inventory, r: InventoryRobot, pose_topic: str | None = None
) -> tuple[str, dict[str, Any]] | None:
    """The Zenoh configuration of the robot's own ROS-side bridge (file name, JSON), if its backend has one.

    ``ros2dds``: zenoh-bridge-ros2dds connected to the base router over TLS with the robot's certificate, DDS
    kept on the robot (``ros_localhost_only``), only ``odom`` and ``cmd_vel`` routed (and ``pose_topic``, the robot's
    map-frame pose source relative to its namespace, e.g. ``/amcl_pose``), and the robot's topics
    namespaced on the Zenoh side (``namespace``: the robot runs turtlebot3 without a namespace). A client of the
    base when the robot's agent and bridge run on the base; with ``runs: robot`` a router listening on the robot's
    loopback, where they connect.
    ``rmw_zenoh``: the robot's rmw_zenoh router, listening on the robot's loopback only (nothing on the LAN can
    reach the robot's ROS graph but through the base router's access control) and connected to the base.
    """
    base = [inv.router_endpoint(r.site)]
    tls = _tls(inv, r.name, listen=False)
    if r.backend == "ros2dds":
        if r.local_link:
            cfg = config_dict("router", connect=base, listen=r.loopback(), tls=tls)
        else:
            cfg = config_dict("client", connect=base, tls=tls)
        cfg["plugins"] = {
            "ros2dds": {
                "namespace": f"/{r.name}",
                "domain": r.ros_domain_id,
                "ros_localhost_only": True,
                "nodename": "zenoh_bridge_ros2dds",
                "allow": {"publishers": ["/odom", *([pose_topic] if pose_topic else [])], "subscribers": ["/cmd_vel"]},
            }
        }
        return "zenoh-bridge-ros2dds.json5", cfg
    if r.backend == "rmw_zenoh":
        cfg = config_dict("router", connect=base, listen=r.loopback(), tls=tls)
        return "rmw_zenohd.json5", cfg
    return None


def unguarded(inv: Inventory) -> list[str]:
    """One line per robot that nothing can stop if the router between it and its bridge is lost: a Zenoh backend
    (``ros2dds``, ``rmw_zenoh``) with ``runs: base``, where every command, the zero included, crosses that router
    (docs/runtime.md, Process deaths)."""
    return [
        f"{r.name}: {r.backend} with runs: base keeps its last command if the {r.site or 'base'} router or the "
        "network to it is lost; runs: robot (or the dds backend) stops it"
        for r in inv.robots
        if r.runs == "base" and r.on_zenoh
    ]


def render(inv: Inventory, fleet: Fleet, out: Path) -> list[Path]:
    """Write every machine's configuration under ``out`` (see the module docstring); the files written."""
    written: list[Path] = []

    def write(rel: str, text: str) -> None:
        path = out / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        written.append(path)

    p = inv.paths
    acl = policy(inv, fleet)
    fleet_file = f"{p.config}/fleet.yaml"
    write("base/fleet.yaml", _fleet_yaml(fleet, _tls(inv, BASE_IDENTITY, listen=True), acl))
    write("base/operator.yaml", _fleet_yaml(fleet, _tls(inv, OPERATOR_IDENTITY, listen=False), None))
    router_cfg = config_dict(
        "router", listen=[f"tls/0.0.0.0:{inv.base.port}"], tls=_tls(inv, BASE_IDENTITY, listen=True),
        access_control=acl,
    )  # fmt: skip
    write("base/router.json5", _json(router_cfg))
    write("base/triform.env", _env({"TRIFORM": p.triform, "TRIFORM_FLEET": fleet_file}))
    on_base = [r for r in inv.robots if r.runs == "base" and r.site is None]
    units = ["triform-router.service"]
    units += [f"triform-{role}@{r.name}.service" for r in on_base for role in r.roles]
    write("base/units.txt", "\n".join(units) + "\n")
    for r in inv.robots:
        env = {"TRIFORM": p.triform, "TRIFORM_FLEET": fleet_file, "ROS_DOMAIN_ID": str(r.ros_domain_id)}
        robot_units: list[str] = []
        if r.runs == "robot":
            if r.local_link:  # through the robot's own router, which holds the robot's certificate
                write(f"{r.name}/fleet.yaml", _fleet_yaml(fleet, None, None, router=r.loopback()[:1]))
            else:
                site = None if r.site is None else [inv.router_endpoint(r.site)]
                write(f"{r.name}/fleet.yaml", _fleet_yaml(fleet, _tls(inv, r.name, listen=False), None, router=site))
            robot_units += [f"triform-{role}@{r.name}.service" for role in r.roles]
            if r.backend == "dds":
                env["CYCLONEDDS_URI"] = LOOPBACK_XML
        pose = fleet.pose(r.name)
        zc = robot_zenoh_config(inv, r, None if pose.topic is None else pose.resolved_topic(""))
        if zc is not None:
            name, cfg = zc
            write(f"{r.name}/{name}", _json(cfg))
            if r.backend == "ros2dds":
                env["ROS_DISTRO"] = r.distro  # else the bridge takes the robot for Iron and later (type hashes)
                env["ZENOH_BRIDGE_ROS2DDS"] = p.zenoh_bridge_ros2dds
                env["ZENOH_BRIDGE_CONFIG"] = f"{p.config}/{name}"
                robot_units.insert(0, "triform-ros2dds.service")
        write(f"{r.name}/triform.env", _env(env))
        write(f"{r.name}/units.txt", "\n".join(robot_units) + ("\n" if robot_units else ""))
        write(f"{r.name}/BRINGUP.md", bringup(inv, fleet, r))
    for x in inv.sites:
        written += render_site(inv, fleet, x, out, acl)
    stations = [BASE_IDENTITY, *(x.name for x in inv.sites)]
    identities = " ".join([*stations, MONITOR_IDENTITY, OPERATOR_IDENTITY, *(r.name for r in inv.robots)])
    make = '"${MAKE_CERTS:-deploy/make-certs.sh}" -o "$here/certs"'
    routers = [(ROUTER_IDENTITY, inv.base.host), *((x.router_identity, x.host) for x in inv.sites)]
    write(
        "make-certs.sh",
        "#!/usr/bin/env bash\n# Rendered by `triform deploy render`: the fleet CA and every certificate it needs.\n"
        'set -euo pipefail\nhere=$(cd "$(dirname "$0")" && pwd)\n'
        + "".join(f"{make} -s {shlex.quote('DNS:' + host)} {name}\n" for name, host in routers)
        + f"{make} {identities}\n",
    )
    (out / "make-certs.sh").chmod(0o755)
    return written


def render_site(inv: Inventory, fleet: Fleet, site: Site, out: Path, acl: dict[str, Any]) -> list[Path]:
    """The files of one site's machine (see the module docstring); the files written."""
    p = inv.paths
    files = {
        "router.json5": _json(config_dict(
            "router", connect=inv.links(site), listen=[f"tls/0.0.0.0:{site.port}"],
            tls=_tls(inv, site.router_identity, listen=True, router=site.router_identity), access_control=acl,
        )),
        "fleet.yaml": _fleet_yaml(
            fleet, _tls(inv, site.name, listen=False), None, router=[inv.router_endpoint(site.name)]
        ),
        "triform.env": _env({"TRIFORM": p.triform, "TRIFORM_FLEET": f"{p.config}/fleet.yaml",
                             "TRIFORM_ROUTER_CONFIG": f"{p.config}/router.json5"}),
        "units.txt": "\n".join(["triform-site-router.service", *(
            f"triform-{role}@{r.name}.service" for r in inv.robots if r.runs == "base" and r.site == site.name
            for role in r.roles)]) + "\n",
    }  # fmt: skip
    written = []
    for name, text in files.items():
        path = out / site.name / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        written.append(path)
    return written


def bringup(inv: Inventory, fleet: Fleet, r: InventoryRobot) -> str:
    """The bring-up steps of one robot, as commands (what ``deploy/README.md`` explains in general)."""
    ns = r.name
    jazzy = r.distro == "jazzy"
    station = "base station" if r.site is None else f"{r.site} station"
    lines = [
        f"# {r.name}: TurtleBot3 {r.model}, ROS 2 {r.distro.capitalize()}, backend `{r.backend}`, "
        f"agent and bridge on the {'robot' if r.runs == 'robot' else station}"
        + ("" if r.site is None else f", on the {r.site} router"),
        "",
        f"cmd_vel is `{CMD_VEL_OF[r.distro]}` on {r.distro.capitalize()}; ROS_DOMAIN_ID is {r.ros_domain_id}.",
        "",
        "On the robot:",
        "",
        "```bash",
        f"source /opt/ros/{r.distro}/setup.bash",
        f"export ROS_DOMAIN_ID={r.ros_domain_id} TURTLEBOT3_MODEL={r.model} LDS_MODEL=LDS-02   # or LDS-01",
    ]
    if r.backend == "ros2dds":
        lines += [
            "export ROS_LOCALHOST_ONLY=1" if not jazzy else "export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST",
            "ros2 launch turtlebot3_bringup robot.launch.py   # no namespace: the Zenoh bridge adds it",
            f"zenoh-bridge-ros2dds -c {inv.paths.config}/zenoh-bridge-ros2dds.json5   # or: systemctl start "
            "triform-ros2dds",
        ]
        if r.local_link:
            lines += [f"# zenoh-bridge-ros2dds is this robot's router (loopback port {r.local_port}): start it first"]
    elif r.backend == "rmw_zenoh":
        lines += [
            "export RMW_IMPLEMENTATION=rmw_zenoh_cpp",
            f"export ZENOH_ROUTER_CONFIG_URI={inv.paths.config}/rmw_zenohd.json5",
            "ros2 run rmw_zenoh_cpp rmw_zenohd &   # the robot's router, connected to the base over TLS"
            + (f"; triform's agent and bridge use it (port {r.local_port})" if r.local_link else ""),
            f"ros2 launch turtlebot3_bringup robot.launch.py namespace:={ns}",
        ]
    else:
        if r.runs == "robot":  # the bridge on the robot: DDS never needs to leave it
            lines += ["export ROS_LOCALHOST_ONLY=1" if not jazzy else "export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST"]
        lines += [f"ros2 launch turtlebot3_bringup robot.launch.py namespace:={ns}"]
    lines += ["```", ""]
    where = "the robot" if r.runs == "robot" else "the base station" if r.site is None else f"the {r.site} station"
    lines += [
        f"On {where} (systemd units listed in units.txt):",
        "",
        "```bash",
        f"systemctl enable --now {' '.join(f'triform-{role}@{r.name}' for role in r.roles)}",
        "```",
        "",
        "Check each link from the base station:",
        "",
        "```bash",
        f"triform doctor --fleet {inv.paths.config}/fleet.yaml --robot {r.name}",
        "```",
        "",
    ]
    return "\n".join(lines)
