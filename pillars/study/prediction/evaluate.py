"""`pillars eval prediction`: trajectory predictors on ETH/UCY by the standard protocol (SOURCES.md: observe 8
steps, predict 12, 0.4 s each, leave one scene out), measured in one run, beside the published figures.

Rows:
- cv: constant velocity from the last two observations (the reference figure of SOURCES.md, computed here);
- linear: the pipeline's own ConstantVelocityPredictor (services/prediction/linear.py), driven through its
  observe/predict interface with the default configuration but the protocol's points (horizon 4.8 s, 12 points):
  the default fits the velocity over the last n_past = 5 observations, so it differs from cv;
- lstm: the scene's held-out model (weights/lstm_<scene>.pt, trained without that scene) in batches;
- lstm (in loop): the same weights driven through LstmPredictor.observe/predict, one window at a time (the
  walker's 8 positions and each neighbour's last two, as the pipeline would give them): it measures the
  in-loop code, resampling and neighbour search included, and should equal the batch row.
ADE is the mean displacement over the 12 predicted steps, FDE the one at the last, in metres; "mean" is the mean
of the five scenes (not weighted by their window counts, as published).

Uncertainty: each point's σ is the per-axis std of an isotropic 2-D Gaussian; a point counts "within kσ" when
its Euclidean error is <= kσ.  A calibrated σ has 39.3 % of the truths within 1σ and 86.5 % within 2σ.

`--bench`: the in-loop cost, LstmPredictor.predict() (and the linear predictor's) for 5 walkers observed every
0.1 s with the pipeline's default configuration.
"""
from __future__ import annotations

import math
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from common.config import PredictionConfig
from services.prediction import lstm as model
from services.prediction.linear import ConstantVelocityPredictor, Observation

from .data import DT, OBS_LEN, PRED_LEN, SCENES, Windows, load_windows, scene_files
from .train import COVER_1, COVER_2, WEIGHTS_DIR, ade_fde, coverage, predict_windows

# SOURCES.md, "Figures to compare with" (ADE / FDE [m], deterministic, mean of the five scenes)
PUBLISHED = [
    ("Linear (Social GAN, Table 1)", 0.79, 1.59),
    ("LSTM (Social GAN, Table 1)", 0.70, 1.52),
    ("Social LSTM (Social GAN, Table 1)", 0.72, 1.54),
    ("Trajectron++ best of 20, after its leakage fix (issue #53)", 0.32, 0.55),
]
PUBLISHED_CV = {"eth": (1.00, 2.23), "hotel": (0.32, 0.62), "univ": (0.52, 1.17), "zara1": (0.43, 0.96),
                "zara2": (0.33, 0.73), "mean": (0.52, 1.14)}


def constant_velocity(w: Windows) -> np.ndarray:
    steps = np.arange(1, PRED_LEN + 1)[None, :, None]
    return w.obs[:, -1:] + (w.obs[:, -1:] - w.obs[:, -2:-1]) * steps


def protocol_config(**changes) -> PredictionConfig:
    """The pipeline's prediction configuration with the protocol's points: 12 points 0.4 s apart; staleness
    out of the way (the windows are complete)."""
    return PredictionConfig().model_copy(update={"horizon": DT * PRED_LEN, "n_pred": PRED_LEN,
                                                 "stale_after": 100.0, **changes})


def window_observations(w: Windows, i: int) -> list[Observation]:
    """Window i as the pipeline would observe it: the walker (id 1) at 0, 0.4, ..., 2.8 s, each neighbour
    (ids 2, 3, ...) at 2.4 and 2.8 s (its position then and one step before)."""
    obs = [Observation(1, DT * k, float(x), float(y), "person") for k, (x, y) in enumerate(w.obs[i])]
    t_last = DT * (OBS_LEN - 1)
    for j in np.flatnonzero(w.nb_mask[i]):
        p, v = w.nb_pos[i, j], w.nb_vel[i, j]
        obs.append(Observation(int(j) + 2, t_last - DT, float(p[0] - v[0] * DT), float(p[1] - v[1] * DT), "person"))
        obs.append(Observation(int(j) + 2, t_last, float(p[0]), float(p[1]), "person"))
    return obs


