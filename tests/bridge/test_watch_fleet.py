"""``triform watch`` on a running fleet of real processes (``FleetRun``), read by a client that speaks the Foxglove
WebSocket protocol: every channel advertised, and every robot placed, headed and named in the decoded messages."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from agent.fleetfile import load_fleet
from bridge.watch import TOPIC_SCENE, TOPIC_SHAPE_ERROR, TOPIC_TF, base_frame, state_topic
from simfleet.launch.fleet import FleetRun, RunOptions
from simfleet.launch.processes import REPO_ROOT, child_env
from tests.loopback import must_happen

pytestmark = [pytest.mark.multiprocess]

UP_S = 120.0


def every_robot_shown(client: Any, names: list[str]) -> bool:
    tf, scene = client.latest(TOPIC_TF), client.latest(TOPIC_SCENE)
    if tf is None or scene is None:
        return False
    placed = {t["child_frame_id"] for t in tf.get("transforms", [])}
    ents = {e["id"]: e for e in scene.get("entities", [])}
    states = [client.latest(state_topic(r)) for r in names]
    return (
        placed == {base_frame(r) for r in names}
        and all(len(ents.get(f"robot/{r}", {}).get("arrows", [])) == 1 for r in names)
        and all(s is not None and s["agent"] == "running" and s["bridge"] == "driving" for s in states)
    )


def test_triform_watch_serves_the_running_fleet_to_a_foxglove_client(tmp_path: Path) -> None:
    from tests.bridge.foxglove_client import FoxgloveClient

    fleet = load_fleet("exp1-square-line")
    names = fleet.robot_names
    with FleetRun(fleet, tmp_path, RunOptions(record=False)) as run:
        env = {**child_env(), "COLUMNS": "250"}
        env.pop("TRIFORM_EXIT_WITH_PARENT", None)
        watch = subprocess.Popen(
            [sys.executable, "-m", "triform", "watch", "--fleet", str(run.fleet_file), "--port", "0"],
            cwd=REPO_ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            assert watch.stdout is not None
            line = watch.stdout.readline()
            found = re.search(r"ws://[\d.]+:\d+", line)
            assert found, line + (watch.stderr.read() if watch.stderr and watch.poll() is not None else "")
            client = FoxgloveClient(found.group(0))
            try:
                wanted = {TOPIC_TF, TOPIC_SCENE, TOPIC_SHAPE_ERROR, *(state_topic(r) for r in names)}
                must_happen(lambda: wanted <= client.topics(), what="every channel advertised")
                client.subscribe_all()
                assert run.wait_until(lambda: every_robot_shown(client, names), UP_S), "every robot in the view"

                scene = client.latest(TOPIC_SCENE)
                assert scene is not None
                ents = {e["id"]: e for e in scene["entities"]}
                assert len(ents["edges"]["lines"][0]["points"]) == 2 * len(fleet.formation.edges)
                assert len(ents["targets"]["lines"][0]["points"]) == 2 * len(fleet.formation.edges)
                must_happen(
                    lambda: (client.latest(TOPIC_SHAPE_ERROR) or {}).get("error_m") is not None,
                    what="a shape error",
                )
                err = client.latest(TOPIC_SHAPE_ERROR)
                assert err is not None and math.isfinite(err["error_m"]) and err["robots_heard"] == len(names)
            finally:
                client.close()
        finally:
            watch.terminate()
            rc = watch.wait(30)
    assert rc == 0, watch.stderr.read() if watch.stderr else rc
