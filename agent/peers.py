"""What a receiver believes of one sender's messages, trusting neither its clock nor its claims.

Every stream of measurements an agent or a bridge takes in (a neighbour's relative position, its own control
point, its agent's command) goes through one :class:`PeerTrack`, which decides per message, in this order:

1. **Bounds.** Values beyond ``bound`` (a position beyond the fleet's arena, a velocity beyond any robot's)
   are implausible, finite or not; so is a message the caller found out of range in another field. Such a
   message is refused as that, whatever the rate it comes at.
2. **Rate.** A token bucket (``max_rate_hz``, ``burst``): a sender flooding its key is cut to its fair share.
3. **Order** by the sender's own sequence number, never by comparing clocks: a message is newer when its
   ``seq`` is ahead in serial-number arithmetic (RFC 1982); a ``seq`` behind by more than ``reorder_window``,
   or behind but stamped later than the last accepted message, is the sender's restart (counted once it is
   accepted) and accepted.
   A message from the future cannot hold back the real ones that follow it.
4. **Clock.** The offset between the sender's clock and ours is measured, not assumed: the smallest
   ``receipt wall time - stamp`` over the last ``offset_window`` accepted messages (the offset plus the
   fastest delivery), our receipt time being our wall clock as it read at the sender's first message carried on
   by our monotonic clock (so a step of our own wall clock changes no sender's delay). A stamp more than
   ``stamp_window_s`` ahead of that estimate is refused as out of the window, one more than ``stamp_window_s``
   behind it as late (delayed on its way, or stamped in the past);
   both are counted. When ``reanchor_after`` such refusals in a row agree with one another and arrived over
   at least ``reanchor_span_s``, the sender's clock has jumped (an NTP step after boot) and the estimate starts
   again from them; a backlog delivered at once (a receiver that stalled) never moves it, and neither do late
   stamps that last while the receiver says other senders' are late too (``others_late``: a receiver that has
   fallen behind sees every sender late at once, a clock that steps back moves one). Until the estimate
   rests on ``offset_window`` messages, a message up to ``warmup_ahead_s`` ahead of it is taken as a faster
   delivery than the first ones had (a receiver that started under load), not as a bad stamp.
5. **Motion.** A position farther from the last accepted one than the sender's model can move in the time
   between their receipts (``v_max_m_s``, with ``slack_m``) is refused; the same re-anchoring applies, so a
   forged first message cannot lock the real ones out.

Ages (:meth:`PeerTrack.age_s`) are measured on the receiver's monotonic clock from the receipt, plus the
message's delay beyond the fastest recent one; so a sender minutes ahead or behind is as fresh as a synchronised
one, and a 2038 stamp is one refusal among the counters. A delay that lasts looks like clock offset; where the
fleet bounds its clocks' offset (``clock_bound_s``), :meth:`PeerTrack.stale_age_s` counts the delay beyond the bound
as age, so a lasting backlog still goes stale. Everything here is pure logic with times passed in.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import TYPE_CHECKING, Final

import numpy as np

from agent.defaults import MAX_COORD_M, NS, ROBOT_MODELS

if TYPE_CHECKING:
    from agent.fleetfile import Fleet

SEQ_MODULUS: Final = 1 << 32
"""Sequence numbers are uint32 on the wire and wrap (``codec.wrap_seq``)."""
ARENA_MARGIN_M: Final = 10.0
"""How far (m) beyond its start and the size of its formation a fleet's robots may plausibly be."""
MAX_COMMAND_M_S: Final = 1e6
"""Largest |u_x|, |u_y| (m/s) of a plausible command. Any robot saturates far below; the law exceeds it only
within about a millimetre of ``delta``, where an agent treats its output as invalid and sends zero."""


def fleet_bound_m(fleet: Fleet) -> float:
    """Largest plausible |x|, |y| (m) of a control point of ``fleet``: its starts, widened by the formation's
    diameter and :data:`ARENA_MARGIN_M`, at most :data:`~agent.defaults.MAX_COORD_M`."""
    starts = np.abs(fleet.start_points).max()
    t = fleet.formation.targets
    diameter = float(np.hypot(*(t[:, None, :] - t[None, :, :]).transpose(2, 0, 1)).max())
    return min(MAX_COORD_M, float(starts) + diameter + ARENA_MARGIN_M)


