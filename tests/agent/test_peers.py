"""PeerTrack: ordering by the sender's own sequence, ages on our clock, and no message that locks real ones out."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from agent.defaults import NS
from agent.peers import PeerTrack, TrackPolicy, Verdict, seq_ahead

PERIOD_NS = NS // 20
MINUTES_10 = 600 * NS
YEAR_2038_NS = 2_145_000_000 * NS


class Stream:
    """A sender at 20 Hz whose clock is ``skew_ns`` off ours, over a link of ``delay_ns``."""

    def __init__(self, track: PeerTrack, skew_ns: int = 0, delay_ns: int = 2_000_000) -> None:
        self.track, self.skew_ns, self.delay_ns = track, skew_ns, delay_ns
        self.seq, self.t_ns, self.x = 0, 1_700_000_000 * NS, 0.0

    def send(self, others_late: Callable[[], bool] | None = None, **override: float) -> Verdict:
        self.seq += 1
        self.t_ns += PERIOD_NS
        self.x += 0.005
        stamp = int(override.get("stamp_ns", self.t_ns + self.skew_ns))
        seq = int(override.get("seq", self.seq))
        x = float(override.get("x", self.x))
        rx = self.t_ns + self.delay_ns
        return self.track.offer(seq, stamp, rx, rx - 1_000 * NS, x, 0.0, others_late=others_late)

    @property
    def mono_now(self) -> int:
        return self.t_ns + self.delay_ns - 1_000 * NS


@pytest.mark.parametrize("skew_ns", [0, MINUTES_10, -MINUTES_10])
def test_a_sender_minutes_off_is_as_fresh_as_a_synchronised_one(skew_ns: int) -> None:
    s = Stream(PeerTrack(TrackPolicy(v_max_m_s=0.3)), skew_ns=skew_ns)
    assert all(s.send() is Verdict.ACCEPTED for _ in range(200))
    assert s.track.age_s(s.mono_now) == 0.0
    assert s.track.age_s(s.mono_now + NS // 10) == pytest.approx(0.1)
    assert s.track.counters.refused == 0


@pytest.mark.parametrize("skew_ns", [0, MINUTES_10, -MINUTES_10])
def test_one_2038_message_changes_nothing_but_a_counter(skew_ns: int) -> None:
    s = Stream(PeerTrack(TrackPolicy(v_max_m_s=0.3)), skew_ns=skew_ns)
    for _ in range(20):
        s.send()
    assert s.send(stamp_ns=YEAR_2038_NS) is Verdict.STAMP_OUT_OF_WINDOW
    assert all(s.send() is Verdict.ACCEPTED for _ in range(100))
    assert s.track.counters.stamp_out_of_window == 1 and s.track.counters.clock_jumps == 0
    assert s.track.age_s(s.mono_now) == 0.0


def test_a_future_sequence_number_does_not_hold_back_the_real_ones() -> None:
    s = Stream(PeerTrack())
    for _ in range(10):
        s.send()
    assert s.send(seq=2**31 - 5) is Verdict.ACCEPTED
    assert all(s.send() is Verdict.ACCEPTED for _ in range(50))
    assert s.track.counters.restarts == 1


def test_reordered_and_duplicated_messages_are_dropped() -> None:
    s = Stream(PeerTrack())
    for _ in range(10):
        s.send()
    last = s.track.last
    assert last is not None
    assert s.track.offer(last.seq, last.stamp_ns, s.t_ns, s.mono_now, last.x, 0.0) is Verdict.OUT_OF_ORDER
    assert s.track.offer(last.seq - 3, last.stamp_ns - 3 * PERIOD_NS, s.t_ns, s.mono_now, 0.0, 0.0) is (
        Verdict.OUT_OF_ORDER
    )
    assert s.track.counters.out_of_order == 2


def test_a_restarted_sender_is_recognised_at_once() -> None:
    s = Stream(PeerTrack())
    for _ in range(30):
        s.send()
    s.seq = 0
    assert s.send() is Verdict.ACCEPTED
    assert s.track.counters.restarts == 1


def test_sequence_numbers_wrap() -> None:
    assert seq_ahead(3, 2**32 - 2) == 5
    assert seq_ahead(2**32 - 2, 3) == -5
    s = Stream(PeerTrack())
    s.seq = 2**32 - 3
    assert all(s.send() is Verdict.ACCEPTED for _ in range(6))
    assert s.track.counters.restarts == 0


def settled(policy: TrackPolicy) -> Stream:
    """A stream whose track has measured its sender's clock over 20 messages."""
    s = Stream(PeerTrack(policy))
    for _ in range(20):
        s.send()
    return s


