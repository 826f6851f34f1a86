"""common.geometry: the one angle wrap and the SE(2) transforms."""
import math

import numpy as np

from common.geometry import body_to_world, compose, relative, world_to_body, wrap


def test_wrap_range_is_half_open_at_minus_pi():
    assert wrap(-math.pi) == math.pi
    assert wrap(math.pi) == math.pi
    assert abs(wrap(2 * math.pi + 0.3) - 0.3) < 1e-12
    assert abs(wrap(-0.3 - 4 * math.pi) + 0.3) < 1e-12
    a = np.array([-math.pi, math.pi, 7.0, -7.0, 0.0])
    w = wrap(a)
    assert np.all(w > -math.pi) and np.all(w <= math.pi)
    assert np.allclose(np.cos(w), np.cos(a)) and np.allclose(np.sin(w), np.sin(a))


def test_transforms_invert_each_other():
    pose = (1.0, -2.0, 2.5)
    bx, by = world_to_body(pose, *body_to_world(pose, 0.7, -0.4))
    assert abs(bx - 0.7) < 1e-12 and abs(by + 0.4) < 1e-12
    b = (0.3, 0.2, -1.0)
    back = relative(pose, compose(pose, b))
    assert np.allclose(back, b)