def point_speed_m_s(model: str, L: float) -> float:
    """Fastest (m/s) a robot of ``model`` can move its control point ``L`` (m) ahead of the axle."""
    spec = ROBOT_MODELS[model]
    return math.hypot(spec.v_max, L * spec.w_max)


class Verdict(Enum):
    ACCEPTED = "accepted"
    RATE_LIMITED = "rate_limited"
    OUT_OF_BOUNDS = "out_of_bounds"
    OUT_OF_ORDER = "out_of_order"
    STAMP_OUT_OF_WINDOW = "stamp_out_of_window"
    LATE = "late"
    IMPLAUSIBLE_MOTION = "implausible_motion"


@dataclass(frozen=True)
class TrackPolicy:
    """How much a receiver tolerates from one sender (see the module docstring for each rule)."""

    max_rate_hz: float = 100.0
    """Sustained messages per second accepted (5x a TurtleBot3's 20 Hz odometry)."""
    burst: int = 100
    """Messages accepted at once above that rate (a reconnect's or a stalled receiver's backlog)."""
    bound: float = MAX_COORD_M
    """Largest plausible |x|, |y|: m for a position (:func:`fleet_bound_m`), m/s for a velocity."""
    reorder_window: int = 64
    """A ``seq`` at most this far behind the last accepted one is a late duplicate or a reordering."""
    stamp_window_s: float = 2.0
    """Largest deviation (s) of a stamp from the sender's measured clock offset."""
    offset_window: int = 64
    """Accepted messages over which the clock offset is the minimum."""
    reanchor_after: int = 10
    """Consecutive refusals that agree with one another before they are taken as the new truth."""
    reanchor_span_s: float = 0.25
    """Shortest time (s) over which those clock refusals must have arrived (a backlog comes at once)."""
    warmup_ahead_s: float = 10.0
    """How far (s) ahead of a young offset estimate a stamp may be and still be taken (see the module docstring)."""
    v_max_m_s: float | None = None
    """Fastest the sender's point can move (m/s); ``None`` disables the motion check."""
    slack_m: float = 0.05
    """Motion allowance (m) on top of ``v_max * dt`` (measurement noise, receipt jitter)."""
    clock_bound_s: float | None = None
    """Largest offset (s) the sender's clock can have from ours (the fleet's ``timeouts.clock_offset_s``); a
    message whose receipt is later than its stamp by more than this was that much on its way, which
    :meth:`PeerTrack.stale_age_s` counts. ``None``: no bound, any offset may be a clock's."""


@dataclass
class TrackCounters:
    accepted: int = 0
    rate_limited: int = 0
    out_of_bounds: int = 0
    out_of_order: int = 0
    stamp_out_of_window: int = 0
    late: int = 0
    implausible_motion: int = 0
    restarts: int = 0
    clock_jumps: int = 0
    motion_reanchors: int = 0
    backlog_holds: int = 0
    """Re-anchorings held off because other senders were late too (the receiver behind, not a clock step)."""

    def count(self, verdict: Verdict) -> None:
        name = verdict.value
        setattr(self, name, getattr(self, name) + 1)

    @property
    def refused(self) -> int:
        return (
            self.rate_limited
            + self.out_of_bounds
            + self.out_of_order
            + self.stamp_out_of_window
            + self.late
            + self.implausible_motion
        )


def seq_ahead(seq: int, last: int) -> int:
    """How far ``seq`` is ahead of ``last`` in serial-number arithmetic: in ``(-2^31, 2^31]``."""
    d = (seq - last) % SEQ_MODULUS
    return d - SEQ_MODULUS if d > SEQ_MODULUS // 2 else d


@dataclass
class _Accepted:
    seq: int
    stamp_ns: int
    mono_ns: int
    extra_delay_ns: int
    x: float
    y: float


