"""The batch kernels' data: the blocked layout of the state and the groups of arrays and settings they work on.

Trials are cut into blocks of ``lanes`` trials. Per-agent values live in ``State.agents[block, field, agent, lane]``
(the safety filter's in ``State.guard[block, guard field, agent, lane]``) and per-trial ones in
``State.trials[block, scalar, lane]`` (the field and scalar indices below), so the innermost loops run over trials
and vectorise.

The kernels take named tuples (:class:`State`, :class:`Law`, :class:`Robot`, :class:`Network`, :class:`Integrator`,
:class:`Safety`, :class:`Round`, all gathered in :class:`Batch`), which numba compiles to plain structures; from
Python, the :class:`BatchHandle` of a batch (see :func:`handle`).
"""

from __future__ import annotations

import hashlib
import inspect
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numba as nb
import numpy as np
from numba.core import types
from numba.experimental import structref
from numba.extending import overload
from numpy.typing import NDArray

from agent import elementwise as ew
from agent import kinematics, law, safety
from agent import metrics as agent_metrics
from agent import predict as agent_predict
from agent.types import BoolArray, FloatArray, IntArray
from simfleet.batch.status import LEFT_DOMAIN as LEFT_DOMAIN  # the status codes of State.trials[:, STATUS]
from simfleet.batch.status import MEASURED_INSIDE as MEASURED_INSIDE
from simfleet.batch.status import NON_FINITE as NON_FINITE
from simfleet.batch.status import OK as OK
from simfleet.batch.status import PADDING as PADDING
from simfleet.batch.status import STATUS_NAMES as STATUS_NAMES
from simfleet.batch.status import SUBSTEP_LIMIT as SUBSTEP_LIMIT

jit = nb.njit(cache=True, nogil=True, error_model="numpy")
"""The kernels' compilation: cached, without the GIL, numpy's division semantics (Python's checks stop the
vectoriser)."""
inline = nb.njit(cache=True, inline="always", error_model="numpy")


def _compiled_as(helper: Callable[..., object]) -> Callable[[Callable[..., object]], object]:
    """Compile calls to the law's scalar-or-array ``helper`` as the numpy form ``impl`` (its Python body picks a
    plain-Python path for Python floats by their type, which numba cannot)."""

    def register(impl: Callable[..., object]) -> object:
        def typer(*args: object) -> Callable[..., object]:
            return impl

        typer.__signature__ = inspect.signature(impl)  # type: ignore[attr-defined]  # numba matches the two
        return overload(helper, inline="always")(typer)

    return register


for _leaf in (kinematics.body_velocity, kinematics.control_point_velocity_xy, kinematics.saturated_command):
    _compiled_as(_leaf)(_leaf)  # elementwise functions that others call: compiled from their own source


@_compiled_as(law._pow2)
def _pow2(n):  # type: ignore[no-untyped-def]
    return law._POW2[np.int64(n)]


_compiled_as(ew.sqrt)(lambda v: np.sqrt(v))
_compiled_as(ew.fabs)(lambda x: np.abs(x))
_compiled_as(ew.minimum)(lambda a, b: np.minimum(a, b))
_compiled_as(ew.maximum)(lambda a, b: np.maximum(a, b))
_compiled_as(ew.fmax)(lambda a, b: np.fmax(a, b))
_compiled_as(ew.floor)(lambda x: np.floor(x))
_compiled_as(ew.copysign)(lambda y, x: np.copysign(y, x))

# ---- per-agent fields of State.agents[block, field, agent, lane] ----------------------------------------------------
X, Y, TH = 0, 1, 2
"""Pose (m, m, rad)."""
X_START, Y_START, TH_START = 3, 4, 5
"""The pose at the start of the current substep."""
DX, DY, DTH = 6, 7, 8
"""Pose rate (m/s, m/s, rad/s) at the last evaluation."""
DX_START, DY_START, DTH_START = 9, 10, 11
"""Pose rate at the start of the current substep (Heun's first slope)."""
PX, PY = 12, 13
"""Control point (m): the position the law sees (the pose's own for holonomic robots)."""
UX, UY = 14, 15
"""The law's ``pdot`` (m/s) at the last evaluation."""
STIFFNESS = 16
"""Bound (1/s) on the field's Jacobian at the agent (:func:`agent.law.pair_stiffness` and ``area_stiffness``)."""
COS, SIN = 17, 18
"""Heading cosine and sine (unicycles)."""
N_FIELDS = 19
POSE_FIELDS = (X, Y, TH)

