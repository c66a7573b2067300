"""Every Zenoh key expression of the fleet, in one place.

``FLEET`` is the fleet's name (the fleet file's ``name``), ``ROBOT`` and ``SENDER`` are robot names
(``tb3_0``). Every payload is CDR (see :mod:`agent.codec`); the message type of each key is in
:func:`typename_for`.

========================================  ======================  ===============================================
key                                       type                    who publishes -> who subscribes
========================================  ======================  ===============================================
``ROBOT/odom``                            nav_msgs/Odometry       robot (turtlebot3_node behind
                                                                  zenoh-bridge-ros2dds, or simfleet) -> bridge
``ROBOT/cmd_vel``                         Twist | TwistStamped    bridge -> robot
``FLEET/ROBOT/pose``                      ControlPoint            bridge -> its own agent (a local key)
``FLEET/ROBOT/u``                         ControlVelocity         agent -> its own bridge (a local key)
``FLEET/ROBOT/rel/out``                   RelativePosition        agent -> the network (its neighbours)
``FLEET/ROBOT/rel/in/SENDER``             RelativePosition        network emulator -> agent ROBOT (simulation)
``FLEET/ROBOT/rel/near/CX/CY``            RelativePosition        agent -> the agents listening on its grid cell
                                                                  (proximity by region, :mod:`agent.region`)
``FLEET/ROBOT/status``                    AgentStatus             agent -> anyone watching
``FLEET/ROBOT/bridge/status``             BridgeStatus            bridge -> anyone watching
``FLEET/_sim/network``                    NetworkStatus           network emulator -> anyone watching
``FLEET/ROBOT/alive/agent``               liveliness token        agent (presence)
``FLEET/ROBOT/alive/bridge``              liveliness token        bridge (presence) -> its guard, anyone watching
``FLEET/ROBOT/alive/guard``               liveliness token        guard (presence)
``FLEET/_sim/alive/sim``                  liveliness token        simulated fleet (presence)
``FLEET/_ops/**``                         operator commands       operator (``triform fleet stop`` ...) -> every robot
``FLEET/_ops/leader``                     LeaderVelocity          operator (``triform fleet move``) -> every agent
``FLEET/_ops/estop``                      OperatorCommand         operator (``fleet stop|resume``) -> every bridge
``FLEET/_ops/stop_channel``               liveliness token        ``triform router --fleet`` -> every bridge
``FLEET/_ops/shape``                      FormationShape          operator (``fleet shape``) -> every agent; kept
                                                                  by ``triform router --fleet`` (a queryable)
========================================  ======================  ===============================================

The ROS keys are exactly those of a TurtleBot3 launched in namespace ``ROBOT`` behind zenoh-bridge-ros2dds
(``/tb3_0/cmd_vel`` <-> ``tb3_0/cmd_vel``), so the bridge cannot tell a simulated robot from a real one.

Neighbour messages: an agent always *publishes* on its own ``rel/out``. Where it *listens* depends on
the fleet file's ``network.emulated``: in simulation each agent listens on ``FLEET/ROBOT/rel/in/SENDER``
for each configured neighbour and the emulator relays ``rel/out`` there (with loss, latency, ...); on real
robots an agent listens straight on each neighbour's ``FLEET/SENDER/rel/out``. With the safety filter off an agent
subscribes only to keys naming its configured neighbours. With it on (the default) it hears every robot of its fleet
that comes near: it listens on ``FLEET/ROBOT/rel/in/*`` (the emulator relays each robot within range, neighbour or
not) or on ``FLEET/*/rel/out``, and names each sender by the key (:func:`sender_of_relative`). By region
(``network.proximity: cells``, real robots' layout only) it listens on its neighbours' ``rel/out`` and on the grid
cells near it instead (``FLEET/*/rel/near/CX/CY``, :func:`near_cell`), where every agent also puts its own.
"""

from __future__ import annotations

from agent.codec import (
    ODOMETRY,
    AgentStatus,
    BridgeStatus,
    ControlPoint,
    ControlVelocity,
    FormationShape,
    LeaderVelocity,
    NetworkStatus,
    OperatorCommand,
    RelativePosition,
)

SIM = "_sim"
OPS = "_ops"
"""The operator's channel (stop, resume, reshape, move); ``_`` keeps it apart from every robot name."""
_LOCAL_TYPES = {"pose": ControlPoint.TYPENAME, "u": ControlVelocity.TYPENAME, "status": AgentStatus.TYPENAME}


def odom(robot: str) -> str:
    return f"{robot}/odom"


def cmd_vel(robot: str) -> str:
    return f"{robot}/cmd_vel"


def pose(fleet: str, robot: str) -> str:
    return f"{fleet}/{robot}/pose"


def command(fleet: str, robot: str) -> str:
    return f"{fleet}/{robot}/u"


def rel_out(fleet: str, robot: str) -> str:
    return f"{fleet}/{robot}/rel/out"


def rel_in(fleet: str, robot: str, sender: str) -> str:
    return f"{fleet}/{robot}/rel/in/{sender}"


def neighbour_source(fleet: str, robot: str, sender: str, emulated: bool) -> str:
    """Where ``robot``'s agent listens for ``sender``: the emulator's relay, or the sender's own key."""
    return rel_in(fleet, robot, sender) if emulated else rel_out(fleet, sender)