def drive(make_predictor, w: Windows) -> tuple[np.ndarray, np.ndarray]:
    """(positions (N, 12, 2), σ (N, 12)) of a predictor driven through observe/predict, a fresh one per window."""
    P = np.zeros((len(w), PRED_LEN, 2))
    S = np.zeros((len(w), PRED_LEN))
    t_last = DT * (OBS_LEN - 1)
    for i in range(len(w)):
        pr = make_predictor()
        pr.observe(window_observations(w, i))
        traj = next(t for t in pr.predict(t_last) if t.id == 1)
        pts = traj.points[1:]                       # points[0] is the current one (t = 0)
        P[i] = [(p.x, p.y) for p in pts]
        S[i] = [p.sigma for p in pts]
    return P, S


def _cell(v: tuple[float, float]) -> str:
    return f"{v[0]:.2f} / {v[1]:.2f}"


def evaluate(weights_dir: Path, scenes=SCENES, loop: bool = True, log=print) -> dict:
    """{row: {scene: (ade, fde, within 1σ, within 2σ, windows)}} over the scenes."""
    rows: dict[str, dict] = {"cv": {}, "linear": {}, "lstm": {}}
    if loop:
        rows["lstm (in loop)"] = {}
    lin_cfg = protocol_config()
    for scene in scenes:
        t0 = time.perf_counter()
        w = load_windows(scene_files("test", scene))
        n = len(w)
        rows["cv"][scene] = (*ade_fde(constant_velocity(w), w.fut), math.nan, math.nan, n)
        p, s = drive(lambda: ConstantVelocityPredictor.from_config(lin_cfg), w)
        err = np.linalg.norm(p - w.fut, axis=-1)
        rows["linear"][scene] = (*ade_fde(p, w.fut), *coverage(err, s), n)
        path = weights_dir / f"lstm_{scene}.pt"
        net, meta = model.load_weights(path)
        p, s = predict_windows(net, w)
        s = s * np.asarray(meta["sigma_scale"])
        err = np.linalg.norm(p - w.fut, axis=-1)
        rows["lstm"][scene] = (*ade_fde(p, w.fut), *coverage(err, s), n)
        if loop:
            pr = model.LstmPredictor.from_config(protocol_config(lstm_weights=str(path)))

            def fresh(pr=pr):
                pr.reset()
                return pr
            p2, s2 = drive(fresh, w)
            err = np.linalg.norm(p2 - w.fut, axis=-1)
            rows["lstm (in loop)"][scene] = (*ade_fde(p2, w.fut), *coverage(err, s2), n)
        log(f"{scene}: {n} windows, " + ", ".join(f"{k} {_cell(v[scene][:2])}" for k, v in rows.items())
            + f" ({time.perf_counter() - t0:.0f} s)")
    for r in rows.values():
        vals = np.array([r[s][:4] for s in scenes], dtype=float)
        r["mean"] = (*vals.mean(axis=0), sum(r[s][4] for s in scenes))
    return rows


def markdown(rows: dict, scenes=SCENES) -> str:
    cols = [*scenes, "mean"]
    head = "| model | " + " | ".join(cols) + " |\n|---|" + "---|" * len(cols) + "\n"
    out = ["### ADE / FDE [m] (observe 3.2 s, predict 4.8 s; leave one scene out; measured in one run)\n", head]
    label = {"cv": "constant velocity, last two observations", "linear": "linear (ConstantVelocityPredictor, "
             "n_past 5, through observe/predict)", "lstm": "lstm (held-out model per scene)",
             "lstm (in loop)": "lstm through LstmPredictor.observe/predict"}
    for k, r in rows.items():
        out.append(f"| {label.get(k, k)} | " + " | ".join(_cell(r[c][:2]) for c in cols) + " |\n")
    out.append("| *published:* constant velocity (SOURCES.md) | "
               + " | ".join(_cell(PUBLISHED_CV[c]) if c in PUBLISHED_CV else "" for c in cols) + " |\n")
    for name, a, f in PUBLISHED:
        out.append(f"| *published:* {name} | " + " | " * (len(cols) - 1) + f"{a:.2f} / {f:.2f} |\n")
    out.append("\nwindows: " + ", ".join(f"{c} {rows['cv'][c][4]}" for c in cols) + "\n")
    out.append(f"\n### Uncertainty: share of predicted points (all 12 steps) whose truth lies within 1σ / 2σ "
               f"(calibrated: {COVER_1:.1%} / {COVER_2:.1%})\n\n")
    out.append(head)
    for k, r in rows.items():
        if k == "cv":
            continue
        out.append(f"| {label.get(k, k)} | " + " | ".join(f"{r[c][2]:.1%} / {r[c][3]:.1%}" for c in cols) + " |\n")
    return "".join(out)


