"""The Zenoh side shared by the stand-ins that speak Zenoh (:mod:`simfleet.standins.ros2dds`,
:mod:`simfleet.standins.rmw_zenoh`): one client session per robot, commands queued by the subscriber callback
for the physics thread, malformed ones counted, and everything declared undone when the stand-in closes."""

from __future__ import annotations

import contextlib
import threading
from typing import Any

from agent.errors import CodecError
from simfleet.standins.tb3 import StandInSpec, Tb3StandIn


class ZenohStandIn(Tb3StandIn):
    """A stand-in on its own Zenoh session, a client of ``router``; subclasses declare their keys
    (:meth:`declare`) and say how a ``cmd_vel`` sample decodes (:meth:`decode_command`)."""

    def __init__(self, spec: StandInSpec, router: str) -> None:
        import zenoh

        from agent.zconfig import build_config

        super().__init__(spec)
        self._inbox: list[tuple[float, float]] = []
        self._inbox_lock = threading.Lock()
        self._declared: list[Any] = []
        self._session: Any = zenoh.open(build_config("client", connect=[router], source=f"stand-in {spec.name}"))

    def declare(self, entity: Any) -> Any:
        """Keep ``entity`` (publisher, subscriber, token) to undeclare it on :meth:`close`; returns it."""
        self._declared.append(entity)
        return entity

    def decode_command(self, sample: Any) -> tuple[float, float]:
        """(v m/s, w rad/s) of a ``cmd_vel`` sample; :class:`CodecError` if it is not one."""
        raise NotImplementedError

    def on_command(self, sample: Any) -> None:
        """The ``cmd_vel`` subscriber's callback: queue the command, or count it malformed."""
        try:
            cmd = self.decode_command(sample)
        except CodecError:
            with self._inbox_lock:
                self.commands.malformed += 1
            return
        with self._inbox_lock:
            self._inbox.append(cmd)

    def take_commands(self) -> list[tuple[float, float]]:
        with self._inbox_lock:
            out, self._inbox = self._inbox, []
        return out

    def close(self) -> None:
        if self.closed:
            return
        super().close()
        for entity in reversed(self._declared):
            with contextlib.suppress(Exception):
                entity.undeclare()
        self._session.close()