# ---- per-trial scalars of State.trials[block, scalar, lane] ---------------------------------------------------------
SUBSTEP = 0
"""The current substep (s)."""
REMAINING = 1
"""Time (s) left in the current output step."""
STATUS = 2
"""``OK`` or why the trial was frozen (the status codes below)."""
SUBSTEPS = 3
"""Accepted substeps since the start."""
MODE = 4
"""What the last evaluated state is to the integrator (``kernels.step.EVAL_NEEDED`` ...)."""
DONE = 5
"""1 when the trial has finished the current output step."""
MIN_DIST2 = 6
"""Smallest squared distance (m^2) between any two agents after any output step so far."""
SPEED = 7
"""Largest agent speed (m/s) at the last evaluation (for unicycles the bound ``|v| + L |w|``)."""
GAP = 8
"""Smallest ``distance - delta`` (m) over the views the agents evaluated (their measurements when measured)."""
TRUE_GAP = 9
"""Smallest ``distance - delta`` (m) over the edges at the true positions."""
STIFFNESS_MAX = 10
"""Largest agent :data:`STIFFNESS` (1/s) at the last evaluation."""
TURN_RATE = 11
"""Largest ``|w|`` (rad/s) at the last evaluation (unicycles)."""
FINITE = 12
"""1 when the last evaluation was finite."""
ACTION = 13
"""What the integrator does to the pose next (``kernels.step.KEEP`` ...)."""
STEP = 14
"""The output step the trial is in."""
LEFT_AT = 15
"""The output step during which the trial was frozen."""
STEP_SUBSTEPS = 16
"""Substeps accepted in the current output step."""
SAFETY_ACTIVE = 17
"""Agent-steps (agents x output steps) in which the safety filter changed a nominal velocity."""
SAFETY_INFEASIBLE = 18
"""Agent-steps in which the filter's constraints could not all be met (a pair already inside its clearance)."""
ESCAPES = 19
"""Deadlock escapes started."""
N_SCALARS = 20

# ---- the safety filter's per-agent fields of State.guard[block, guard field, agent, lane] ----------------------------
NOMINAL_UX, NOMINAL_UY = 0, 1
"""The nominal velocity (m/s) of the control point at the substep's start: the law's, a unicycle's saturated."""
NOMINAL_SPEED = 2
"""Its magnitude (m/s), written only where a barrier row binds it (the deadlock clocks read it only there)."""
HELD_UX, HELD_UY = 3, 4
"""The filtered velocity (m/s) the control point holds over the substep."""
BLOCKED = 5
"""1 when a barrier row bound the nominal velocity at the substep's start."""
INFEASIBLE = 6
"""1 when the filter's rows could not all be met at the substep's start."""
STALL_S = 7
"""Deadlock clock: how long (s) the filter has held the agent nearly still (``agent.safety.escape_update``)."""
ESCAPE_LEFT_S = 8
"""Deadlock clock: time (s) left in the current escape."""
ACTIVE_IN_STEP = 9
"""1 when the filter changed the agent's velocity in an accepted substep of the current output step."""
INFEASIBLE_IN_STEP = 10
"""1 when an accepted substep of the current output step was infeasible for the agent."""
START_PX, START_PY = 11, 12
"""Control point (m) at the substep's start."""
START_COS, START_SIN = 13, 14
"""Heading cosine and sine at the substep's start (unicycles)."""
PLAIN_SPEED = 15
"""Speed (m/s) the filter lets through of the unturned nominal velocity (0 when no barrier row binds it): what
the deadlock clocks judge, as in ``agent.safety.FleetFilter.step``."""
N_GUARD = 16


class State(NamedTuple):
    """Every trial's state, in blocks of lanes (changed in place by the kernels)."""

    agents: FloatArray
    """``[block, field, agent, lane]``, the per-agent fields above."""
    trials: FloatArray
    """``[block, scalar, lane]``, the per-trial scalars above."""
    heard: FloatArray
    """``[block, receiver, sender, xy, lane]``: the position (m) each agent last received from each other one (only
    with the network model; else ``[block, 1, 1, 2, lane]`` unused)."""
    history: FloatArray
    """``[block, step % depth, agent, xy (, vx vy), lane]``: the control points (m) sent at the last ``depth``
    output steps, ``depth`` = the network's delay + 1 (only with the network model); with prediction also the
    velocity (m/s) each message carries, and ``depth`` one more."""
    heard_msg: FloatArray
    """``[block, receiver, sender, (x, y, vx, vy, age origin step), lane]``: the message each agent holds from each
    other one, with the output step its age counts from (``-1`` before any); only with prediction, else
    ``[block, 1, 1, 5, lane]`` unused."""
    seeds: NDArray[np.uint64]
    """``[block, lane]``: each trial's seed (the network's random numbers)."""
    guard: FloatArray
    """``[block, guard field, agent, lane]``: the safety filter's per-agent fields above (``[block, N_GUARD, 1, lane]``
    unused when the filter is off)."""
    body_min2: FloatArray
    """``[block, pair, lane]``: smallest squared distance (m^2) between the bodies' centres of each pair
    (:attr:`Safety.pair_a` and ``pair_b``) after any output step so far."""


