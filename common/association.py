"""Gated one-to-one association of detections with tracked targets, shared by Mapping (estimation) and the
short-memory tracker of Prediction.

The distances between detections and targets of the same label form a cost matrix;
`scipy.optimize.linear_sum_assignment` gives the assignment of least total distance, and only pairs within the
target's gate count.  So two detections never update the same target and two close targets stay two.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

# The cost of a pair outside its gate (or of different labels): larger than any real distance, so the solver
# never prefers it, but finite, as linear_sum_assignment needs a feasible full assignment.
_GATED_COST = 1e6


def associate(detections: Sequence[tuple[float, float, str]], targets: Sequence[tuple[float, float, str]],
              gates: Sequence[float] | float) -> list[tuple[int, int]]:
    """Pairs (detection index, target index), detection indices ascending.

    detections, targets: (x, y, label) in one frame; gates: the association radius of each target, or one
    for all.  A pair counts only when its labels are equal and its distance is <= the target's gate."""
    if len(detections) == 0 or len(targets) == 0:
        return []
    D = np.array([[math.hypot(dx - tx, dy - ty) if d_label == t_label else np.inf
                   for tx, ty, t_label in targets] for dx, dy, d_label in detections])
    gate = np.broadcast_to(np.asarray(gates, dtype=float), (len(targets),))[None, :]
    rows, cols = linear_sum_assignment(np.where(D <= gate, D, _GATED_COST))
    return [(int(r), int(c)) for r, c in zip(rows, cols) if D[r, c] <= gate[0, c]]
