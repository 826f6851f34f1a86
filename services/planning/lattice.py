"""A resolution-complete fallback for PRRT*: breadth-first search over a lattice of poses (x, y, heading).

Why: PRRT* samples, and a way that only a narrow band of headings can take is found by chance.  A gap a few
centimetres wider than the robot's safety circles, with objects on both sides close enough to enter the
ultrasonic zone unless the robot points straight through it, is such a way (mixed_sizes_clear: 0 of 4 searches
of 30 000 iterations found it; this search finds it in one).  As Nav2's Smac lattice planner, but written here
(no such planner in a well-kept Python library) and with the two motions resample_cornered drives and the tree's
edges are checked for: straight along a lattice direction, and turning on the spot.

The lattice is anchored at the robot (cells of CELL metres from its position, so the path starts exactly where
it stands), its headings are the directions of the integer vectors of Chebyshev length RING (32 for RING 4:
7-14 degrees apart; every straight move ends on a cell).  A state is free where the footprint keeps out of every
circle of the ObstacleSet, inside the work area, with no object in its ultrasonic zone; a straight move is free
where its intermediate poses (every cell length) are.  The search is a wavefront over whole boolean arrays
(numpy), one ring of moves per iteration; the path it returns is then shortened greedily (a straight cut where
every pose on it and the turn onto it are free), because 32 headings make a zig-zag of a diagonal.
Static scenes only: the timed checks against walking persons are PRRT*'s.
"""
from __future__ import annotations

import math

import numpy as np

CELL = 0.025          # [m] lattice spacing
RING = 4              # headings: integer vectors of Chebyshev length RING (8 * RING of them)
MAX_STEPS = 600       # wavefront iterations at most (a move or a turn each)
CUT_STEP = 0.025      # [m] a shortcut is checked this densely
SLACK = 0.02          # [m] clearance the checked poses keep: so the exact segment check between them passes, and so
#                       the plan outlives the next map (its estimates move 0.3 mm p99, 7 mm at most, per update and
#                       about 1 cm a second nearing an object: at 5 mm a lattice plan was dropped a cycle after it
#                       was made, and plan and no_path alternated); less where the robot starts nearer than that


def directions(ring: int = RING) -> np.ndarray:
    """(K, 2) integer vectors of Chebyshev length `ring`, by angle from -pi."""
    v = [(dx, dy) for dx in range(-ring, ring + 1) for dy in range(-ring, ring + 1) if max(abs(dx), abs(dy)) == ring]
    v.sort(key=lambda d: math.atan2(d[1], d[0]))
    return np.array(v, dtype=int)


DIRS = directions()
HEADINGS = np.arctan2(DIRS[:, 1], DIRS[:, 0])


def _pose_free(obs, x, y, th, work_area, slack: float = SLACK) -> np.ndarray:
    """Per pose: slack outside every circle of obs (at t = 0: static scenes), inside the work area, zone clear."""
    x, y, th = (np.asarray(a, dtype=float).ravel() for a in np.broadcast_arrays(x, y, th))
    x0, x1, y0, y1 = work_area
    ok = (x >= x0 - 1e-9) & (x <= x1 + 1e-9) & (y >= y0 - 1e-9) & (y <= y1 + 1e-9)
    if len(obs.obstacles) and np.any(ok):
        ok[ok] = obs.clearance(x[ok], y[ok], np.zeros(int(ok.sum()))) > slack
    if obs.zone is not None and len(obs.zone) and np.any(ok):
        ok[ok] = ~obs.zone.blocked(x[ok], y[ok], th[ok])
    return ok


def _shift(a: np.ndarray, di: int, dj: int) -> np.ndarray:
    """out[i + di, j + dj] = a[i, j] (zeros shifted in)."""
    out = np.zeros_like(a)
    ni, nj = a.shape
    si, ti = (slice(0, ni - di), slice(di, ni)) if di >= 0 else (slice(-di, ni), slice(0, ni + di))
    sj, tj = (slice(0, nj - dj), slice(dj, nj)) if dj >= 0 else (slice(-dj, nj), slice(0, nj + dj))
    out[ti, tj] = a[si, sj]
    return out


