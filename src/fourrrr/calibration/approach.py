"""What a campaign's approaches let a calibration separate: a reducer's dead band (backlash).

A dead band leaves each joint behind its command on the side it came from, so the same command
lands differently from either side. :func:`approach_statement` says, from the campaign's commands
and where each pose was approached from, what the data can tell about it.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from fourrrr.measure.repeats import repeat_groups
from fourrrr.model.joint_basis import approach_direction

FROM_HOME_TEXT = (
    "approach: every pose from home. Each joint's approach direction is then fixed by its angle (the side "
    "of the home angle it lies on), so a reducer's dead band shows only as a step at the home angle: a fit "
    "tells it from a smooth joint error by that step alone, cannot tell it from a step-like error of the "
    "joint at that angle, and what a move from anywhere else does is the model's extrapolation. To measure "
    "it, approach each pose from both sides (--plan direction-varied)."
)


def both_sides(targets: npt.ArrayLike, alpha_cmd: npt.ArrayLike, approach_cmd: npt.ArrayLike) -> npt.NDArray[np.bool_]:
    """Per distinct target (in order of first row), whether every joint reached it from both sides
    among its rows: shape (k,). targets (m, 3); alpha_cmd, approach_cmd (m, n) [rad]."""
    s = approach_direction(alpha_cmd, approach_cmd)
    group = repeat_groups(targets)
    k = int(group.max()) + 1 if group.size else 0
    up = np.zeros((k, s.shape[1]), dtype=bool)
    down = np.zeros_like(up)
    np.logical_or.at(up, group, s > 0)
    np.logical_or.at(down, group, s < 0)
    return np.asarray(np.all(up & down, axis=1))


def approach_statement(targets: npt.ArrayLike, alpha_cmd: npt.ArrayLike, approach_cmd: npt.ArrayLike | None) -> str:
    """One paragraph: what the campaign's approaches (``approach_cmd`` (m, n) [rad]; None: every pose from
    home) let a fit separate of a dead band."""
    if approach_cmd is None:
        return FROM_HOME_TEXT
    sides = both_sides(targets, alpha_cmd, approach_cmd)
    if not sides.any():
        return (
            f"approach: recorded, but none of the {sides.size} targets was reached from both sides on every "
            "joint: as from home, a dead band is told from a smooth joint error only by the steps where the "
            "directions change, and a move from elsewhere is the model's extrapolation."
        )
    return (
        f"approach: {int(sides.sum())} of {sides.size} targets reached from both sides on every joint: a dead "
        "band is measured there, as the difference between the two approaches (the +backlash candidates of "
        "the learned model's cross-validation read it)."
    )
