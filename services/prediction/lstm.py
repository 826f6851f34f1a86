"""Learned prediction ("lstm"): a pedestrian's next 4.8 s from its last 3.2 s and its neighbours, trained on
ETH/UCY (`pillars train prediction`, pillars/study/prediction/train.py; scored by `pillars eval prediction`;
docs/prediction.md has the figures).

The network (`TrajectoryLSTM`), in the protocol's 0.4 s steps (8 observed positions -> 12 predicted):
- frame: each pedestrian's own, origin at the last observed position, x along the last step's displacement
  (the mean one over the 3.2 s when that is under 1 cm: a standing person), so a walker heading anywhere looks
  the same to the network and the scene's layout is not learnt (it would not carry over to the robot's world);
- encoder: the 7 observed displacements, Linear 2->32 + ReLU, an LSTM with 64 units (TrajNet++'s "vanilla"
  LSTM, the model the paper names, a little smaller);
- social context: up to 8 neighbours within 6 m (position relative to the walker and velocity, in his frame,
  and their distance), each through an MLP 5->32->32, max-pooled over the neighbours present;
- decoder: an MLP (64 + 32 -> 128 -> 12 x 3) in one shot: per step an offset from the constant-velocity
  extrapolation of the last step (the network learns what CV gets wrong, so an untrained or unsure network
  stays near CV) and a log σ.  σ, an isotropic 2-D Gaussian's per-axis std of that step's position, is trained
  by the Gaussian negative log-likelihood and then scaled per step on the validation files (the weights file's
  `sigma_scale`) so that it is calibrated (docs/prediction.md: how often the truth lies within 1σ and 2σ).

`LstmPredictor` is the in-loop class, with ConstantVelocityPredictor's interface (`from_config`, `observe`,
`predict`, `update`):
- it keeps each id's observations of the last HISTORY s at whatever rate they come (the pipeline's map at
  0.1-0.2 s) and resamples them by linear interpolation to the model's 8 points 0.4 s apart ending at the
  newest observation t_k;
- a track shorter than 2.8 s (the 8 points' span, less MIN_SPAN_SLACK of stamp jitter), a static label
  ("object") and a stale id are what the linear predictor makes of them: the same observations go to an inner
  ConstantVelocityPredictor (same configuration), whose trajectory is published unchanged - no guessed
  history is padded in;
- neighbours are the other fresh, moving tracks with 0.4 s of history (their position and velocity at t_k);
- the model's points (t_k + 0.4 j) are interpolated to the configured point times (now + linspace(0, horizon,
  n_pred + 1)), carried from t_k as the linear predictor does; beyond 4.8 s the last step's velocity
  continues and σ grows at its last rate.  The point at t_k carries sigma_p;
- each point's σ also covers the linear predictor's point at the same time (`cover_linear`, config
  prediction.lstm_cover_linear, default on): σ = hypot(σ_model, distance between the two), so a planner circle
  of body + σ around the learned point holds the body on its constant-velocity track too.  Where the model and
  physics disagree the truth is uncertain, and the robot is not a neighbour the model knows: head-on, it had a
  walker at 0.25 m/s (slow for ETH/UCY, where such tracks mostly stop) 0.44 m short of his constant-velocity
  place after 4 s, and in 5 of 10 closed-loop runs the robot met him (docs/prediction.md);
- vx, vy stay the tracked velocity (the map's, or the fit's: what the inner predictor reports), the current
  velocity; the learned forecast is in the points.
The weights file (services/prediction/weights/lstm.pt; provenance in lstm.json) holds a format tag, the
architecture's sizes and the calibration; a missing, unreadable or non-fitting file raises WeightsError naming it.
"""
from __future__ import annotations

from collections import deque
from pathlib import Path

import numpy as np
import torch
from torch import nn

from common.messages import TrajPoint, Trajectory
from common.weights import WeightsError, read_weights  # noqa: F401 - WeightsError is part of this module's API

from .linear import STATIC_LABELS, ConstantVelocityPredictor

FORMAT = "pillars-trajectory-lstm/1"
WEIGHTS = Path(__file__).resolve().parent / "weights" / "lstm.pt"

