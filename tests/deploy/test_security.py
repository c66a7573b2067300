"""The deploy configuration's security on loopback: mutual TLS with the fleet CA and the router's access control.

Certificates come from ``deploy/make-certs.sh`` (real openssl) in a temporary folder; the router is a real Zenoh
router with the policy of :func:`bridge.security.fleet_policy`; every client is a real Zenoh session.
"""

from __future__ import annotations

import shutil
import subprocess
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from bridge.security import RobotIdentity, fleet_policy
from tests.deploy.tls import client_tls, fleet_certs, make_certs, tls_router
from tests.loopback import GIVE_UP_CONNECTING, free_port, must_happen, zenoh_session

FLEET = "square"
ROBOTS = [RobotIdentity("tb3_0", 0), RobotIdentity("tb3_1", 0)]

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl")


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return fleet_certs(tmp_path_factory.mktemp("certs"), ["tb3_0", "tb3_1", "base", "monitor", "operator"])


@pytest.fixture(scope="module")
def outsider(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Another CA, and a certificate it signed for a name the fleet knows (``base``)."""
    d = tmp_path_factory.mktemp("outsider")
    make_certs(d, ["base"])
    return d


@pytest.fixture
def router(certs: Path) -> Iterator[str]:
    with tls_router(certs, FLEET, ROBOTS) as endpoint:
        yield endpoint


class Inbox:
    def __init__(self) -> None:
        self.keys: list[str] = []
        self._lock = threading.Lock()

    def __call__(self, sample: Any) -> None:
        with self._lock:
            self.keys.append(str(sample.key_expr))

    def snapshot(self) -> list[str]:
        with self._lock:
            return sorted(self.keys)


def connected(session: Any) -> bool:
    return len(list(session.info.routers_zid())) > 0


def fence(watchers: list[Any], holders: dict[str, Any]) -> None:
    """Wait until the router has taken every declaration ``watchers`` and ``holders`` made so far.

    Each holder declares a liveliness token ``FLEET/<name>/alive/fence``, each watcher subscribes to those tokens.
    A session's messages reach the router in order, so a watcher that sees every token proves that the router
    took the holders' earlier subscriptions and the watcher's own. The tokens are withdrawn once seen.
    """
    inboxes = [Inbox() for _ in watchers]
    for w, inbox in zip(watchers, inboxes, strict=True):
        w.liveliness().declare_subscriber(f"{FLEET}/*/alive/fence", inbox, history=True)
    tokens = [s.liveliness().declare_token(f"{FLEET}/{name}/alive/fence") for name, s in holders.items()]
    expected = sorted(f"{FLEET}/{name}/alive/fence" for name in holders)
    must_happen(lambda: all(i.snapshot() == expected for i in inboxes), what=f"the fence tokens of {sorted(holders)}")
    for t in tokens:
        t.undeclare()


def test_make_certs_signs_each_identity_with_the_fleet_ca(certs: Path) -> None:
    for name in ("router", "tb3_0", "tb3_1", "base", "monitor"):
        out = subprocess.run(
            ["openssl", "verify", "-CAfile", str(certs / "ca.pem"), str(certs / f"{name}.pem")],
            capture_output=True, text=True, check=False,
        )  # fmt: skip
        assert out.returncode == 0, out.stderr
        subject = subprocess.run(
            ["openssl", "x509", "-in", str(certs / f"{name}.pem"), "-noout", "-subject", "-ext", "subjectAltName"],
            capture_output=True, text=True, check=True,
        ).stdout  # fmt: skip
        assert f"CN = {name}" in subject and f"DNS:{name}" in subject
        assert (certs / f"{name}.key").stat().st_mode & 0o077 == 0  # private keys are private
    assert "IP Address:127.0.0.1" in subprocess.run(
        ["openssl", "x509", "-in", str(certs / "router.pem"), "-noout", "-ext", "subjectAltName"],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip


@pytest.mark.parametrize("who", ["no certificate", "another CA's certificate", "plain tcp"])
def test_a_client_without_a_fleet_certificate_cannot_connect(
    who: str, certs: Path, outsider: Path, router: str
) -> None:
    inbox = Inbox()
    with zenoh_session("client", connect=[router], tls=client_tls(certs / "ca.pem", certs, "base")) as base:
        base.declare_subscriber("**", inbox)
        must_happen(lambda: connected(base), what="the base identity connected")
        if who == "plain tcp":
            endpoint, tls = router.replace("tls/", "tcp/"), None
        elif who == "no certificate":
            endpoint, tls = router, client_tls(certs / "ca.pem", None, None)
        else:
            endpoint, tls = router, client_tls(outsider / "ca.pem", outsider, "base")
        with (
            pytest.raises(zenoh.ZError, match="Unable to connect"),
            zenoh_session("client", connect=[endpoint], tls=tls, overrides=GIVE_UP_CONNECTING) as intruder,
        ):
            intruder.put("tb3_0/cmd_vel", b"\x00\x01\x00\x00")
        assert inbox.snapshot() == []


def test_a_robot_may_publish_its_own_keys_only(certs: Path, router: str) -> None:
    ca = certs / "ca.pem"
    seen_by_base, seen_by_tb3_0 = Inbox(), Inbox()
    with (
        zenoh_session("client", connect=[router], tls=client_tls(ca, certs, "base")) as base,
        zenoh_session("client", connect=[router], tls=client_tls(ca, certs, "tb3_0")) as tb3_0,
        zenoh_session("client", connect=[router], tls=client_tls(ca, certs, "tb3_1")) as tb3_1,
    ):
        base.declare_subscriber("**", seen_by_base)
        tb3_0.declare_subscriber("tb3_0/cmd_vel", seen_by_tb3_0)
        tb3_0.declare_subscriber(f"{FLEET}/*/rel/out", seen_by_tb3_0)
        tb3_0.declare_subscriber(f"{FLEET}/*/rel/near/2/-1", seen_by_tb3_0)  # a grid cell (proximity by region)
        fence([tb3_1], {"base": base, "tb3_0": tb3_0})  # the subscriptions are at the router before tb3_1 puts
        evil = ["tb3_0/cmd_vel", f"{FLEET}/tb3_0/u", "0/tb3_0/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_x",
                "tb3_0/odom", f"{FLEET}/tb3_0/pose", f"{FLEET}/tb3_0/rel/near/2/-1"]  # fmt: skip
        for key in evil:
            tb3_1.put(key, b"evil")
        own_1 = ["tb3_1/odom", f"{FLEET}/tb3_1/rel/out", f"{FLEET}/tb3_1/rel/near/2/-1"]
        for key in own_1:
            tb3_1.put(key, b"ok")
        own_0 = ["tb3_0/odom", f"{FLEET}/tb3_0/rel/out", "0/tb3_0/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_y"]
        for key in own_0:
            tb3_0.put(key, b"ok")
        base.put("tb3_0/cmd_vel", b"from the fleet")
        # tb3_1's own puts follow its evil ones on the same route: once they are in, any evil one would be too
        expected_at_base = sorted([*own_0, *own_1, "tb3_0/cmd_vel"])
        must_happen(lambda: set(expected_at_base) <= set(seen_by_base.snapshot()), what="the allowed puts at the base")
        assert seen_by_base.snapshot() == expected_at_base
        expected_at_tb3_0 = sorted(
            ["tb3_0/cmd_vel", f"{FLEET}/tb3_1/rel/out", f"{FLEET}/tb3_1/rel/near/2/-1", f"{FLEET}/tb3_0/rel/out"]
        )
        must_happen(
            lambda: set(expected_at_tb3_0) <= set(seen_by_tb3_0.snapshot()),
            what="tb3_0: the base's command and the neighbours' relative positions",
        )
        assert seen_by_tb3_0.snapshot() == expected_at_tb3_0


def test_graph_tokens_of_another_robots_namespace_are_refused(certs: Path, router: str) -> None:
    ca = certs / "ca.pem"
    tokens = Inbox()
    with (
        zenoh_session("client", connect=[router], tls=client_tls(ca, certs, "monitor")) as monitor,
        zenoh_session("client", connect=[router], tls=client_tls(ca, certs, "tb3_0")) as tb3_0,
        zenoh_session("client", connect=[router], tls=client_tls(ca, certs, "tb3_1")) as tb3_1,
    ):
        monitor.liveliness().declare_subscriber("@ros2_lv/0/**", tokens, history=True)  # as rmw_zenoh does
        monitor.liveliness().declare_subscriber(f"{FLEET}/**", tokens, history=True)
        legit = ["@ros2_lv/0/aa/0/0/NN/%/%tb3_0/turtlebot3_node", f"{FLEET}/tb3_0/alive/agent"]
        keep = [tb3_0.liveliness().declare_token(k) for k in legit]
        must_happen(lambda: tokens.snapshot() == sorted(legit), what="tb3_0's tokens: both watches are routed")
        keep += [
            tb3_1.liveliness().declare_token("@ros2_lv/0/bb/0/0/NN/%/%tb3_0/impostor"),
            tb3_1.liveliness().declare_token(f"{FLEET}/tb3_0/alive/bridge"),
            tb3_1.liveliness().declare_token(f"{FLEET}/tb3_1/alive/agent"),  # after the impostors, on their route
        ]
        must_happen(lambda: f"{FLEET}/tb3_1/alive/agent" in tokens.snapshot(), what="tb3_1's own token")
        assert tokens.snapshot() == sorted([*legit, f"{FLEET}/tb3_1/alive/agent"])
        for t in keep:
            t.undeclare()


def test_a_monitor_sees_everything_and_commands_nothing(certs: Path, router: str) -> None:
    ca = certs / "ca.pem"
    seen_by_base, seen_by_monitor = Inbox(), Inbox()
    with (
        zenoh_session("client", connect=[router], tls=client_tls(ca, certs, "base")) as base,
        zenoh_session("client", connect=[router], tls=client_tls(ca, certs, "monitor")) as monitor,
    ):
        base.declare_subscriber("**", seen_by_base)
        monitor.declare_subscriber("**", seen_by_monitor)
        queried = threading.Event()
        base.declare_queryable(f"{FLEET}/fence", lambda query: queried.set())
        fence([monitor], {"base": base})
        monitor.put("tb3_0/cmd_vel", b"no")
        base.put(f"{FLEET}/tb3_0/status", b"yes")
        must_happen(lambda: f"{FLEET}/tb3_0/status" in seen_by_monitor.snapshot(), what="the base's status")
        # the monitor's query follows its put to the router and on to the base: once it is in, so would the put be
        replies = monitor.get(f"{FLEET}/fence")
        must_happen(queried.is_set, what="the monitor's query at the base")
        assert "tb3_0/cmd_vel" not in seen_by_base.snapshot()  # the monitor's puts never reached anyone
        del replies


def test_a_robot_receives_only_what_its_agent_needs(certs: Path, router: str) -> None:
    """Least privilege: tb3_0 may subscribe to another robot's relative position, the operator's channel and its own
    keys; another robot's pose, command, status and ROS keys never reach it, asked for one by one or all at once."""
    ca = certs / "ca.pem"
    wanted = [f"{FLEET}/tb3_1/rel/out", f"{FLEET}/_ops/stop", f"{FLEET}/tb3_0/u", "tb3_0/cmd_vel"]
    forbidden = [f"{FLEET}/tb3_1/pose", f"{FLEET}/tb3_1/u", f"{FLEET}/tb3_1/status", f"{FLEET}/tb3_1/bridge/status",
                 "tb3_1/cmd_vel", "tb3_1/odom", f"{FLEET}/_sim/network"]  # fmt: skip
    inbox = Inbox()
    with (
        zenoh_session("client", connect=[router], tls=client_tls(ca, certs, "base")) as base,
        zenoh_session("client", connect=[router], tls=client_tls(ca, certs, "operator")) as operator,
        zenoh_session("client", connect=[router], tls=client_tls(ca, certs, "tb3_0")) as tb3_0,
    ):
        subs = [tb3_0.declare_subscriber(k, inbox) for k in [*forbidden, *wanted, f"{FLEET}/**", "**"]]
        fence([base, operator], {"tb3_0": tb3_0})  # tb3_0's subscriptions are at the router before anyone puts
        for key in [*forbidden, *wanted]:
            (operator if key.startswith(f"{FLEET}/_ops/") else base).put(key, b"x")  # only the operator may there
        # the wanted puts follow the forbidden ones on the same route: once they are in, any forbidden one would be
        must_happen(lambda: set(wanted) <= set(inbox.snapshot()), what="tb3_0's wanted keys")
        assert set(inbox.snapshot()) == set(wanted)
        del subs


def test_only_the_operator_may_put_on_the_operators_channel(certs: Path, router: str) -> None:
    ca = certs / "ca.pem"
    at_tb3_0 = Inbox()
    with (
        zenoh_session("client", connect=[router], tls=client_tls(ca, certs, "tb3_0")) as tb3_0,
        zenoh_session("client", connect=[router], tls=client_tls(ca, certs, "tb3_1")) as tb3_1,
        zenoh_session("client", connect=[router], tls=client_tls(ca, certs, "operator")) as operator,
    ):
        tb3_0.declare_subscriber(f"{FLEET}/_ops/**", at_tb3_0)
        tb3_0.declare_subscriber(f"{FLEET}/*/u", at_tb3_0)
        tb3_0.declare_subscriber(f"{FLEET}/tb3_1/rel/out", at_tb3_0)
        fence([tb3_1, operator], {"tb3_0": tb3_0})
        tb3_1.put(f"{FLEET}/_ops/stop", b"tb3_1")
        tb3_1.put(f"{FLEET}/tb3_1/rel/out", b"fence")  # allowed, after the refused one on tb3_1's route
        operator.put(f"{FLEET}/tb3_0/u", b"operator")  # the operator commands no robot directly
        operator.put(f"{FLEET}/_ops/resume", b"operator")  # allowed, after the refused one on the operator's route
        expected = sorted([f"{FLEET}/_ops/resume", f"{FLEET}/tb3_1/rel/out"])
        must_happen(lambda: set(expected) <= set(at_tb3_0.snapshot()), what="both fences at tb3_0")
        assert at_tb3_0.snapshot() == expected


def test_policy_is_deny_by_default_and_names_every_identity() -> None:
    policy = fleet_policy(FLEET, [*ROBOTS, RobotIdentity("tb3_2", 7, namespace="")])
    assert policy["enabled"] is True and policy["default_permission"] == "deny"
    names = {cn for s in policy["subjects"] for cn in s["cert_common_names"]}
    assert names == {"tb3_0", "tb3_1", "tb3_2", "base", "monitor", "operator"}
    ids = {r["id"] for r in policy["rules"]}
    for p in policy["policies"]:
        assert set(p["rules"]) <= ids
    own = next(r for r in policy["rules"] if r["id"] == "tb3_2: publish own keys")
    assert own["key_exprs"] == [f"{FLEET}/tb3_2/**", "tb3_2/**", "7/**"]  # unnamespaced: its whole domain
    with pytest.raises(ValueError, match="identities must be distinct"):
        fleet_policy(FLEET, [RobotIdentity("base")])


@pytest.mark.multiprocess
def test_the_fleet_still_forms_with_tls_and_access_control_on(certs: Path, tmp_path: Path) -> None:
    """``fleet up`` of the square with every process on mutual TLS and the router enforcing the fleet policy."""
    import yaml

    from agent.fleetfile import load_fleet
    from simfleet.launch.cli import fleet_up

    fleet = load_fleet("exp1-square-line")
    data = fleet.spec.model_dump(mode="json", by_alias=True)
    data["formation"] = fleet.formation.to_spec()
    data["zenoh"]["tls"] = {
        "root_ca_certificate": str(certs / "ca.pem"),
        "listen_certificate": str(certs / "router.pem"),
        "listen_private_key": str(certs / "router.key"),
        "connect_certificate": str(certs / "base.pem"),
        "connect_private_key": str(certs / "base.key"),
        "enable_mtls": True,
    }
    data["zenoh"]["access_control"] = fleet_policy(fleet.name, [RobotIdentity(n) for n in fleet.robot_names])
    path = tmp_path / "square-tls.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    router = f"tls/localhost:{free_port()}"
    summary = fleet_up(str(path), tmp_path / "run", router=router, progress=False, timeout_s=120.0)
    assert summary["converged"], summary["outcome"]
    assert summary["messages"]["complete"], summary["messages"]["missing"]
    run_fleet = yaml.safe_load((tmp_path / "run" / "fleet.yaml").read_text())
    assert run_fleet["zenoh"]["router"] == [router] and run_fleet["zenoh"]["tls"]["enable_mtls"] is True
