"""Why a trial of a batch was frozen (``BatchRun.status``; ``State.trials[:, STATUS]`` in the kernels): the codes
and their names, without the kernels."""

from __future__ import annotations

OK = 0
LEFT_DOMAIN = 1
"""A connected pair reached ``delta`` (the substep would have to shrink below ``kernels.step.MIN_SUBSTEP_S``)."""
MEASURED_INSIDE = 2
"""An agent measured a neighbour at or inside ``delta`` (stale or noisy data): the law is undefined there."""
NON_FINITE = 3
PADDING = 4
"""A lane that holds no trial (the last block is padded)."""
SUBSTEP_LIMIT = 5
"""More than ``kernels.step.MAX_SUBSTEPS_PER_STEP`` substeps in one output step. Seen when a connected pair is held
against ``delta`` (saturated unicycles that the law pushes apart faster than they can move: the bounded substeps
would approach the barrier forever), and when a start is so spread out that the field's speeds (the area term
grows like ``K |l|^3``) need microsecond steps."""
STATUS_NAMES = {
    OK: "ok",
    LEFT_DOMAIN: "left_domain",
    MEASURED_INSIDE: "measured_inside",
    NON_FINITE: "non_finite",
    SUBSTEP_LIMIT: "substep_limit",
}
