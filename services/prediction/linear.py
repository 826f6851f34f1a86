"""Prediction (paper §3.3): tracked observations (id, t, x, y in the world frame) -> trajectories.

`ConstantVelocityPredictor` ("linear"), paper Eq. 8-9 per id:
* the last n_past observations (t, x, y) of each id are kept; an observation is appended only when its
  time is newer than the id's last one (a map re-publishing an unchanged object adds nothing);
* velocity = least-squares slope of x(t) and y(t) over those observations with their real stamps (not an
  assumed Δt_perc; with two observations this is exactly Eq. 8).  One observation: zero velocity.
  No acceleration term (paper: position noise makes it run away).  When the newest observation carries the
  map's tracked velocity (map_obj vx, vy with v_std > 0: the tracking map's Kalman filter), that one is taken,
  with σ_v = max(sigma_v_min, v_std): the filter gates the outliers that bend a fit over a few points (seen: a
  0.45 m outlier turned a standing person's fitted velocity into 0.53 m/s away from the robot's path, while the
  filter said 0.02 m/s);
* trajectory: points at τ = linspace(0, horizon, n_pred + 1) after `now` (the current point plus n_pred
  predictions), x(τ) = x_k + v·(now − t_k + τ) with (t_k, x_k) the newest observation: Eq. 9, carried
  from the observation's time to the publishing time so the point times are real;
* uncertainty: each point carries σ(τ) = sqrt(σ_p² + (σ_v·(now − t_k + τ))²), the position error of a
  constant-velocity extrapolation whose velocity is off by σ_v, grown from the observation's time.
  σ_v = max(sigma_v_min, the standard error of the fitted slope); sigma_v_min is the floor for what the fit
  cannot see: a walker changes speed and direction, and the map's positions are filtered, so their
  residuals understate the velocity error.  The planner widens a person's safety circle by this (planning
  .sigma_scale), so a track the camera lost for seconds is kept clear of by more than one just seen;
* staleness: an id whose newest observation is older than stale_after seconds is not predicted any more
  and its history is dropped (a later observation starts afresh with zero velocity).  The default, 1 s,
  is five perception periods: a missed detection or two keeps the track, a lost object stops being
  extrapolated before the error (v·1 s) outgrows the planner's safety radius.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from common.messages import TrajPoint, Trajectory


@dataclass(frozen=True)
class Observation:
    id: int
    t: float           # observation time (pipeline clock) [s]
    x: float           # world frame [m]
    y: float
    label: str = "object"
    radius: float = 0.0   # estimated object radius [m] (0: not estimated), passed on to t_obj
    vx: float = 0.0       # the map's tracked velocity [m/s] (map_obj), world frame ...
    vy: float = 0.0
    v_std: float = 0.0    # ... and its 1-σ; 0: not tracked (the fit over the observations decides)


def ls_velocity(t: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Least-squares slope of p (N x 2) against t (N): (vx, vy); zero if the times do not spread."""
    return ls_velocity_with_error(t, p)[0]


def ls_velocity_with_error(t: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, float]:
    """(slope (vx, vy), its standard error per axis [m/s], the larger of x and y): the slope's error is
    s / sqrt(Σ(t − t̄)²) with s² the residual variance (N − 2 degrees of freedom); 0 with N <= 2 (an exact
    fit), inf when the times do not spread."""
    if len(t) < 2:
        return np.zeros(2), math.inf
    tc = t - t.mean()
    s = float(tc @ tc)
    if s < 1e-12:
        return np.zeros(2), math.inf
    pc = p - p.mean(axis=0)
    v = tc @ pc / s
    if len(t) <= 2:
        return v, 0.0
    res = pc - np.outer(tc, v)
    var = np.sum(res ** 2, axis=0) / (len(t) - 2)
    return v, float(math.sqrt(float(np.max(var)) / s))


STATIC_LABELS = ("object",)     # classes that do not move (common.messages: "object" = a static marker)