class Law(NamedTuple):
    """The law's parameters over the formation's graph (:class:`agent.law.LawGraph` as flat arrays)."""

    delta: float
    """Collision distance (m)."""
    edge_a: IntArray
    """First agent of each edge."""
    edge_b: IntArray
    """Second agent of each edge."""
    edge_k: FloatArray
    """Each edge's ``k`` (m), which sets its desired length."""
    edge_alpha: FloatArray
    """Each edge's gain ``alpha``."""
    tri_i: IntArray
    """First vertex of each triplet (empty for the conventional method)."""
    tri_j: IntArray
    tri_k: IntArray
    tri_gain: FloatArray
    """Each triplet's area gain ``K``."""
    tri_area: FloatArray
    """Each triplet's desired signed area ``Z*`` (m^2)."""
    use_area: bool
    """Whether the triplet terms apply (the proposed method)."""


class Robot(NamedTuple):
    """The robot model."""

    unicycle: bool
    L: float
    """Control point's offset (m) ahead of the axle; 0 for holonomic robots."""
    v_max: float
    """Unicycle speed limit (m/s); ``inf`` for none."""
    w_max: float
    """Unicycle turn-rate limit (rad/s); ``inf`` for none."""


class Network(NamedTuple):
    """What the agents' measurements of their neighbours go through (:mod:`simfleet.batch.kernels.net`)."""

    measured: bool
    """Whether agents see received positions (each edge then has two views) rather than the true ones."""
    receivers: IntArray
    """Receiving agent of each directed link."""
    senders: IntArray
    """Sending agent of each directed link."""
    delay_steps: int
    """Latency in output steps."""
    loss: float
    """Probability (0..1) that one message is lost."""
    noise_m: float
    """Standard deviation (m) of the noise on each received coordinate."""
    predict: int
    """0: no prediction; 1: by the age since receipt; 2: by the age since sending (``PREDICTIONS``' order)."""
    predict_cap_s: float
    """Longest age (s) a held position is predicted by."""
    dt: float
    """Output step (s), the unit of the messages' ages."""


class Integrator(NamedTuple):
    """The output step and the substeps' method (:mod:`simfleet.batch.kernels.step`)."""

    dt: float
    """Output step (s)."""
    order: int
    """1: explicit Euler substeps; 2: Heun's explicit trapezoid."""
    feed: FloatArray
    """(2,) m/s: the virtual leader's velocity held over the current output step and added to every agent's field
    (a moving formation, ``BatchSpec.reference``; zero while it holds still). Set before each step."""


class Safety(NamedTuple):
    """The safety filter's settings (``agent.safety.SafetyParams``), the robots' limits as its rows, and what the
    clearance metrics measure (:mod:`simfleet.batch.kernels.safety`)."""

    enabled: bool
    clearance: float
    """Clearance (m) between any two control points."""
    gamma: float
    """Barrier rate (1/s)."""
    share: float
    """Each agent's part of a pair's constraint."""
    sensing_range2: float
    """Squared sensing range (m^2)."""
    escape: bool
    escape_angle: float
    """Clockwise turn (rad) of the nominal velocity during an escape."""
    escape_s: float
    stall_ratio: float
    stall_speed: float
    """m/s."""
    stall_hold_s: float
    release_ratio: float
    """An escape ends once the filter lets this part of the unturned nominal speed through."""
    saturated: bool
    """Whether a unicycle's nominal velocity is its saturated command's (``v_max`` or ``w_max`` finite)."""
    lateral_max: float
    """A unicycle's ``L w_max`` (m/s) for its box rows; ``inf`` for none (``Robot.v_max`` is the other side)."""
    disc_v_max: float
    """A holonomic robot's speed limit (m/s) as a polygon of ``agent.safety.DISC_SIDES`` rows; ``inf`` for none."""
    axle_bodies: bool
    """Whether the bodies are centred at the axle midpoints (robots with a footprint) or at the control points."""
    pair_a: IntArray
    """First agent of every pair ``a < b`` (``np.triu_indices`` order)."""
    pair_b: IntArray


