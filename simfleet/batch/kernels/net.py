"""Compiled network model of the batch simulator: delayed, lossy, noisy measurements of neighbours.

Agent ``r`` hears agent ``s`` over a directed link with a delay of ``delay_steps`` output steps and a Bernoulli loss
per message (the last received value is held), plus Gaussian noise (m) per coordinate; its own position is
exact, and messages are sampled once per output step. With prediction, a held position is moved on by
``agent.predict.predicted_point`` itself, compiled. The random numbers come from a counter-based hash of
(trial seed, send step, link, stream), so they do not depend on which other trials share the batch.
"""

from __future__ import annotations

import math

import numpy as np

from agent import predict as agent_predict
from simfleet.batch.kernels.layout import OK, PX, PY, STATUS, inline, jit

predicted_point = inline(agent_predict.predicted_point)

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_TWO_M53 = 1.0 / 9007199254740992.0


@jit
def _mix64(x: np.uint64) -> np.uint64:
    """splitmix64's finalizer: a bijective 64-bit hash."""
    x = (x ^ (x >> _S30)) * _M1
    x = (x ^ (x >> _S27)) * _M2
    return x ^ (x >> _S31)


@jit
def uniform01(seed: np.uint64, step: int, link: int, stream: int) -> float:
    """A uniform number in [0, 1) from the counter (seed, step, link, stream)."""
    h = _mix64(seed + _GOLDEN * np.uint64(step + 1))
    h = _mix64(h ^ (np.uint64(link) * _M1 + np.uint64(stream) * _GOLDEN))
    return float(h >> _S11) * _TWO_M53


@jit
def receive(state, network, b, step):  # type: ignore[no-untyped-def]
    """Deliver block ``b``'s messages of output step ``step`` to its running trials.

    Every agent sends its control point (with prediction, also the velocity it drove over the step before); each
    link hears its sender ``delay_steps`` steps ago unless that message is lost, and then holds the last value it
    received. With prediction, what each agent sees of each other one is then that held position moved on by its
    velocity times its age (since sending or since receipt), at most ``predict_cap_s``.
    """
    agents, trials, heard, history = state.agents, state.trials, state.heard, state.history
    msg = state.heard_msg
    n, lanes = agents.shape[2], agents.shape[3]
    depth = history.shape[1]
    slot = step % depth
    sent = step - network.delay_steps
    predict = network.predict
    for t in range(lanes):
        if trials[b, STATUS, t] != OK:
            continue
        for i in range(n):
            history[b, slot, i, 0, t] = agents[b, PX, i, t]
            history[b, slot, i, 1, t] = agents[b, PY, i, t]
            if predict != 0:
                if step > 0:
                    prev = (step - 1) % depth
                    history[b, slot, i, 2, t] = (agents[b, PX, i, t] - history[b, prev, i, 0, t]) / network.dt
                    history[b, slot, i, 3, t] = (agents[b, PY, i, t] - history[b, prev, i, 1, t]) / network.dt
                else:
                    history[b, slot, i, 2, t] = 0.0
                    history[b, slot, i, 3, t] = 0.0
        if sent < 0:
            continue
        seed = state.seeds[b, t]
        for m in range(network.receivers.shape[0]):
            r = network.receivers[m]
            s = network.senders[m]
            link = r * n + s
            if network.loss > 0.0 and uniform01(seed, sent, link, 0) < network.loss:
                continue
            qx = history[b, sent % depth, s, 0, t]
            qy = history[b, sent % depth, s, 1, t]
            if network.noise_m > 0.0:
                rad = network.noise_m * math.sqrt(-2.0 * math.log(1.0 - uniform01(seed, sent, link, 1)))
                ang = 2.0 * math.pi * uniform01(seed, sent, link, 2)
                qx += rad * math.cos(ang)
                qy += rad * math.sin(ang)
            heard[b, r, s, 0, t] = qx
            heard[b, r, s, 1, t] = qy
            if predict != 0:
                msg[b, r, s, 0, t] = qx
                msg[b, r, s, 1, t] = qy
                msg[b, r, s, 2, t] = history[b, sent % depth, s, 2, t]
                msg[b, r, s, 3, t] = history[b, sent % depth, s, 3, t]
                msg[b, r, s, 4, t] = float(sent if predict == 2 else step)
        if predict != 0:
            for m in range(network.receivers.shape[0]):
                r = network.receivers[m]
                s = network.senders[m]
                origin = msg[b, r, s, 4, t]
                if origin < 0.0:
                    continue
                heard[b, r, s, 0, t], heard[b, r, s, 1, t] = predicted_point(
                    msg[b, r, s, 0, t], msg[b, r, s, 1, t], msg[b, r, s, 2, t], msg[b, r, s, 3, t],
                    (step - origin) * network.dt, network.predict_cap_s,
                )  # fmt: skip