def relative_sources(
    fleet: str, robot: str, neighbours: tuple[str, ...], emulated: bool, near: bool, cells: bool = False
) -> list[str]:
    """Every key ``robot``'s agent listens on for relative positions at all times: its neighbours'
    (:func:`neighbour_source`), or with ``near`` (the safety filter on) one pattern that takes in every robot of the
    fleet as well, unless by region (``cells``; never through the emulator, :meth:`agent.fleetfile.Fleet.region`),
    where the cells near it come and go (:func:`near_cell`) and only the neighbours' keys stay."""
    if not near or cells:
        return [neighbour_source(fleet, robot, n, emulated) for n in neighbours]
    return [f"{fleet}/{robot}/rel/in/*" if emulated else all_rel_out(fleet)]


def rel_near(fleet: str, robot: str, cell: tuple[int, int]) -> str:
    """``robot``'s relative position under the grid cell its control point is in (:func:`agent.region.cell_of`)."""
    return f"{fleet}/{robot}/rel/near/{cell[0]}/{cell[1]}"


def near_cell(fleet: str, cell: tuple[int, int]) -> str:
    """Every robot's relative position put under ``cell``."""
    return f"{fleet}/*/rel/near/{cell[0]}/{cell[1]}"


def all_rel_near(fleet: str) -> str:
    """Every robot's relative position under every cell (what an agent listening by region may subscribe to)."""
    return f"{fleet}/*/rel/near/**"


def sender_of_relative(key: str) -> str | None:
    """``SENDER`` of a ``FLEET/ROBOT/rel/in/SENDER`` key, ``ROBOT`` of a ``FLEET/ROBOT/rel/out`` or
    ``FLEET/ROBOT/rel/near/CX/CY`` key, else ``None``."""
    parts = key.split("/")
    if len(parts) == 5 and parts[2:4] == ["rel", "in"]:
        return parts[4]
    if len(parts) == 6 and parts[2:4] == ["rel", "near"]:
        return parts[1]
    return sender_of_rel_out(key)


def agent_status(fleet: str, robot: str) -> str:
    return f"{fleet}/{robot}/status"


def bridge_status(fleet: str, robot: str) -> str:
    return f"{fleet}/{robot}/bridge/status"


def network_status(fleet: str) -> str:
    return f"{fleet}/{SIM}/network"


def agent_alive(fleet: str, robot: str) -> str:
    return f"{fleet}/{robot}/alive/agent"


def bridge_alive(fleet: str, robot: str) -> str:
    return f"{fleet}/{robot}/alive/bridge"


def guard_alive(fleet: str, robot: str) -> str:
    return f"{fleet}/{robot}/alive/guard"


def sim_alive(fleet: str) -> str:
    return f"{fleet}/{SIM}/alive/sim"


def ops(fleet: str) -> str:
    """Every key of the operator's channel."""
    return f"{fleet}/{OPS}/**"


def leader(fleet: str) -> str:
    """The virtual leader's velocity (:class:`~agent.codec.LeaderVelocity`) a moving formation follows."""
    return f"{fleet}/{OPS}/leader"


def operator_command(fleet: str) -> str:
    """The operator's stop and resume (:class:`~agent.codec.OperatorCommand`)."""
    return f"{fleet}/{OPS}/estop"


def shape(fleet: str) -> str:
    """The operator's formation (:class:`~agent.codec.FormationShape`), put by ``triform fleet shape`` and answered
    to queries by ``triform router --fleet`` (so an agent that starts later learns the current version)."""
    return f"{fleet}/{OPS}/shape"


def stop_channel(fleet: str) -> str:
    """The stop channel's liveliness token: a bridge that cannot hear it cannot be stopped, so it stops."""
    return f"{fleet}/{OPS}/stop_channel"


def all_rel_out(fleet: str) -> str:
    """Every agent's outgoing relative position (what the emulator relays)."""
    return f"{fleet}/*/rel/out"


def all_fleet(fleet: str) -> str:
    """Every fleet key (what a recorder or monitor subscribes to)."""
    return f"{fleet}/**"


def all_alive(fleet: str) -> str:
    return f"{fleet}/*/alive/*"


def typename_for(key: str, cmd_vel_typename: str | None = None) -> str | None:
    """The ROS type name carried on ``key`` (``None`` for a key that is none of the fleet's).

    ``cmd_vel`` keys carry Twist or TwistStamped per robot, so their type must be given.
    """
    parts = key.split("/")
    if len(parts) == 2 and parts[1] == "odom":
        return ODOMETRY
    if len(parts) == 2 and parts[1] == "cmd_vel":
        return cmd_vel_typename
    if len(parts) == 3 and parts[1] == SIM and parts[2] == "network":
        return NetworkStatus.TYPENAME
    if len(parts) == 3 and parts[1] == OPS and parts[2] == "leader":
        return LeaderVelocity.TYPENAME
    if len(parts) == 3 and parts[1] == OPS and parts[2] == "estop":
        return OperatorCommand.TYPENAME
    if len(parts) == 3 and parts[1] == OPS and parts[2] == "shape":
        return FormationShape.TYPENAME
    if len(parts) == 3 and parts[2] in _LOCAL_TYPES:
        return _LOCAL_TYPES[parts[2]]
    if len(parts) == 4 and parts[2:] == ["rel", "out"]:
        return RelativePosition.TYPENAME
    if len(parts) == 4 and parts[2:] == ["bridge", "status"]:
        return BridgeStatus.TYPENAME
    if len(parts) == 5 and parts[2:4] == ["rel", "in"]:
        return RelativePosition.TYPENAME
    if len(parts) == 6 and parts[2:4] == ["rel", "near"]:
        return RelativePosition.TYPENAME
    return None


def sender_of_rel_out(key: str) -> str | None:
    """``ROBOT`` of a ``FLEET/ROBOT/rel/out`` key, else ``None``."""
    parts = key.split("/")
    if len(parts) == 4 and parts[2:] == ["rel", "out"]:
        return parts[1]
    return None