class Round(NamedTuple):
    """A round (an evaluation of the field at every active trial's current state): its blocks and distances."""

    blocks: IntArray
    """The blocks of this round in its first ``m`` entries (``m`` is passed along)."""
    active: BoolArray
    """``[block]``: whether any trial of the block still needs rounds in the current output step."""
    dist: FloatArray
    """``[row, view, lane]``: each view's distance (m) in the ``row``-th block of the round. A view is one agent's
    measurement of one neighbour: one per edge when positions are exact (both ends see the same distance), two
    per edge (``2e``: ``edge_a`` sees ``edge_b``, ``2e + 1`` the other way) when measured."""
    sinh: FloatArray
    """:func:`agent.law.pair_sinh` of each view's distance, in the layout of ``dist``."""
    view_k: FloatArray
    """Each view's ``k`` (m), in the layout of ``dist``."""
    rows: FloatArray
    """``[3, row]``: one agent's half-planes ``rows[0] u_x + rows[1] u_y >= rows[2]`` for the filter's QP (scratch)."""
    lane: FloatArray
    """``[lane]``: one value per lane of a block (scratch of the safety filter's block functions)."""


class Batch(NamedTuple):
    """All the kernels work on."""

    state: State
    law: Law
    robot: Robot
    network: Network
    integrator: Integrator
    safety: Safety
    round: Round


@structref.register
class BatchHandleType(types.StructRef):
    """numba's type of :class:`BatchHandle`."""


class BatchHandle(structref.StructRefProxy):
    """A :class:`Batch` as one compiled object, what the kernels take from Python (make it with :func:`handle`).

    It refers to the very arrays of the batch, so the kernels change them in place.
    """


structref.define_proxy(BatchHandle, BatchHandleType, ["batch"])  # type: ignore[no-untyped-call]


@jit
def _new_handle(batch):  # type: ignore[no-untyped-def]
    return BatchHandle(batch)  # type: ignore[no-untyped-call]


def handle(batch: Batch) -> BatchHandle:
    """The handle of ``batch`` for the kernels called from Python.

    numba types a named tuple argument in Python, field by field, at every call: for a :class:`Batch` about as
    long as a whole output step of one hexagon fleet. A handle is typed by one attribute lookup and passed as one
    pointer; the kernels then read the batch out of it once per call.
    """
    new: BatchHandle = _new_handle(batch)
    return new


def purge_stale_cache(folder: Path, stamp: str) -> bool:
    """Drop numba's cached kernels in ``folder`` unless they were compiled with the source whose hash is ``stamp``.

    numba checks only a cached function's own source file, while the kernels inline ``agent.law``'s,
    ``agent.kinematics``' and ``agent.safety``'s functions and compile each other's into themselves (a change to
    ``kernels/safety.py`` alone would leave ``kernels/step.py``'s cached kernels running the old filter). Returns
    whether anything was dropped.
    """
    marker = folder / "kernels.law-stamp"
    try:
        if marker.read_text() == stamp:
            return False
    except OSError:
        pass
    stale = [*folder.glob("*.nbi"), *folder.glob("*.nbc")]
    for f in stale:
        f.unlink(missing_ok=True)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        marker.write_text(stamp)
    except OSError:
        pass
    return bool(stale)


def stamp_sources() -> list[Path]:
    """The sources the kernels compile: those they inline, this file's overloads and every kernel module."""
    kernels = sorted(Path(__file__).parent.glob("*.py"))
    status = Path(__file__).parents[1] / "status.py"  # its codes are compiled in as constants
    return [Path(str(m.__file__)) for m in (law, kinematics, safety, ew, agent_metrics, agent_predict)] + [
        status,
        *kernels,
    ]


def law_stamp() -> str:
    """Hash of :func:`stamp_sources`."""
    return hashlib.sha256(b"".join(f.read_bytes() for f in stamp_sources())).hexdigest()


def _cache_folder() -> Path | None:
    path = getattr(getattr(_new_handle, "_cache", None), "_cache_path", None)
    return None if path is None else Path(path)


_folder = _cache_folder()
if _folder is not None:
    purge_stale_cache(_folder, law_stamp())
