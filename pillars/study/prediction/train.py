"""`pillars train prediction`: the trajectory model (services/prediction/lstm.py) on ETH/UCY, reproducibly.

Per split (leave one scene out, SOURCES.md): train on its train/ files, pick the epoch with the lowest ADE on its
val/ files, then scale σ per step on those val files (`calibrate_sigma`), and save
services/prediction/weights/lstm_<scene>.pt.  The deployed model, lstm.pt, is trained the same way on every
scene's train/ files ("all": no scene is held out, so it has no test figure of its own; the five splits measure
the method).  The provenance (data hashes, command, seed, epochs, wall time, metrics) goes to lstm.json.

Loss: the mean displacement (ADE, what is scored) plus the Gaussian negative log-likelihood of σ given the
(detached) displacement, so σ learns the size of the error without pulling the mean.  Augmentation: each batch is
mirrored (y -> -y) with probability 1/2 (a scene walked the other way round is as plausible).  One CPU thread by
default; every random draw comes from `--seed`.
"""
from __future__ import annotations

import json
import math
import platform
import shlex
import sys
import time
from pathlib import Path

import numpy as np
import torch

from services.prediction import lstm as model

from .data import SCENES, Windows, data_dir, load_windows, scene_files, sha256

WEIGHTS_DIR = Path(model.__file__).resolve().parent / "weights"
SPLITS = SCENES + ("all",)
# within 1σ / 2σ of a 2-D isotropic Gaussian (σ the per-axis std): P(r <= kσ) = 1 - exp(-k²/2)
COVER_1, COVER_2 = 1 - math.exp(-0.5), 1 - math.exp(-2.0)


def split_files(split: str, which: str) -> list[Path]:
    """train/val files of a split; "all" = every scene's."""
    if split == "all":
        d = data_dir()
        from .data import STEMS
        return [d / which / f"{s}_{which}.txt" for s in STEMS]
    return scene_files(which, split)


def tensors(w: Windows) -> tuple[torch.Tensor, ...]:
    f = torch.float32
    return (torch.tensor(w.obs, dtype=f), torch.tensor(w.fut, dtype=f), torch.tensor(w.nb_pos, dtype=f),
            torch.tensor(w.nb_vel, dtype=f), torch.tensor(w.nb_mask))


def predict_windows(net, w: Windows, batch: int = 4096) -> tuple[np.ndarray, np.ndarray]:
    """(positions (N, 12, 2), raw σ (N, 12)) of the network on windows, in batches."""
    obs, _, P, V, M = tensors(w)
    out_p, out_s = [], []
    net.eval()
    with torch.inference_mode():
        for i in range(0, len(obs), batch):
            p, s = net(obs[i:i + batch], P[i:i + batch], V[i:i + batch], M[i:i + batch])
            out_p.append(p.numpy())
            out_s.append(s.numpy())
    if not out_p:
        return np.zeros((0, model.PRED_LEN, 2)), np.zeros((0, model.PRED_LEN))
    return np.concatenate(out_p).astype(float), np.concatenate(out_s).astype(float)


def ade_fde(pred: np.ndarray, fut: np.ndarray) -> tuple[float, float]:
    e = np.linalg.norm(pred - fut, axis=-1)
    return float(e.mean()), float(e[:, -1].mean())