DT = 0.4                  # the model's step [s] (ETH/UCY at 2.5 Hz)
OBS_LEN, PRED_LEN = 8, 12
MAX_NEIGHBOURS = 8
NEIGHBOUR_RANGE = 6.0     # [m]
OBS_SPAN = DT * (OBS_LEN - 1)      # 2.8 s of track the model needs
MIN_SPAN_SLACK = 0.05     # [s] a track this much short of OBS_SPAN still counts (stamp jitter)
HISTORY = OBS_SPAN + 1.0  # [s] observations kept per id (older ones are never read)
STILL = 0.01              # [m] a last step shorter than this gives no heading


def local_frames(obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(origin (B, 2), rotation (B, 2, 2)) of each walker's frame: local = R @ (p - origin)."""
    origin = obs[:, -1]
    d = obs[:, -1] - obs[:, -2]
    mean_d = (obs[:, -1] - obs[:, 0]) / (obs.shape[1] - 1)
    n = d.norm(dim=-1, keepdim=True)
    d = torch.where(n > STILL, d, mean_d)
    n = d.norm(dim=-1, keepdim=True)
    u = torch.where(n > 1e-6, d / n.clamp_min(1e-9), torch.tensor([1.0, 0.0], dtype=obs.dtype))
    R = torch.stack([u, torch.stack([-u[:, 1], u[:, 0]], dim=-1)], dim=1)      # rows: heading, its left
    return origin, R


class TrajectoryLSTM(nn.Module):
    """World-frame (obs (B, 8, 2), nb_pos (B, K, 2), nb_vel (B, K, 2), nb_mask (B, K)) ->
    (predicted positions (B, 12, 2) world frame, raw σ (B, 12) [m], before the calibration scale)."""

    def __init__(self, hidden: int = 64, embed: int = 32, social: int = 32, mlp: int = 128):
        super().__init__()
        self.sizes = dict(hidden=hidden, embed=embed, social=social, mlp=mlp)
        self.embed = nn.Sequential(nn.Linear(2, embed), nn.ReLU())
        self.lstm = nn.LSTM(embed, hidden, batch_first=True)
        self.social = nn.Sequential(nn.Linear(5, social), nn.ReLU(), nn.Linear(social, social), nn.ReLU()) \
            if social > 0 else None
        self.head = nn.Sequential(nn.Linear(hidden + max(social, 0), mlp), nn.ReLU(), nn.Linear(mlp, PRED_LEN * 3))

    def forward(self, obs, nb_pos=None, nb_vel=None, nb_mask=None):
        origin, R = local_frames(obs)
        Rt = R.transpose(1, 2)
        loc = (obs - origin[:, None]) @ Rt                                   # R @ (p - origin), every point
        disp = loc[:, 1:] - loc[:, :-1]                                      # (B, 7, 2) [m per step]
        _, (h, _) = self.lstm(self.embed(disp))
        feats = [h[-1]]
        if self.social is not None:
            B = obs.shape[0]
            if nb_pos is None or nb_pos.shape[1] == 0:
                feats.append(obs.new_zeros(B, self.sizes["social"]))
            else:
                rp = (nb_pos - origin[:, None]) @ Rt
                rv = (nb_vel @ Rt) * DT                                      # [m per step], as disp
                x = torch.cat([rp, rv, rp.norm(dim=-1, keepdim=True)], dim=-1)
                e = self.social(x)
                e = e.masked_fill(~nb_mask[..., None], 0.0)                  # ReLU output >= 0: 0 is neutral
                feats.append(e.max(dim=1).values)
        out = self.head(torch.cat(feats, dim=-1)).view(-1, PRED_LEN, 3)
        steps = torch.arange(1, PRED_LEN + 1, dtype=obs.dtype)
        cv = disp[:, -1:, :] * steps[None, :, None]                          # constant velocity, local
        loc_pred = cv + out[..., :2]
        world = loc_pred @ R + origin[:, None]                               # R^T back to the world
        sigma = nn.functional.softplus(out[..., 2]) + 1e-3
        return world, sigma


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))          # overflow-free