@dataclass
class PeerTrack:
    """One sender as a receiver sees it; :meth:`offer` judges each message, :meth:`age_s` dates the last one."""

    policy: TrackPolicy = field(default_factory=TrackPolicy)
    counters: TrackCounters = field(default_factory=TrackCounters)
    last: _Accepted | None = None
    _tokens: float = -1.0
    _token_mono_ns: int = 0
    _delays: deque[int] = field(default_factory=deque)
    _clock_refusals: list[tuple[int, int]] = field(default_factory=list)
    _wall_base_ns: int | None = None
    _motion_refusals: list[tuple[float, float, int]] = field(default_factory=list)

    @property
    def offset_ns(self) -> int | None:
        """Measured ``our wall clock - sender's stamp`` (ns), the fastest delivery included; ``None`` before any."""
        return min(self._delays) if self._delays else None

    def age_s(self, mono_now_ns: int) -> float:
        """Age (s) of the last accepted message: time since its receipt plus its delay beyond the fastest."""
        if self.last is None:
            return math.inf
        return (mono_now_ns - self.last.mono_ns + self.last.extra_delay_ns) / NS

    def stale_age_s(self, mono_now_ns: int) -> float:
        """The age (s) to hold against a timeout: :meth:`age_s`, or more when the last message took longer on its way
        than any clock offset within ``clock_bound_s`` explains. A backlog that lasts (a starved link, a queue that
        keeps growing) moves the measured offset with it, so only the bound can tell it from a clock."""
        last, bound = self.last, self.policy.clock_bound_s
        if last is None:
            return math.inf
        extra = last.extra_delay_ns
        if bound is not None and self._wall_base_ns is not None:  # the delay as _judge measured it, beyond the bound
            extra = max(extra, last.mono_ns + self._wall_base_ns - last.stamp_ns - int(bound * NS))
        return (mono_now_ns - last.mono_ns + extra) / NS

    def _rate_ok(self, mono_ns: int) -> bool:
        p = self.policy
        if self._tokens < 0.0:
            self._tokens, self._token_mono_ns = float(p.burst), mono_ns
        elapsed = max(0, mono_ns - self._token_mono_ns) / NS
        self._tokens = min(float(p.burst), self._tokens + elapsed * p.max_rate_hz)
        self._token_mono_ns = mono_ns
        if self._tokens < 1.0:
            return False
        self._tokens -= 1.0
        return True

    def _order(self, seq: int, stamp_ns: int) -> bool | None:
        """``True``: newer; ``None``: the sender restarted; ``False``: a duplicate or a straggler."""
        last = self.last
        if last is None:
            return True
        ahead = seq_ahead(seq, last.seq)
        if ahead > 0:
            return True
        if -ahead > self.policy.reorder_window or (ahead < 0 and stamp_ns > last.stamp_ns):
            return None
        return False

    def _clock(self, delay_ns: int, mono_ns: int, others_late: Callable[[], bool] | None) -> Verdict:
        """ACCEPTED, or why not: the stamp is too far ahead (STAMP_OUT_OF_WINDOW) or behind (LATE)."""
        p, offset = self.policy, self.offset_ns
        window = int(p.stamp_window_s * NS)
        young = len(self._delays) < p.offset_window
        if offset is None or -window <= delay_ns - offset <= window:
            self._clock_refusals.clear()
            return Verdict.ACCEPTED
        if young and 0 < offset - delay_ns <= int(p.warmup_ahead_s * NS):
            self._clock_refusals.clear()
            return Verdict.ACCEPTED
        refusals = self._clock_refusals
        if refusals and abs(delay_ns - refusals[-1][0]) > window:
            refusals.clear()
        refusals.append((delay_ns, mono_ns))
        late = delay_ns > offset
        if len(refusals) < p.reanchor_after or mono_ns - refusals[0][1] < int(p.reanchor_span_s * NS):
            return Verdict.LATE if late else Verdict.STAMP_OUT_OF_WINDOW
        if late and others_late is not None and others_late():
            # several senders late at once: the receiver is behind, and their messages are as old as they look
            del refusals[: -p.reanchor_after]
            self.counters.backlog_holds += 1
            return Verdict.LATE
        self._delays.clear()
        refusals.clear()
        self.counters.clock_jumps += 1
        return Verdict.ACCEPTED

    def _motion_ok(self, x: float, y: float, mono_ns: int) -> bool:
        v_max, last = self.policy.v_max_m_s, self.last
        if v_max is None or last is None:
            return True
        reach = v_max * max(0, mono_ns - last.mono_ns) / NS * 1.5 + self.policy.slack_m
        if math.hypot(x - last.x, y - last.y) <= reach:
            self._motion_refusals.clear()
            return True
        refusals = self._motion_refusals
        if refusals:
            px, py, pm = refusals[-1]
            if math.hypot(x - px, y - py) > v_max * max(0, mono_ns - pm) / NS * 1.5 + self.policy.slack_m:
                refusals.clear()
        refusals.append((x, y, mono_ns))
        if len(refusals) < self.policy.reanchor_after:
            return False
        refusals.clear()
        self.counters.motion_reanchors += 1
        return True

    def refusing_late(self, mono_ns: int) -> bool:
        """Whether this sender's messages are being refused as late (the last clock refusal was late, within the
        stamp window of ``mono_ns``, with none accepted since): what a receiver that fell behind sees of every sender.
        Stamps refused as ahead do not count (a hostile or broken sender's, they say nothing of the receiver)."""
        r, offset = self._clock_refusals, self.offset_ns
        return (
            bool(r)
            and offset is not None
            and r[-1][0] > offset
            and mono_ns - r[-1][1] <= int(self.policy.stamp_window_s * NS)
        )

    @property
    def offset_s(self) -> float | None:
        """:attr:`offset_ns` in seconds."""
        offset = self.offset_ns
        return None if offset is None else offset / NS

    def offer(
        self,
        seq: int,
        stamp_ns: int,
        wall_ns: int,
        mono_ns: int,
        x: float = 0.0,
        y: float = 0.0,
        *,
        in_range: bool = True,
        others_late: Callable[[], bool] | None = None,
    ) -> Verdict:
        """Judge one message (its ``seq``, ``stamp_ns``, values x, y) received at ``wall_ns``, ``mono_ns``.

        ``in_range=False``: the caller found another field of it implausible (refused as out of bounds).
        ``others_late``: asked before this track takes lasting *late* stamps as its sender's clock stepping back;
        ``True`` (other senders' messages are late too: the receiver itself is behind) holds the re-anchoring off,
        and the messages stay refused as late, as old as they are.
        """
        verdict = self._judge(seq, stamp_ns, wall_ns, mono_ns, x, y, in_range, others_late)
        self.counters.count(verdict)
        return verdict

    def _judge(
        self,
        seq: int,
        stamp_ns: int,
        wall_ns: int,
        mono_ns: int,
        x: float,
        y: float,
        in_range: bool,
        others_late: Callable[[], bool] | None,
    ) -> Verdict:
        bound = self.policy.bound
        if not (in_range and abs(x) <= bound and abs(y) <= bound):
            return Verdict.OUT_OF_BOUNDS
        if not self._rate_ok(mono_ns):
            return Verdict.RATE_LIMITED
        order = self._order(seq, stamp_ns)
        if order is False:
            return Verdict.OUT_OF_ORDER
        if self._wall_base_ns is None:
            self._wall_base_ns = wall_ns - mono_ns
        # the receipt on this receiver's wall clock as it read at the first message, carried on by the monotonic
        # clock: a step of our own wall clock (NTP) moves every sender's delay at once, and is none of theirs
        delay_ns = mono_ns + self._wall_base_ns - stamp_ns
        clock = self._clock(delay_ns, mono_ns, others_late)
        if clock is not Verdict.ACCEPTED:
            return clock
        if not self._motion_ok(x, y, mono_ns):
            return Verdict.IMPLAUSIBLE_MOTION
        self._delays.append(delay_ns)
        while len(self._delays) > self.policy.offset_window:
            self._delays.popleft()
        offset = self.offset_ns
        extra = 0 if offset is None else max(0, delay_ns - offset)
        self.last = _Accepted(seq, stamp_ns, mono_ns, extra, x, y)
        self.counters.restarts += order is None
        return Verdict.ACCEPTED