@pytest.mark.parametrize("others_late", [None, True])
def test_a_clock_step_is_taken_after_enough_agreeing_messages(others_late: bool | None) -> None:
    """A sender's clock stepping ahead is taken after ``reanchor_after`` agreeing messages, even while other senders
    are late (``others_late``): stamps from the future are no receiver's backlog, so the track does not ask."""
    policy = TrackPolicy(reanchor_after=10)
    s = settled(policy)
    s.skew_ns = MINUTES_10
    ask = None if others_late is None else (lambda: True)
    verdicts = [s.send(others_late=ask) for _ in range(policy.reanchor_after + 5)]
    assert verdicts[: policy.reanchor_after - 1] == [Verdict.STAMP_OUT_OF_WINDOW] * (policy.reanchor_after - 1)
    assert verdicts[policy.reanchor_after - 1 :] == [Verdict.ACCEPTED] * 6
    assert s.track.counters.clock_jumps == 1 and s.track.counters.backlog_holds == 0
    assert s.track.age_s(s.mono_now) == 0.0


@pytest.mark.parametrize("others_late", [False, True])
def test_lasting_late_stamps_are_a_clock_step_only_while_the_other_senders_are_on_time(others_late: bool) -> None:
    """A receiver that has fallen 3 s behind sees every sender 3 s late, and their messages are that old: held as
    late (never re-anchored into fresh ones) while the others are late too; one sender alone 3 s late is its clock
    stepping back, taken after ``reanchor_after`` agreeing messages as before."""
    policy = TrackPolicy(reanchor_after=10)
    s = settled(policy)
    s.delay_ns += 3 * NS
    verdicts = [s.send(others_late=lambda: others_late) for _ in range(100)]
    if others_late:
        assert verdicts == [Verdict.LATE] * 100
        assert s.track.counters.clock_jumps == 0 and s.track.counters.backlog_holds == 100 - policy.reanchor_after + 1
        assert s.track.age_s(s.mono_now) > 4.9  # the last accepted one, 100 periods ago plus its delay
        assert len(s.track._clock_refusals) <= policy.reanchor_after  # a lasting backlog keeps no growing list
        assert s.track.refusing_late(s.mono_now)
    else:
        assert verdicts[: policy.reanchor_after - 1] == [Verdict.LATE] * (policy.reanchor_after - 1)
        assert set(verdicts[policy.reanchor_after - 1 :]) == {Verdict.ACCEPTED}
        assert s.track.counters.clock_jumps == 1 and not s.track.refusing_late(s.mono_now)


def test_scattered_bad_stamps_never_move_the_clock() -> None:
    s = Stream(PeerTrack(TrackPolicy(reanchor_after=3)))
    for i in range(200):
        s.send(stamp_ns=YEAR_2038_NS + i * 10**15) if i % 2 else s.send()
    assert s.track.counters.clock_jumps == 0
    assert s.track.counters.stamp_out_of_window == 100


def test_a_late_message_is_older_by_its_extra_delay() -> None:
    s = Stream(PeerTrack())
    for _ in range(20):
        s.send()
    s.delay_ns += 300_000_000
    assert s.send() is Verdict.ACCEPTED
    assert s.track.age_s(s.mono_now) == pytest.approx(0.3)


def test_positions_beyond_the_bound_are_refused_finite_or_not() -> None:
    s = Stream(PeerTrack(TrackPolicy(bound=50.0)))
    assert s.send(x=1e308) is Verdict.OUT_OF_BOUNDS
    assert s.send(x=float("nan")) is Verdict.OUT_OF_BOUNDS
    assert s.send(x=51.0) is Verdict.OUT_OF_BOUNDS
    assert s.send() is Verdict.ACCEPTED