def lattice_path(pose, goal, goal_radius: float, obs, work_area) -> np.ndarray | None:
    """(N, 2) polyline from the robot's position to within goal_radius of goal, driven straight along each segment
    with turns on the spot at its corners (resample_cornered), or None: no way on the lattice."""
    px, py, pth = (float(v) for v in pose)
    x0, x1, y0, y1 = work_area
    ii = np.arange(math.ceil((x0 - px) / CELL - 1e-9), math.floor((x1 - px) / CELL + 1e-9) + 1)
    jj = np.arange(math.ceil((y0 - py) / CELL - 1e-9), math.floor((y1 - py) / CELL + 1e-9) + 1)
    if not (len(ii) and len(jj) and ii[0] <= 0 <= ii[-1] and jj[0] <= 0 <= jj[-1]):
        return None                                  # the robot is outside the work area
    i0, j0 = int(-ii[0]), int(-jj[0])
    X, Y = np.meshgrid(px + ii * CELL, py + jj * CELL, indexing="ij")
    K, shape = len(DIRS), X.shape
    slack = SLACK
    if len(obs.obstacles):
        slack = max(0.0, min(SLACK, 0.5 * float(obs.clearance(np.array([px]), np.array([py]), np.zeros(1))[0])))
    free = np.empty((K,) + shape, dtype=bool)        # the state (cell, heading k)
    move = np.empty((K,) + shape, dtype=bool)        # the straight move from the cell along DIRS[k]
    for k, (dx, dy) in enumerate(DIRS):
        free[k] = _pose_free(obs, X, Y, HEADINGS[k], work_area, slack).reshape(shape)
    for k, (dx, dy) in enumerate(DIRS):
        ok = free[k] & _shift(free[k], -dx, -dy)     # both ends (the end shifted back onto the start cell)
        for m in range(1, RING):
            f = m / RING
            ok &= _pose_free(obs, X + f * dx * CELL, Y + f * dy * CELL, HEADINGS[k], work_area, slack).reshape(shape)
        move[k] = ok
    goal_cells = np.hypot(X - goal[0], Y - goal[1]) <= goal_radius
    if not np.any(goal_cells):
        return None
    # the start: the robot turns on the spot onto any heading it can reach without sweeping the zone onto an object
    turn_ok = obs.zone.turn_check(px, py, pth) if obs.zone is not None and len(obs.zone) else (lambda _h: True)
    dist = np.full((K,) + shape, -1, dtype=np.int32)
    frontier = np.zeros((K,) + shape, dtype=bool)
    for k in range(K):
        frontier[k, i0, j0] = bool(free[k, i0, j0]) and turn_ok(float(HEADINGS[k]))
    dist[frontier] = 0
    hit = None
    for step in range(1, MAX_STEPS + 1):
        new = np.zeros_like(frontier)
        for k, (dx, dy) in enumerate(DIRS):
            new[k] |= _shift(frontier[k] & move[k], dx, dy)
            new[k] |= (frontier[(k - 1) % K] | frontier[(k + 1) % K]) & free[k]
        new &= dist < 0
        if not new.any():
            return None
        dist[new] = step
        at_goal = new & goal_cells[None]
        if at_goal.any():
            hit = tuple(int(v) for v in np.argwhere(at_goal)[0])
            break
        frontier = new
    if hit is None:
        return None
    # back along decreasing dist: a straight move where one leads here, else a turn
    k, i, j = hit
    cells = [(i, j)]
    while dist[k, i, j] > 0:
        d = dist[k, i, j]
        dx, dy = DIRS[k]
        pi, pj = i - dx, j - dy
        if 0 <= pi < shape[0] and 0 <= pj < shape[1] and dist[k, pi, pj] == d - 1 and move[k, pi, pj]:
            i, j = pi, pj
            cells.append((i, j))
            continue
        k = next(kk for kk in ((k - 1) % K, (k + 1) % K) if dist[kk, i, j] == d - 1)
    cells.reverse()
    poly = np.array([[X[c], Y[c]] for c in cells])
    poly[0] = (px, py)
    return shortcut(poly, pth, obs, work_area, slack)


def _segment_free(a, b, heading_in: float | None, obs, work_area, slack: float = SLACK) -> bool:
    """Straight from a to b (poses every CUT_STEP, heading along it) and the turn on the spot onto it at a."""
    L = float(np.hypot(*(b - a)))
    if L < 1e-9:
        return True
    h = math.atan2(b[1] - a[1], b[0] - a[0])
    if heading_in is not None and obs.zone is not None and len(obs.zone):
        if not obs.zone.turn_check(float(a[0]), float(a[1]), heading_in)(h):
            return False
    f = np.linspace(0.0, 1.0, max(2, int(math.ceil(L / CUT_STEP)) + 1))
    return bool(np.all(_pose_free(obs, a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), h, work_area, slack)))


def shortcut(poly: np.ndarray, heading: float, obs, work_area, slack: float = SLACK) -> np.ndarray:
    """Greedy: from each kept point, the furthest later point that a free straight segment (and the turn onto it,
    and the turn from it onto the next) reaches."""
    # the corners of the lattice path only (a run of moves along one direction is one segment)
    keep = [0]
    for n in range(1, len(poly) - 1):
        d0, d1 = poly[n] - poly[n - 1], poly[n + 1] - poly[n]
        if abs(d0[0] * d1[1] - d0[1] * d1[0]) > 1e-12 or np.dot(d0, d1) < 0:
            keep.append(n)
    keep.append(len(poly) - 1)
    pts = poly[keep]
    out, h_in, a = [pts[0]], heading, 0
    while a < len(pts) - 1:
        b = len(pts) - 1
        while b > a + 1:
            nxt = pts[b + 1] if b + 1 < len(pts) else None
            h = math.atan2(pts[b][1] - pts[a][1], pts[b][0] - pts[a][0])
            if _segment_free(pts[a], pts[b], h_in, obs, work_area, slack) and (
                    nxt is None or _segment_free(pts[b], nxt, h, obs, work_area, slack)):
                break
            b -= 1
        if np.hypot(*(pts[b] - pts[a])) > 1e-9:
            h_in = math.atan2(pts[b][1] - pts[a][1], pts[b][0] - pts[a][0])
        out.append(pts[b])
        a = b
    return np.array(out)
