"""What a receiver believes of one sender's messages, trusting neither its clock nor its claims.

Every stream of measurements an agent or a bridge takes in (a neighbour's relative position, its own control
point, its agent's command) goes through one :class:`PeerTrack`, which decides per message, in this order:

1. **Rate.** A token bucket (``max_rate_hz``, ``burst``): a sender flooding its key is cut to its fair share.
2. **Bounds.** Positions beyond ``bound_m`` (the fleet's arena) are implausible, finite or not.
3. **Order** by the sender's own sequence number, never by comparing clocks: a message is newer when its
   ``seq`` is ahead in serial-number arithmetic (RFC 1982); a ``seq`` behind by more than ``reorder_window``,
   or behind but stamped later than the last accepted message, is the sender's restart (counted) and accepted.
   A message from the future cannot hold back the real ones that follow it.
4. **Clock.** The offset between the sender's clock and ours is measured, not assumed: the smallest
   ``receipt wall time - stamp`` over the last ``offset_window`` accepted messages (the offset plus the
   fastest delivery). A stamp more than ``stamp_window_s`` away from that estimate is refused (counted); when
   ``reanchor_after`` such refusals in a row agree with one another, the sender's clock has jumped (an NTP
   step after boot) and the estimate starts again from them.
5. **Motion.** A position farther from the last accepted one than the sender's model can move in the time
   between their receipts (``v_max_m_s``, with ``slack_m``) is refused; the same re-anchoring applies, so a
   forged first message cannot lock the real ones out.

Ages (:meth:`PeerTrack.age_s`) are measured on the receiver's monotonic clock from the receipt, plus the
message's delay beyond the fastest recent one; so a sender minutes ahead or behind is as fresh as a synchronised
one, and a 2038 stamp is one refusal among the counters. Everything here is pure logic with times passed in.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from enum import Enum
from typing import Final

from agent.defaults import MAX_COORD_M, NS

SEQ_MODULUS: Final = 1 << 32
"""Sequence numbers are uint32 on the wire and wrap (``codec.wrap_seq``)."""


class Verdict(Enum):
    ACCEPTED = "accepted"
    RATE_LIMITED = "rate_limited"
    OUT_OF_BOUNDS = "out_of_bounds"
    OUT_OF_ORDER = "out_of_order"
    STAMP_OUT_OF_WINDOW = "stamp_out_of_window"
    IMPLAUSIBLE_MOTION = "implausible_motion"


@dataclass(frozen=True)
class TrackPolicy:
    """How much a receiver tolerates from one sender (see the module docstring for each rule)."""

    max_rate_hz: float = 100.0
    """Sustained messages per second accepted (5x a TurtleBot3's 20 Hz odometry)."""
    burst: int = 20
    """Messages accepted at once above that rate (a reconnect's backlog)."""
    bound_m: float = MAX_COORD_M
    """Largest |x|, |y| (m) of a plausible position."""
    reorder_window: int = 64
    """A ``seq`` at most this far behind the last accepted one is a late duplicate or a reordering."""
    stamp_window_s: float = 2.0
    """Largest deviation (s) of a stamp from the sender's measured clock offset."""
    offset_window: int = 64
    """Accepted messages over which the clock offset is the minimum."""
    reanchor_after: int = 10
    """Consecutive refusals that agree with one another before they are taken as the new truth."""
    v_max_m_s: float | None = None
    """Fastest the sender's point can move (m/s); ``None`` disables the motion check."""
    slack_m: float = 0.05
    """Motion allowance (m) on top of ``v_max * dt`` (measurement noise, receipt jitter)."""


@dataclass
class TrackCounters:
    accepted: int = 0
    rate_limited: int = 0
    out_of_bounds: int = 0
    out_of_order: int = 0
    stamp_out_of_window: int = 0
    implausible_motion: int = 0
    restarts: int = 0
    clock_jumps: int = 0
    motion_reanchors: int = 0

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
    _clock_refusals: list[int] = field(default_factory=list)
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

    def _order_ok(self, seq: int, stamp_ns: int) -> bool:
        last = self.last
        if last is None:
            return True
        ahead = seq_ahead(seq, last.seq)
        if ahead > 0:
            return True
        if -ahead > self.policy.reorder_window or (ahead < 0 and stamp_ns > last.stamp_ns):
            self.counters.restarts += 1
            return True
        return False

    def _clock_ok(self, delay_ns: int) -> bool:
        offset = self.offset_ns
        window = int(self.policy.stamp_window_s * NS)
        if offset is None or abs(delay_ns - offset) <= window:
            self._clock_refusals.clear()
            return True
        refusals = self._clock_refusals
        if refusals and abs(delay_ns - refusals[-1]) > window:
            refusals.clear()
        refusals.append(delay_ns)
        if len(refusals) < self.policy.reanchor_after:
            return False
        self._delays.clear()
        refusals.clear()
        self.counters.clock_jumps += 1
        return True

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

    def offer(
        self, seq: int, stamp_ns: int, wall_ns: int, mono_ns: int, x: float = 0.0, y: float = 0.0
    ) -> Verdict:
        """Judge one message (its ``seq``, ``stamp_ns``, position x, y (m)) received at ``wall_ns``, ``mono_ns``."""
        verdict = self._judge(seq, stamp_ns, wall_ns, mono_ns, x, y)
        self.counters.count(verdict)
        return verdict

    def _judge(self, seq: int, stamp_ns: int, wall_ns: int, mono_ns: int, x: float, y: float) -> Verdict:
        if not self._rate_ok(mono_ns):
            return Verdict.RATE_LIMITED
        bound = self.policy.bound_m
        if not (abs(x) <= bound and abs(y) <= bound):
            return Verdict.OUT_OF_BOUNDS
        if not self._order_ok(seq, stamp_ns):
            return Verdict.OUT_OF_ORDER
        delay_ns = wall_ns - stamp_ns
        if not self._clock_ok(delay_ns):
            return Verdict.STAMP_OUT_OF_WINDOW
        if not self._motion_ok(x, y, mono_ns):
            return Verdict.IMPLAUSIBLE_MOTION
        self._delays.append(delay_ns)
        while len(self._delays) > self.policy.offset_window:
            self._delays.popleft()
        offset = self.offset_ns
        extra = 0 if offset is None else max(0, delay_ns - offset)
        self.last = _Accepted(seq, stamp_ns, mono_ns, extra, x, y)
        return Verdict.ACCEPTED
