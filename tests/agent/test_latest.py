"""The newest-only handoff: the latest item wins, the replaced ones are counted, a closed slot wakes its taker."""

from __future__ import annotations

import threading

from agent.latest import LatestSlot


def test_the_latest_item_is_taken_and_the_ones_it_replaced_are_counted() -> None:
    slot: LatestSlot[int] = LatestSlot()
    for i in range(5):
        slot.put(i)
    assert slot.take(0.0) == 4
    assert slot.take(0.0) is None  # nothing new: a timeout, not an old item again
    assert slot.superseded == 4


def test_a_waiting_taker_wakes_on_a_put_and_on_close() -> None:
    slot: LatestSlot[str] = LatestSlot()
    got: list[str | None] = []
    taker = threading.Thread(target=lambda: got.extend([slot.take(), slot.take()]))
    taker.start()
    slot.put("a")  # taken by the first take, whether it was already waiting or not
    slot.close()  # the second take returns None instead of waiting for ever
    taker.join(timeout=20.0)
    assert not taker.is_alive() and got == ["a", None]
    slot.put("b")
    assert slot.take() is None and slot.closed