class ConstantVelocityPredictor:
    """`update(observations, now) -> list[Trajectory]`: add the new observations, predict every fresh id."""

    name = "linear"

    def __init__(self, horizon: float = 2.0, n_pred: int = 2, n_past: int = 2, stale_after: float = 1.0,
                 sigma_p: float = 0.05, sigma_v_min: float = 0.1):
        if horizon <= 0 or n_pred < 1 or n_past < 2 or stale_after <= 0 or sigma_p < 0 or sigma_v_min < 0:
            raise ValueError("need horizon > 0, n_pred >= 1, n_past >= 2, stale_after > 0, sigma_p and "
                             "sigma_v_min >= 0")
        self.horizon, self.n_pred, self.n_past, self.stale_after = horizon, n_pred, n_past, stale_after
        self.sigma_p, self.sigma_v_min = float(sigma_p), float(sigma_v_min)
        self._hist: dict[int, deque] = {}
        self._label: dict[int, str] = {}
        self._radius: dict[int, float] = {}
        self._map_v: dict[int, tuple[float, float, float]] = {}   # id -> the newest (vx, vy, v_std) of the map

    @classmethod
    def from_config(cls, prediction_cfg) -> "ConstantVelocityPredictor":
        c = prediction_cfg
        return cls(c.horizon, c.n_pred, c.n_past, stale_after=c.stale_after, sigma_p=c.sigma_p,
                   sigma_v_min=c.sigma_v_min)

    @property
    def tracked_ids(self) -> list[int]:
        return sorted(self._hist)

    def history(self, id_: int) -> list[tuple[float, float, float]]:
        return list(self._hist.get(id_, ()))

    def observe(self, observations) -> None:
        for o in observations:
            h = self._hist.get(o.id)
            if h is None:
                h = self._hist[o.id] = deque(maxlen=self.n_past)
            if h and o.t <= h[-1][0]:
                continue                       # not newer than what we have
            h.append((float(o.t), float(o.x), float(o.y)))
            self._label[o.id] = o.label
            if o.v_std > 0:
                self._map_v[o.id] = (float(o.vx), float(o.vy), float(o.v_std))
            else:
                self._map_v.pop(o.id, None)
            if o.radius > 0:
                self._radius[o.id] = float(o.radius)

    def predict(self, now: float) -> list[Trajectory]:
        taus = np.linspace(0.0, self.horizon, self.n_pred + 1)
        out = []
        for id_ in sorted(self._hist):
            h = self._hist[id_]
            t_k, x_k, y_k = h[-1]
            if now - t_k > self.stale_after:
                del self._hist[id_]
                self._label.pop(id_, None)
                self._radius.pop(id_, None)
                self._map_v.pop(id_, None)
                continue
            arr = np.asarray(h)
            if self._label.get(id_, "object") in STATIC_LABELS:
                # a marker does not walk: the velocity fitted to its depth noise (a few cm/s, in any direction)
                # made the planner see markers drift and grow; predicted where it is, with sigma_p
                v, sigma_v = np.zeros(2), 0.0
            elif id_ in self._map_v:
                mvx, mvy, mstd = self._map_v[id_]
                v, sigma_v = np.array([mvx, mvy]), max(self.sigma_v_min, mstd)
            else:
                v, v_err = ls_velocity_with_error(arr[:, 0], arr[:, 1:3])
                if len(arr) < 2 or not math.isfinite(v_err):
                    v_err = 0.0                    # one observation: v = 0 is a guess, its error sigma_v_min
                sigma_v = max(self.sigma_v_min, v_err)
            ahead = (now - t_k) + taus
            pts = [TrajPoint(x=float(x_k + v[0] * a), y=float(y_k + v[1] * a), t=float(tau),
                             sigma=float(math.hypot(self.sigma_p, sigma_v * a)))
                   for a, tau in zip(ahead, taus)]
            out.append(Trajectory(id=id_, label=self._label.get(id_, "object"), radius=self._radius.get(id_, 0.0),
                                  vx=float(v[0]), vy=float(v[1]),
                                  points=pts))
        return out

    def update(self, observations, now: float) -> list[Trajectory]:
        self.observe(observations)
        return self.predict(now)
