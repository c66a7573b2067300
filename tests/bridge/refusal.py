"""What every backend's link must do when the robot reads another cmd_vel type than the fleet file says."""

from __future__ import annotations

from bridge.link import RobotLink, VelocityCommand
from tests.loopback import must_happen


def assert_refuses_to_drive(link: RobotLink, theirs: str, configured: str, commands: int, what: str) -> None:
    """``link`` judged the robot's reader (``what``: how it learns of it), says why in one line, and of
    ``commands`` commands sent none."""
    stats = link.stats
    must_happen(lambda: stats.cmd_vel_refusal is not None, what=what)
    assert stats.cmd_vel_refusal == (
        f"the robot subscribes cmd_vel as {theirs} but the fleet file says {configured} (set cmd_vel: {theirs} or auto)"
    )
    for _ in range(commands):
        link.send_velocity(VelocityCommand(0.1, 0.5))
    assert (stats.cmd_refused, stats.cmd_sent) == (commands, 0)