def test_a_fake_neighbour_1_km_away_is_refused_while_the_real_one_goes_on() -> None:
    real = Stream(PeerTrack(TrackPolicy(v_max_m_s=0.26)))
    for _ in range(20):
        real.send()
    for _ in range(200):
        assert real.send(x=1000.0, stamp_ns=real.t_ns + NS // 100) is Verdict.IMPLAUSIBLE_MOTION
        assert real.send() is Verdict.ACCEPTED
    assert real.track.counters.motion_reanchors == 0


def test_a_forged_first_position_cannot_lock_the_real_ones_out() -> None:
    policy = TrackPolicy(v_max_m_s=0.26, reanchor_after=10)
    s = Stream(PeerTrack(policy))
    assert s.send(x=900.0) is Verdict.ACCEPTED
    verdicts = [s.send() for _ in range(30)]
    assert verdicts.count(Verdict.IMPLAUSIBLE_MOTION) == policy.reanchor_after - 1
    assert verdicts[-20:] == [Verdict.ACCEPTED] * 20
    assert s.track.last is not None and s.track.last.x < 1.0


def test_a_flood_is_cut_to_the_rate_limit() -> None:
    policy = TrackPolicy(max_rate_hz=100.0, burst=20)
    track = PeerTrack(policy)
    mono = 10 * NS
    verdicts = [track.offer(i + 1, mono, mono, mono + i * 1_000_000) for i in range(1000)]  # 1 kHz for 1 s
    accepted = verdicts.count(Verdict.ACCEPTED)
    assert 100 <= accepted <= 100 + policy.burst + 1
    assert track.counters.rate_limited == 1000 - accepted


def test_a_message_found_out_of_range_elsewhere_is_refused_as_out_of_bounds() -> None:
    track = PeerTrack()
    assert track.offer(1, NS, NS, NS, 0.0, 0.0, in_range=False) is Verdict.OUT_OF_BOUNDS
    assert track.last is None and track.counters.out_of_bounds == 1


def test_a_restart_is_counted_only_when_the_message_is_taken() -> None:
    s = Stream(PeerTrack())
    for _ in range(30):
        s.send()
    assert s.send(seq=1, stamp_ns=YEAR_2038_NS) is Verdict.STAMP_OUT_OF_WINDOW  # looks like a restart, is a forgery
    assert s.track.counters.restarts == 0
    assert s.send() is Verdict.ACCEPTED and s.track.offset_s == pytest.approx(0.002)


def test_the_fleet_bound_covers_the_fleet_and_not_a_kilometre() -> None:
    from agent.fleetfile import load_fleet
    from agent.peers import fleet_bound_m, point_speed_m_s

    fleet = load_fleet("exp1-square-line")
    bound = fleet_bound_m(fleet)
    assert float(abs(fleet.start_points).max()) + 10.0 < bound < 100.0
    assert point_speed_m_s("waffle_pi", 0.05) == pytest.approx((0.26**2 + (0.05 * 1.82) ** 2) ** 0.5)


def test_a_backlog_delivered_at_once_is_late_and_never_moves_the_clock() -> None:
    s = Stream(PeerTrack())
    for _ in range(100):
        s.send()
    stalled_at = s.t_ns + s.delay_ns
    verdicts = []
    for _ in range(60):  # 3 s of messages held by a stalled receiver, then handed over within 60 us
        s.seq += 1
        s.t_ns += PERIOD_NS
        rx = stalled_at + 3 * NS + s.seq * 1_000
        verdicts.append(s.track.offer(s.seq, s.t_ns, rx, rx - 1_000 * NS, s.x, 0.0))
    assert verdicts.count(Verdict.LATE) == 20 and verdicts[20:] == [Verdict.ACCEPTED] * 40
    assert s.send() is Verdict.ACCEPTED and s.track.age_s(s.mono_now) == 0.0
    assert s.track.counters.clock_jumps == 0 and s.track.counters.rate_limited == 0


def test_a_receiver_that_started_late_takes_the_faster_messages_that_follow() -> None:
    s = Stream(PeerTrack())
    s.delay_ns = 3 * NS  # the first ones sat in a queue while the receiver started
    for _ in range(3):
        assert s.send() is Verdict.ACCEPTED
    s.delay_ns = 2_000_000
    assert all(s.send() is Verdict.ACCEPTED for _ in range(100))
    assert s.track.counters.refused == s.track.counters.clock_jumps == 0
    assert s.track.offset_s == pytest.approx(0.002)
    assert s.send(stamp_ns=YEAR_2038_NS) is Verdict.STAMP_OUT_OF_WINDOW


def test_a_forged_first_stamp_cannot_lock_the_real_ones_out() -> None:
    policy = TrackPolicy(reanchor_after=10)
    s = Stream(PeerTrack(policy))
    assert s.send(stamp_ns=YEAR_2038_NS) is Verdict.ACCEPTED
    verdicts = [s.send() for _ in range(30)]
    assert verdicts[: policy.reanchor_after - 1] == [Verdict.LATE] * (policy.reanchor_after - 1)
    assert verdicts[policy.reanchor_after - 1 :] == [Verdict.ACCEPTED] * 21
    assert s.track.counters.clock_jumps == 1 and s.track.offset_s == pytest.approx(0.002)


def test_stamps_refused_as_ahead_do_not_say_the_receiver_is_behind() -> None:
    """A sender stamping the future is its own problem: it must not hold off another sender's clock step."""
    s = Stream(PeerTrack(TrackPolicy(reanchor_after=10)))
    for _ in range(20):
        s.send()
    assert s.send(stamp_ns=YEAR_2038_NS) is Verdict.STAMP_OUT_OF_WINDOW
    assert not s.track.refusing_late(s.mono_now)
    s.delay_ns += 3 * NS
    assert s.send() is Verdict.LATE and s.track.refusing_late(s.mono_now)


def test_a_backlog_that_grows_is_taken_for_clock_offset_unless_the_clocks_are_bounded() -> None:
    """A link whose delay grows by 10 ms a message, from 2 ms to 2 s, as a starved network process delivers."""
    free, bounded = PeerTrack(TrackPolicy(v_max_m_s=0.3)), PeerTrack(TrackPolicy(v_max_m_s=0.3, clock_bound_s=0.01))
    a, b = Stream(free), Stream(bounded)
    for _ in range(300):  # the last 100 at 2 s: the offset window (64) holds nothing else
        for s in (a, b):
            assert s.send() is Verdict.ACCEPTED
            s.delay_ns = min(s.delay_ns + 10_000_000, 2 * NS)
    assert free.offset_s == bounded.offset_s == pytest.approx(2.0, abs=0.02)  # the backlog, measured as offset
    assert free.age_s(a.mono_now) == free.stale_age_s(a.mono_now) == 0.0  # unbounded: two seconds late look fresh
    assert bounded.age_s(b.mono_now) == 0.0  # prediction keeps the receipt's age
    assert bounded.stale_age_s(b.mono_now) == pytest.approx(2.0 - 0.01, abs=1e-6)  # the timeout sees the delay


@pytest.mark.parametrize("skew_ns", [MINUTES_10, -MINUTES_10])
def test_a_clock_bound_does_not_age_a_sender_ahead_and_ages_one_behind_by_its_skew(skew_ns: int) -> None:
    s = Stream(PeerTrack(TrackPolicy(v_max_m_s=0.3, clock_bound_s=0.01)), skew_ns=skew_ns)
    assert all(s.send() is Verdict.ACCEPTED for _ in range(100))
    # a clock ahead makes every delay look shorter; one behind by more than the bound looks like a lasting delay:
    # the fleet's bound is then wrong, and its robots stop rather than trust the messages
    want = 0.0 if skew_ns > 0 else (-skew_ns + 2_000_000) / NS - 0.01
    assert s.track.stale_age_s(s.mono_now) == pytest.approx(want, abs=1e-6)