def calibrate_sigma(err: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Per-step scale s_k (12,) such that, on these windows, the truth lies within 1σ and 2σ (σ = s_k · raw σ)
    as often as for a 2-D isotropic Gaussian (39.3 %, 86.5 %): s_k minimises the squared misses of both
    shares over a log grid.  err (N, 12) displacements [m], sigma (N, 12) the raw σ."""
    z = err / np.maximum(sigma, 1e-9)
    grid = np.exp(np.linspace(math.log(0.05), math.log(20.0), 601))
    scale = np.empty(z.shape[1])
    for k in range(z.shape[1]):
        zk = np.sort(z[:, k])
        c1 = np.searchsorted(zk, grid, side="right") / len(zk)
        c2 = np.searchsorted(zk, 2 * grid, side="right") / len(zk)
        scale[k] = grid[np.argmin((c1 - COVER_1) ** 2 + (c2 - COVER_2) ** 2)]
    return scale


def coverage(err: np.ndarray, sigma: np.ndarray) -> tuple[float, float]:
    """Shares of predicted points whose truth lies within 1σ and 2σ (Euclidean distance <= k σ)."""
    return float(np.mean(err <= sigma)), float(np.mean(err <= 2 * sigma))


def train_one(train: Windows, val: Windows, epochs: int, seed: int, batch: int = 128, lr: float = 3e-3,
              social: int = 32, hidden: int = 64, mirror: bool = True, max_steps: int | None = None,
              log=print) -> tuple[model.TrajectoryLSTM, dict]:
    """A network trained on `train`, the epoch with the best val ADE kept; (net, record of the run)."""
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    net = model.TrajectoryLSTM(hidden=hidden, social=social)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    steps_per_epoch = max(1, math.ceil(len(train) / batch))
    total = epochs * steps_per_epoch if max_steps is None else min(max_steps, epochs * steps_per_epoch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=max(total, 2), pct_start=0.1)
    obs, fut, P, V, M = tensors(train)
    best = (math.inf, None, -1)
    curve = []
    step = 0
    t0 = time.perf_counter()
    for ep in range(epochs):
        net.train()
        perm = torch.randperm(len(obs), generator=gen)
        run_loss = 0.0
        for i in range(0, len(perm), batch):
            idx = perm[i:i + batch]
            o, f, p, v, m = obs[idx], fut[idx], P[idx], V[idx], M[idx]
            if mirror and torch.rand(1, generator=gen).item() < 0.5:
                flip = torch.tensor([1.0, -1.0])
                o, f, p, v = o * flip, f * flip, p * flip, v * flip
            pred, sig = net(o, p, v, m)
            err = (pred - f).norm(dim=-1)
            nll = (2 * torch.log(sig) + err.detach() ** 2 / (2 * sig ** 2)).mean()
            loss = err.mean() + 0.1 * nll
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            opt.step()
            if step < total - 1:
                sched.step()
            run_loss += float(loss.detach()) * len(idx)
            step += 1
            if step >= total:
                break
        vp, _ = predict_windows(net, val)
        v_ade, v_fde = ade_fde(vp, val.fut)
        curve.append({"epoch": ep + 1, "loss": run_loss / len(perm), "val_ade": v_ade, "val_fde": v_fde})
        log(f"  epoch {ep + 1:3d}  loss {run_loss / len(perm):.4f}  val ADE {v_ade:.3f} FDE {v_fde:.3f}  "
            f"({time.perf_counter() - t0:.0f} s)")
        if v_ade < best[0]:
            best = (v_ade, {k: v.detach().clone() for k, v in net.state_dict().items()}, ep + 1)
        if step >= total:
            break
    net.load_state_dict(best[1])
    net.eval()
    return net, {"best_epoch": best[2], "epochs_run": len(curve), "steps": step, "curve": curve,
                 "train_seconds": time.perf_counter() - t0}


def run_train(a) -> int:
    torch.set_num_threads(int(a.threads))
    out_dir = Path(a.out_dir) if a.out_dir else WEIGHTS_DIR
    splits = a.splits or list(SPLITS)
    t_all = time.perf_counter()
    prov_path = out_dir / "lstm.json"
    prov = json.loads(prov_path.read_text()) if prov_path.is_file() else {}
    prov.update({
        "what": "trajectory model weights (services/prediction/lstm.py TrajectoryLSTM), by pillars train prediction",
        "format": model.FORMAT,
        "data": "ETH/UCY, Social-GAN splits, ../shared/data/ethucy_sgan (SOURCES.md there: origin and credits)",
        "protocol": "observe 8 steps, predict 12, 0.4 s per step; leave one scene out",
        "command": shlex.join(["pillars", *sys.argv[1:]]),
        "seed": a.seed, "epochs": a.epochs, "batch": a.batch, "lr": a.lr, "hidden": a.hidden, "social": a.social,
        "mirror": a.mirror, "threads": a.threads, "torch": torch.__version__, "python": platform.python_version(),
        "machine": platform.machine(),
    })
    models = prov.setdefault("models", {})
    for split in splits:
        log = print
        tr_files, va_files = split_files(split, "train"), split_files(split, "val")
        train, val = load_windows(tr_files), load_windows(va_files)
        log(f"split {split}: {len(train)} train windows, {len(val)} val windows")
        net, rec = train_one(train, val, a.epochs, a.seed, batch=a.batch, lr=a.lr, social=a.social,
                             hidden=a.hidden, mirror=a.mirror, max_steps=a.max_steps, log=log)
        vp, vs = predict_windows(net, val)
        err = np.linalg.norm(vp - val.fut, axis=-1)
        scale = calibrate_sigma(err, vs)
        c1, c2 = coverage(err, vs * scale)
        v_ade, v_fde = ade_fde(vp, val.fut)
        name = "lstm.pt" if split == "all" else f"lstm_{split}.pt"
        path = model.save_weights(net, out_dir / name, scale, split=split, seed=a.seed)
        log(f"split {split}: best epoch {rec['best_epoch']}, val ADE {v_ade:.3f} FDE {v_fde:.3f}, "
            f"val within 1σ {c1:.1%} 2σ {c2:.1%}, {rec['train_seconds']:.0f} s -> {path}")
        models[name] = {
            "split": split, "test_scene": None if split == "all" else split,
            "train_files": {p.name: sha256(p) for p in tr_files}, "val_files": {p.name: sha256(p) for p in va_files},
            "train_windows": len(train), "val_windows": len(val),
            "best_epoch": rec["best_epoch"], "epochs_run": rec["epochs_run"], "steps": rec["steps"],
            "train_seconds": round(rec["train_seconds"], 1), "val_ade": round(v_ade, 4), "val_fde": round(v_fde, 4),
            "sigma_scale": [round(float(s), 4) for s in scale], "val_within_1sigma": round(c1, 4),
            "val_within_2sigma": round(c2, 4), "file_sha256": sha256(path), "bytes": path.stat().st_size,
            "curve": [{k: round(v, 4) if isinstance(v, float) else v for k, v in c.items()} for c in rec["curve"]],
        }
    wall = time.perf_counter() - t_all
    prov["wall_seconds_last_command"] = round(wall, 1)
    prov["test_files"] = {p.name: sha256(p) for s in SCENES for p in scene_files("test", s)}
    prov_path.parent.mkdir(parents=True, exist_ok=True)
    prov_path.write_text(json.dumps(prov, indent=1, ensure_ascii=False) + "\n")
    print(f"trained {', '.join(splits)} in {wall:.0f} s (wall, {a.threads} thread(s)); provenance -> {prov_path}")
    return 0
