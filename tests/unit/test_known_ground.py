"""Step 2b's record of the ground the depth camera has seen (services/loomo_gateway/known_ground.py)."""
import math

import numpy as np

from services.loomo_gateway.known_ground import KnownGround


def test_the_cone_is_seen_the_shadow_behind_a_body_and_the_ground_outside_are_not():
    g = KnownGround(fov_half=0.47, see_range=6.0, footprint=0.25, seen_time=0.5)
    g.observe((0.0, 0.0, 0.0), [(2.0, 0.0, 0.3)], now=0.0)
    later = 1.0
    assert not g.unknown([1.0], [0.0], later)[0]                       # ahead, before the body
    assert g.unknown([3.0], [0.0], later)[0]                           # behind it, along the same rays
    assert not g.unknown([3.0], [1.0], later)[0]                       # beside its shadow, inside the cone (18°)
    assert g.unknown([0.5], [1.0], later)[0]                           # outside the cone (63°)
    assert not g.unknown([0.0], [0.2], later)[0]                       # where the robot stands
    assert g.unknown([1.0], [0.0], 0.2)[0]                             # seen, but not seen_time ago yet
    assert g.unknown([40.0], [0.0], later)[0]                          # outside the grid
    # seen from elsewhere, the shadow's ground is known
    g.observe((3.0, 2.0, -math.pi / 2), [], now=0.5)
    assert not g.unknown([3.0], [0.0], 1.5)[0]
    assert np.all(g.unknown(np.array([0.5, 1.0]), np.array([1.0, 0.0]), later) == [True, False])
