"""Key expressions: the layout, the types they carry, and where an agent listens."""

from __future__ import annotations

from agent import codec, keys


def test_ros_keys_are_those_of_zenoh_bridge_ros2dds() -> None:
    assert keys.cmd_vel("tb3_0") == "tb3_0/cmd_vel"
    assert keys.odom("tb3_0") == "tb3_0/odom"


def test_fleet_keys() -> None:
    assert keys.pose("sq", "tb3_1") == "sq/tb3_1/pose"
    assert keys.command("sq", "tb3_1") == "sq/tb3_1/u"
    assert keys.rel_out("sq", "tb3_1") == "sq/tb3_1/rel/out"
    assert keys.rel_in("sq", "tb3_1", "tb3_0") == "sq/tb3_1/rel/in/tb3_0"
    assert keys.neighbour_source("sq", "tb3_1", "tb3_0", emulated=True) == "sq/tb3_1/rel/in/tb3_0"
    assert keys.neighbour_source("sq", "tb3_1", "tb3_0", emulated=False) == "sq/tb3_0/rel/out"
    assert keys.sender_of_rel_out("sq/tb3_4/rel/out") == "tb3_4"
    assert keys.sender_of_rel_out("sq/tb3_4/rel/in/tb3_0") is None
    assert keys.rel_near("sq", "tb3_4", (-2, 3)) == "sq/tb3_4/rel/near/-2/3"
    assert keys.near_cell("sq", (-2, 3)) == "sq/*/rel/near/-2/3"
    assert keys.sender_of_relative("sq/tb3_4/rel/near/-2/3") == "tb3_4"
    assert keys.sender_of_relative("sq/tb3_4/rel/near/-2") is None


def test_typename_for_every_key() -> None:
    f, r = "sq", "tb3_0"
    assert keys.typename_for(keys.odom(r)) == codec.ODOMETRY
    assert keys.typename_for(keys.cmd_vel(r), codec.TWIST) == codec.TWIST
    assert keys.typename_for(keys.pose(f, r)) == codec.ControlPoint.TYPENAME
    assert keys.typename_for(keys.command(f, r)) == codec.ControlVelocity.TYPENAME
    assert keys.typename_for(keys.rel_out(f, r)) == codec.RelativePosition.TYPENAME
    assert keys.typename_for(keys.rel_in(f, r, "tb3_1")) == codec.RelativePosition.TYPENAME
    assert keys.typename_for(keys.rel_near(f, r, (0, -1))) == codec.RelativePosition.TYPENAME
    assert keys.typename_for(keys.agent_status(f, r)) == codec.AgentStatus.TYPENAME
    assert keys.typename_for(keys.bridge_status(f, r)) == codec.BridgeStatus.TYPENAME
    assert keys.typename_for(keys.network_status(f)) == codec.NetworkStatus.TYPENAME
    assert keys.typename_for(keys.shape(f)) == codec.FormationShape.TYPENAME == "triform_msgs/msg/FormationShape"
    assert keys.typename_for("sq/tb3_0/whatever") is None
    assert keys.typename_for(keys.agent_alive(f, r)) is None
