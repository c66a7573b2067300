"""Only the operator may stop or resume a fleet under the deploy's mutual TLS and access control.

A real Zenoh router with the policy of :func:`bridge.security.fleet_policy` holds the stop channel's token (as
``triform router --fleet`` does); a real :class:`~bridge.cli.BridgeNode` of ``tb3_0`` runs on the robot's own
identity; the operator's, a robot's and the base's sessions each try :class:`~bridge.estop.OperatorChannel`.
"""

from __future__ import annotations

import shutil
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from agent.codec import OPS_RESUME, OPS_STOP
from agent.fleetfile import Fleet, build_fleet, load_fleet
from agent.transport import Transport
from agent.zconfig import build_config
from bridge.cli import BridgeNode
from bridge.estop import OperatorChannel
from bridge.security import RobotIdentity
from tests.deploy.tls import client_tls, fleet_certs, tls_router
from tests.loopback import must_happen

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl")

FLEET = "square"
ROBOTS = [RobotIdentity(f"tb3_{i}", 0) for i in range(4)]
REFUSED_WAIT_S = 3.0
"""How long a refused identity keeps putting its command (every 0.1 s) before it gives up."""


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return fleet_certs(tmp_path_factory.mktemp("certs"), ["tb3_0", "tb3_1", "base", "operator"])


@pytest.fixture
def router(certs: Path) -> Iterator[str]:
    with tls_router(certs, FLEET, ROBOTS, stop_channel=True) as endpoint:
        yield endpoint


def fleet() -> Fleet:
    """The square of ``configs/fleets``, every robot behind zenoh-bridge-ros2dds (its keys on the router)."""
    base = load_fleet("exp1-square-line")
    data = base.spec.model_dump(mode="json", by_alias=True)
    data["formation"] = base.formation.to_spec()
    for r in data["robots"]:
        r["backend"] = "ros2dds"
    data["network"]["emulated"] = False
    data["ops"]["stop_channel"] = True
    return build_fleet(data, "test fleet")


def session(router: str, certs: Path, who: str) -> Transport:
    cfg = build_config("client", connect=[router], tls=client_tls(certs / "ca.pem", certs, who))
    return Transport(cfg, who, connect_timeout_s=30.0).__enter__()


def test_only_the_operator_stops_and_resumes_a_bridge(router: str, certs: Path) -> None:
    robot = session(router, certs, "tb3_0")
    stop = threading.Event()
    node = BridgeNode(fleet(), "tb3_0", robot)
    loop = threading.Thread(target=node.run, args=(stop,), daemon=True)
    loop.start()
    sessions = {who: session(router, certs, who) for who in ("operator", "tb3_1", "base")}
    try:
        must_happen(lambda: not node.core.held, what="the bridge hearing the stop channel through the router")
        channels = {who: OperatorChannel(FLEET, ["tb3_0"], t) for who, t in sessions.items()}

        res = channels["operator"].stop(timeout_s=30.0)
        assert res.ok and res.acknowledged["tb3_0"].latched and node.core.latched == (True, res.seq)
        # the operator's repeats put before its acknowledgement arrived, every one taken: the count to hold from here on
        must_happen(lambda: node.core.counters.operator_commands == res.puts, what="every put of the operator")
        taken = res.puts
        for who in ("tb3_1", "base"):  # a robot identity's resume, and the base's, are refused at the router
            refused = channels[who].send(OPS_RESUME, REFUSED_WAIT_S)
            assert refused.missing == ["tb3_0"] and refused.puts >= 10
            assert node.core.counters.operator_commands == taken and node.core.latched == (True, res.seq)
        refused = channels["tb3_1"].send(OPS_STOP, REFUSED_WAIT_S)
        assert refused.missing == ["tb3_0"] and node.core.latched == (True, res.seq)

        assert node.core.counters.operator_commands == taken
        res = channels["operator"].resume(timeout_s=30.0)
        assert res.ok and not res.acknowledged["tb3_0"].latched and node.core.latched == (False, res.seq)
        must_happen(lambda: node.core.counters.operator_commands == taken + res.puts, what="the operator's resume")
        for who in ("tb3_1", "base"):
            assert channels[who].send(OPS_STOP, REFUSED_WAIT_S).missing == ["tb3_0"]
        assert not node.core.held and node.core.counters.operator_commands == taken + res.puts
    finally:
        stop.set()
        loop.join(30.0)
        node.close()
        for t in sessions.values():
            t.close()
        robot.close()


def test_the_deploy_renders_the_operators_fleet_file_and_every_bridge_needs_the_stop_channel(tmp_path: Path) -> None:
    from bridge.inventory import load_inventory, render

    inv, base_fleet = load_inventory(Path(__file__).resolve().parents[2] / "deploy" / "inventory.example.yaml")
    render(inv, base_fleet, tmp_path)
    operator = load_fleet(str(tmp_path / "base" / "operator.yaml"))
    tls = operator.spec.zenoh.tls
    assert tls is not None and tls.connect_certificate is not None and tls.connect_certificate.name == "operator.pem"
    assert operator.spec.zenoh.access_control is None
    for f in tmp_path.glob("*/fleet.yaml"):
        assert load_fleet(str(f)).spec.ops.stop_channel, f
