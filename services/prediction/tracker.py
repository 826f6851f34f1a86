"""Prediction's own short-memory tracker, used when Mapping is off: p_obj + the robot pose -> observations with
ids, so the predictor can fit a velocity per object without the map.

Per update:
1. range gate (sqrt(x² + y²) <= range_max; a slot at exactly (0, 0) is the robot's "no detection" filler and
   is skipped), then the world frame with the robot pose at the detection time;
2. forgetting: a track not matched for more than `memory` seconds (stamp − last_seen > memory) is dropped;
   a later detection of that object starts a new id;
3. one-to-one association within motion_max (`common.association.associate`, same label only); a matched
   track takes the detection's raw position (no averaging: the predictor's least-squares fit does the
   smoothing, and an average would lag a walker); an unmatched detection starts a track with the next id
   (1, 2, 3, ..., never reused).
The observations returned are the tracks detected in this update, ids ascending.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from common.association import associate
from common.geometry import body_to_world

from .linear import Observation


@dataclass
class _Track:
    x: float
    y: float
    label: str
    last_seen: float
    radius: float = 0.0


class PObjTracker:
    """`update(detections, pose, stamp) -> list[Observation]`.

    detections: objects with x, y (base_link, m) and label (common.messages.ObjectPosition); pose: robot
    (x, y, theta) in the world frame at `stamp`, the detections' time."""

    def __init__(self, range_max: float, motion_max: float, memory: float = 1.0):
        self.range_max, self.motion_max, self.memory = range_max, motion_max, memory
        self._tracks: dict[int, _Track] = {}       # id -> track, ids ascending (insertion order)
        self._next_id = 1

    def update(self, detections, pose, stamp: float) -> list[Observation]:
        stamp = float(stamp)
        dets, radii = [], []
        for d in detections:
            x, y = float(d.x), float(d.y)
            if (x == 0.0 and y == 0.0) or math.hypot(x, y) > self.range_max:
                continue
            wx, wy = body_to_world(pose, x, y)
            dets.append((wx, wy, getattr(d, "label", "object")))
            radii.append(float(getattr(d, "radius", 0.0) or 0.0))

        # forgotten before the association, so an expired track is not revived by this detection
        for id_ in [i for i, tr in self._tracks.items() if stamp - tr.last_seen > self.memory]:
            del self._tracks[id_]

        ids = list(self._tracks)
        matched = set()
        for r, c in associate(dets, [(tr.x, tr.y, tr.label) for tr in self._tracks.values()], self.motion_max):
            tr = self._tracks[ids[c]]
            tr.x, tr.y = dets[r][0], dets[r][1]
            tr.radius = radii[r] or tr.radius
            # a detection older than the track's newest keeps last_seen (stamps may come out of order)
            tr.last_seen = max(tr.last_seen, stamp)
            matched.add(r)
        for r, (wx, wy, label) in enumerate(dets):
            if r not in matched:
                self._tracks[self._next_id] = _Track(wx, wy, label, stamp, radii[r])
                self._next_id += 1
        return [Observation(id_, tr.last_seen, tr.x, tr.y, tr.label, tr.radius)
                for id_, tr in sorted(self._tracks.items()) if tr.last_seen == stamp]