class NumpyTrajectoryLSTM:
    """TrajectoryLSTM's forward pass in numpy (float64), for inference in the loop: the same arithmetic without
    torch's per-operation dispatch, which for a batch of 5 walkers cost more than the arithmetic itself
    (predict() p99 7-8.6 ms with torch against the 5 ms target; `pillars eval prediction --bench` compares
    both).  Built from a trained network; equal to it within float32 rounding (tests/unit/test_prediction_lstm.py)."""

    def __init__(self, net: TrajectoryLSTM):
        sd = {k: v.detach().double().numpy() for k, v in net.state_dict().items()}
        self.hidden, self.social_size = net.sizes["hidden"], net.sizes["social"]
        self.e_w, self.e_b = sd["embed.0.weight"].T.copy(), sd["embed.0.bias"]
        self.w_ih, self.w_hh = sd["lstm.weight_ih_l0"].T.copy(), sd["lstm.weight_hh_l0"].T.copy()
        self.b = sd["lstm.bias_ih_l0"] + sd["lstm.bias_hh_l0"]
        self.social = None
        if net.social is not None:
            self.social = (sd["social.0.weight"].T.copy(), sd["social.0.bias"],
                           sd["social.2.weight"].T.copy(), sd["social.2.bias"])
        self.h1_w, self.h1_b = sd["head.0.weight"].T.copy(), sd["head.0.bias"]
        self.h2_w, self.h2_b = sd["head.2.weight"].T.copy(), sd["head.2.bias"]
        self.steps = np.arange(1, PRED_LEN + 1, dtype=float)

    @staticmethod
    def local_frames(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """As local_frames (torch), in numpy."""
        origin = obs[:, -1]
        d = obs[:, -1] - obs[:, -2]
        mean_d = (obs[:, -1] - obs[:, 0]) / (obs.shape[1] - 1)
        n = np.linalg.norm(d, axis=-1, keepdims=True)
        d = np.where(n > STILL, d, mean_d)
        n = np.linalg.norm(d, axis=-1, keepdims=True)
        u = np.where(n > 1e-6, d / np.maximum(n, 1e-9), np.array([1.0, 0.0]))
        R = np.stack([u, np.stack([-u[:, 1], u[:, 0]], axis=-1)], axis=1)
        return origin, R

    def __call__(self, obs, nb_pos=None, nb_vel=None, nb_mask=None) -> tuple[np.ndarray, np.ndarray]:
        obs = np.asarray(obs, dtype=float)
        origin, R = self.local_frames(obs)
        Rt = R.transpose(0, 2, 1)
        loc = (obs - origin[:, None]) @ Rt
        disp = loc[:, 1:] - loc[:, :-1]
        x = np.maximum(disp @ self.e_w + self.e_b, 0.0)                     # (B, 7, embed)
        B, H = obs.shape[0], self.hidden
        h, c = np.zeros((B, H)), np.zeros((B, H))
        xi = x @ self.w_ih + self.b                                          # the input's part, all steps at once
        for k in range(x.shape[1]):
            g = xi[:, k] + h @ self.w_hh
            i, f, gg, o = _sigmoid(g[:, :H]), _sigmoid(g[:, H:2 * H]), np.tanh(g[:, 2 * H:3 * H]), _sigmoid(g[:, 3 * H:])
            c = f * c + i * gg
            h = o * np.tanh(c)
        feats = [h]
        if self.social is not None:
            if nb_pos is None or np.asarray(nb_pos).shape[1] == 0:
                feats.append(np.zeros((B, self.social_size)))
            else:
                w1, b1, w2, b2 = self.social
                rp = (np.asarray(nb_pos, dtype=float) - origin[:, None]) @ Rt
                rv = (np.asarray(nb_vel, dtype=float) @ Rt) * DT
                z = np.concatenate([rp, rv, np.linalg.norm(rp, axis=-1, keepdims=True)], axis=-1)
                e = np.maximum(np.maximum(z @ w1 + b1, 0.0) @ w2 + b2, 0.0)
                e = np.where(np.asarray(nb_mask, dtype=bool)[..., None], e, 0.0)
                feats.append(e.max(axis=1))
        hid = np.maximum(np.concatenate(feats, axis=-1) @ self.h1_w + self.h1_b, 0.0)
        out = (hid @ self.h2_w + self.h2_b).reshape(B, PRED_LEN, 3)
        cv = disp[:, -1:, :] * self.steps[None, :, None]
        world = (cv + out[..., :2]) @ R + origin[:, None]
        sigma = np.logaddexp(0.0, out[..., 2]) + 1e-3                        # softplus
        return world, sigma


def load_weights(path: Path | str | None = None) -> tuple[TrajectoryLSTM, dict]:
    """(network in eval mode, the file's metadata: sigma_scale among it); WeightsError naming the file."""
    path = Path(path) if path else WEIGHTS
    blob = read_weights(path, "trajectory model", FORMAT, "pillars train prediction")
    try:
        net = TrajectoryLSTM(**blob["sizes"])
        net.load_state_dict({k: v.float() for k, v in blob["state_dict"].items()})
        scale = [float(s) for s in blob["sigma_scale"]]
        if len(scale) != PRED_LEN:
            raise ValueError(f"sigma_scale has {len(scale)} steps, expected {PRED_LEN}")
    except (KeyError, RuntimeError, TypeError, ValueError) as e:
        raise WeightsError(f"trajectory model weights {path} do not fit the network: {e}") from e
    net.eval()
    return net, {k: v for k, v in blob.items() if k != "state_dict"}


def save_weights(net: TrajectoryLSTM, path: Path | str, sigma_scale, **meta) -> Path:
    """The state in float16 (the file stays ~80 KB; measured: no change in ADE at 1 mm)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().clone().half() for k, v in net.state_dict().items()}
    torch.save({"format": FORMAT, "sizes": dict(net.sizes), "sigma_scale": [float(s) for s in sigma_scale],
                "dt": DT, "obs_len": OBS_LEN, "pred_len": PRED_LEN, "state_dict": state, **meta}, path)
    return path


def resample(hist: np.ndarray, t_end: float, n: int = OBS_LEN, dt: float = DT) -> np.ndarray:
    """Positions (n, 2) at t_end - dt (n-1), ..., t_end, linearly interpolated in the track `hist` (M, 3: t, x, y;
    times increasing); times before the first observation take its position (the caller checks the span)."""
    ts = t_end - dt * np.arange(n - 1, -1, -1)
    return np.stack([np.interp(ts, hist[:, 0], hist[:, 1]), np.interp(ts, hist[:, 0], hist[:, 2])], axis=-1)


class LstmPredictor:
    """`update(observations, now) -> list[Trajectory]` like ConstantVelocityPredictor, the learned model for
    tracks of 2.8 s and more (module docstring)."""

    name = "lstm"

    def __init__(self, horizon: float = 2.0, n_pred: int = 2, n_past: int = 2, stale_after: float = 1.0,
                 sigma_p: float = 0.05, sigma_v_min: float = 0.1, weights: Path | str | None = None,
                 threads: int = 1, cover_linear: bool = True):
        if threads < 1:
            raise ValueError("threads must be >= 1")
        self._cv_args = (horizon, n_pred, n_past, stale_after, sigma_p, sigma_v_min)
        self.cv = ConstantVelocityPredictor(*self._cv_args)
        self.horizon, self.n_pred, self.sigma_p = horizon, n_pred, float(sigma_p)
        self.cover_linear = bool(cover_linear)
        torch.set_num_threads(int(threads))       # per process: the pipeline runs one process per pillar
        self.net, self.meta = load_weights(weights)
        self.forward = NumpyTrajectoryLSTM(self.net)     # inference in numpy (NumpyTrajectoryLSTM: why)
        self.sigma_scale = np.asarray(self.meta["sigma_scale"], dtype=float)
        self._hist: dict[int, deque] = {}
        self.last_sources: dict[int, str] = {}    # id -> "lstm" or "linear": who made its last trajectory

    @classmethod
    def from_config(cls, prediction_cfg) -> "LstmPredictor":
        c = prediction_cfg
        return cls(c.horizon, c.n_pred, c.n_past, stale_after=c.stale_after, sigma_p=c.sigma_p,
                   sigma_v_min=c.sigma_v_min, weights=c.lstm_weights or None, threads=c.lstm_threads,
                   cover_linear=c.lstm_cover_linear)

    @property
    def tracked_ids(self) -> list[int]:
        return self.cv.tracked_ids

    def reset(self) -> None:
        """Forget every track (the network stays loaded): the evaluation's fresh start per window."""
        self.cv = ConstantVelocityPredictor(*self._cv_args)
        self._hist.clear()
        self.last_sources = {}

    def observe(self, observations) -> None:
        observations = list(observations)
        self.cv.observe(observations)
        for o in observations:
            h = self._hist.get(o.id)
            if h is None:
                h = self._hist[o.id] = deque()
            if h and o.t <= h[-1][0]:
                continue
            h.append((float(o.t), float(o.x), float(o.y)))
            while len(h) > 2 and h[-1][0] - h[1][0] >= HISTORY:
                h.popleft()                        # keep one observation older than HISTORY: the interpolation's

    @staticmethod
    def _mover_states(movers: dict[int, np.ndarray]) -> dict[int, tuple[float, np.ndarray, np.ndarray]]:
        """id -> (time of its newest observation, position then, velocity over the 0.4 s before) for the
        tracks with 0.4 s of history (a neighbour needs a velocity, as in the training data)."""
        out = {}
        for j, h in movers.items():
            if h[-1, 0] - h[0, 0] >= DT - MIN_SPAN_SLACK:
                p0, p1 = resample(h, h[-1, 0], 2)
                out[j] = (float(h[-1, 0]), p1, (p1 - p0) / DT)
        return out

    @staticmethod
    def _neighbours(id_: int, t_k: float, me: np.ndarray, states) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(positions, velocities (MAX_NEIGHBOURS, 2), mask) of the nearest others within NEIGHBOUR_RANGE at
        t_k; one seen last before or after t_k is carried there at its velocity."""
        P = np.zeros((MAX_NEIGHBOURS, 2))
        V = np.zeros((MAX_NEIGHBOURS, 2))
        M = np.zeros(MAX_NEIGHBOURS, dtype=bool)
        others = [(t, p, v) for j, (t, p, v) in states.items() if j != id_]
        if not others:
            return P, V, M
        pos = np.array([p + v * (t_k - t) for t, p, v in others])
        vel = np.array([v for _, _, v in others])
        d = np.hypot(*(pos - me).T)
        near = np.flatnonzero(d <= NEIGHBOUR_RANGE)
        near = near[np.argsort(d[near], kind="stable")][:MAX_NEIGHBOURS]
        P[:len(near)], V[:len(near)], M[:len(near)] = pos[near], vel[near], True
        return P, V, M

    def predict(self, now: float) -> list[Trajectory]:
        trajs = self.cv.predict(now)               # drops stale ids; the fallback for every other case
        live = {t.id for t in trajs}
        for id_ in [i for i in self._hist if i not in live]:
            del self._hist[id_]
        movers = {t.id: np.asarray(self._hist[t.id]) for t in trajs if t.label not in STATIC_LABELS}
        chosen = [t for t in trajs if t.id in movers
                  and movers[t.id][-1, 0] - movers[t.id][0, 0] >= OBS_SPAN - MIN_SPAN_SLACK]
        self.last_sources = {t.id: "linear" for t in trajs}
        if not chosen:
            return trajs
        states = self._mover_states(movers)
        obs, P, V, M, t_ks = [], [], [], [], []
        for t in chosen:
            h = movers[t.id]
            o = resample(h, h[-1, 0])
            nb = self._neighbours(t.id, h[-1, 0], o[-1], states)
            obs.append(o)
            P.append(nb[0])
            V.append(nb[1])
            M.append(nb[2])
            t_ks.append(h[-1, 0])
        pred, sig = self.forward(np.array(obs), np.array(P), np.array(V), np.array(M))
        sig = sig * self.sigma_scale
        taus = np.linspace(0.0, self.horizon, self.n_pred + 1)
        grid = DT * np.arange(PRED_LEN + 1)
        replaced = {}
        for i, t in enumerate(chosen):
            px = np.concatenate([[obs[i][-1, 0]], pred[i, :, 0]])
            py = np.concatenate([[obs[i][-1, 1]], pred[i, :, 1]])
            ps = np.concatenate([[self.sigma_p], np.maximum(sig[i], self.sigma_p)])
            ahead = np.maximum(now - t_ks[i] + taus, 0.0)
            x, y, s = (np.interp(ahead, grid, v) for v in (px, py, ps))
            over = ahead > grid[-1]
            if over.any():                         # past 4.8 s: the last step's velocity, σ's last growth
                extra = (ahead[over] - grid[-1]) / DT
                x[over] = px[-1] + (px[-1] - px[-2]) * extra
                y[over] = py[-1] + (py[-1] - py[-2]) * extra
                s[over] = ps[-1] + max(ps[-1] - ps[-2], 0.0) * extra
            if self.cover_linear:               # the same times as the linear trajectory's points (taus)
                lin = np.array([(q.x, q.y) for q in t.points])
                s = np.hypot(s, np.hypot(x - lin[:, 0], y - lin[:, 1]))
            pts = [TrajPoint(x=float(a), y=float(b), t=float(tau), sigma=float(c))
                   for a, b, c, tau in zip(x, y, s, taus)]
            replaced[t.id] = t.model_copy(update={"points": pts})
            self.last_sources[t.id] = "lstm"
        return [replaced.get(t.id, t) for t in trajs]

    def update(self, observations, now: float) -> list[Trajectory]:
        self.observe(observations)
        return self.predict(now)
