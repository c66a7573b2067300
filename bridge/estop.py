"""The operator's stop, both ends: the latch a bridge keeps on disk, and ``triform fleet stop|resume``.

A stop is an :class:`~agent.codec.OperatorCommand` on ``FLEET/_ops/estop`` (only an operator identity may put there
under the deploy's access control, :mod:`bridge.security`). Every bridge that takes it sends zero at once, keeps
the latch in its state directory (so no restart of it un-stops the robot; its agent never held it) and publishes its
status, whose ``operator_seq`` and ``latched`` acknowledge it. The command repeats the stop until every robot has
acknowledged or the timeout passes, then names the robots that did not.
"""

from __future__ import annotations

import json
import logging
import secrets
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from agent import codec, keys
from agent.codec import OPS_RESUME, OPS_STOP, BridgeStatus, OperatorCommand
from agent.errors import CodecError
from agent.files import write_json
from agent.transport import Received, Transport

log = logging.getLogger(__name__)

REPEAT_S = 0.1
"""The operator's command is put again this often (s) until every robot has acknowledged it."""


def latch_file(state_dir: Path, fleet: str, robot: str) -> Path:
    return state_dir / f"estop-{fleet}-{robot}.json"


def read_latch(path: Path | None) -> tuple[bool, int]:
    """(stopped, operator seq) as kept in ``path``; not stopped when there is none, stopped when it is unreadable
    (a robot whose latch cannot be read is not to move before an operator resumes it)."""
    if path is None or not path.exists():
        return False, 0
    try:
        data = json.loads(path.read_text())
        return bool(data["latched"]), int(data["operator_seq"])
    except (OSError, ValueError, KeyError, TypeError):
        log.error("%s: the operator's latch cannot be read: held stopped until a resume", path)
        return True, 0


def write_latch(path: Path, latched: bool, operator_seq: int) -> None:
    write_json(path, {"latched": latched, "operator_seq": operator_seq})


@dataclass
class OperatorResult:
    """What came of one stop or resume: the robots that acknowledged it (their status) and those that did not."""

    action: int
    seq: int
    acknowledged: dict[str, BridgeStatus] = field(default_factory=dict)
    missing: list[str] = field(default_factory=list)
    sent_mono_ns: int = 0
    """``time.monotonic_ns()`` of the first put."""
    puts: int = 0

    @property
    def ok(self) -> bool:
        return not self.missing


class OperatorChannel:
    """An operator's end of ``FLEET/_ops/estop`` on an open transport: send stop or resume, wait for every bridge's
    acknowledgement (its status echoing the command's ``seq`` with the latch set or cleared)."""

    def __init__(self, fleet: str, robots: list[str], transport: Transport) -> None:
        self.fleet, self.robots = fleet, list(robots)
        self._pub = transport.publisher(keys.operator_command(fleet))
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._latest: dict[str, BridgeStatus] = {}
        for r in self.robots:
            transport.subscribe(keys.bridge_status(fleet, r), self._on_status)

    def _on_status(self, rx: Received) -> None:
        try:
            st = codec.decode(rx.payload, BridgeStatus)
        except CodecError:
            return
        with self._cond:
            self._latest[st.robot] = st
            self._cond.notify_all()

    def _acked(self, action: int, seq: int) -> dict[str, BridgeStatus]:
        want = action == OPS_STOP
        return {
            r: st
            for r, st in self._latest.items()
            if r in self.robots and st.operator_seq == seq and st.latched == want
        }

    def send(self, action: int, timeout_s: float, seq: int | None = None) -> OperatorResult:
        """Put ``action`` every :data:`REPEAT_S` until every robot acknowledged or ``timeout_s`` (s) passed."""
        seq = seq if seq is not None else (secrets.randbits(32) or 1)
        res = OperatorResult(action, seq)
        end = time.monotonic() + timeout_s
        next_put = 0.0
        while True:
            now = time.monotonic()
            if now >= next_put:
                if not res.puts:
                    res.sent_mono_ns = time.monotonic_ns()
                self._pub.put(codec.encode(OperatorCommand(time.time_ns(), action, seq)))
                res.puts += 1
                next_put = now + REPEAT_S
            with self._cond:
                acked = self._acked(action, seq)
                if len(acked) == len(self.robots) or now >= end:
                    break
                self._cond.wait(max(0.0, min(next_put, end) - time.monotonic()))
        res.acknowledged = acked
        res.missing = [r for r in self.robots if r not in acked]
        return res

    def stop(self, timeout_s: float) -> OperatorResult:
        return self.send(OPS_STOP, timeout_s)

    def resume(self, timeout_s: float) -> OperatorResult:
        return self.send(OPS_RESUME, timeout_s)