def bench(weights: Path | None = None, n_persons: int = 5, cycles: int = 400, rate: float = 0.1) -> str:
    """predict() cost in the loop: n_persons walkers (straight, 1.2 m/s, crossing a 6 m square) observed every
    `rate` s; each cycle adds one observation per walker and calls predict(now); the first 3 s (before 2.8 s of
    track, the linear fallback) are not timed."""
    cfg = PredictionConfig().model_copy(update={"lstm_weights": str(weights) if weights else ""})
    lines = []
    def torch_forward():
        # the baseline: the network run by torch, as predict() did before NumpyTrajectoryLSTM
        pr = model.LstmPredictor.from_config(cfg)

        def fwd(obs, P, V, M):
            with torch.inference_mode():
                p, s = pr.net(*(torch.from_numpy(np.asarray(x, dtype=np.float32)) for x in (obs, P, V)),
                              torch.from_numpy(np.asarray(M)))
            return p.numpy().astype(float), s.numpy().astype(float)
        pr.forward = fwd
        return pr

    for name, make in (("linear", lambda: ConstantVelocityPredictor.from_config(cfg)),
                       ("lstm (torch forward)", torch_forward),
                       ("lstm", lambda: model.LstmPredictor.from_config(cfg))):
        pr = make()
        rng = np.random.default_rng(0)
        start = rng.uniform(-3, 3, (n_persons, 2))
        heading = rng.uniform(-math.pi, math.pi, n_persons)
        vel = 1.2 * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
        times = []
        warm = int(round(3.0 / rate))
        for k in range(warm + cycles):
            t = k * rate
            pos = start + vel * t + rng.normal(0, 0.02, (n_persons, 2))
            pr.observe([Observation(i + 1, t, float(x), float(y), "person") for i, (x, y) in enumerate(pos)])
            t0 = time.perf_counter()
            pr.predict(t)
            if k >= warm:
                times.append(1e3 * (time.perf_counter() - t0))
        times.sort()
        used = getattr(pr, "last_sources", {})
        lines.append(f"| {name} | {n_persons} | {statistics.median(times):.2f} | {times[int(0.99 * len(times))]:.2f}"
                     f" | {sum(v == 'lstm' for v in used.values()) if used else '-'} |")
    return (f"### predict() per call, {n_persons} walkers observed every {rate} s, torch threads "
            f"{torch.get_num_threads()} ({cycles} calls)\n\n| predictor | persons | median ms | p99 ms | "
            f"by the model |\n|---|---|---|---|---|\n" + "\n".join(lines) + "\n")


def run_eval(a) -> int:
    torch.set_num_threads(int(a.threads))
    weights_dir = Path(a.weights_dir) if a.weights_dir else WEIGHTS_DIR
    if a.bench:
        text = bench(weights_dir / "lstm.pt")
    else:
        t0 = time.perf_counter()
        rows = evaluate(weights_dir, tuple(a.scenes), loop=a.loop)
        text = markdown(rows, tuple(a.scenes))
        text += f"\n(evaluated in {time.perf_counter() - t0:.0f} s, torch threads {torch.get_num_threads()})\n"
    print(text)
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(text)
    return 0
