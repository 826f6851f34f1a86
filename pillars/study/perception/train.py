"""`pillars train perception`: train the CNN detector (services/perception/cnn.py) on simulator frames.

Reproducible: the frames are functions of their seeds (dataset.py: train split seeds 0..n-1, validation split
seeds 10^6..), the network's initialisation is torch.manual_seed(seed), the batch order and the horizontal flips
come from numpy.random.default_rng(seed), and torch runs a fixed number of threads (default 2) on the CPU.

Targets (CenterNet): per class a heatmap on the stride-8 grid with a Gaussian bump at each labelled body's
visible-box centre (radius from the box size), the log box size and the sub-cell offset at the centre cell.
Loss: the penalty-reduced focal loss on the heatmap plus L1 on size and offset.  "Don't care" bodies
(dataset.is_dont_care) neither pull the heatmap up nor down: their boxes are masked out of the heatmap loss.

Writes the weights and, beside them, a provenance JSON: data generator version, seeds, settings, command,
torch version, data hash, validation metrics (evaluate.summary), training time.
"""
from __future__ import annotations

import functools
import hashlib
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F

from pillars.study.perception import dataset as ds
from pillars.study.perception import evaluate as ev
from services.perception import cnn

# Training precision: "bf16" runs the forward and backward passes under torch.autocast(bfloat16) with the
# master weights, optimiser and loss in fp32 (mixed precision); "fp32" everything in fp32.  Inference is fp32.
PRECISIONS = ("bf16", "fp32")
CPU_BF16_FLAGS = ("amx_bf16", "avx512_bf16")     # CPUs whose bf16 convolutions are native, not emulated


def auto_precision(cpuinfo: str | None = None) -> tuple[str, str]:
    """("bf16" | "fp32", why): bf16 only on a CPU with bf16 instructions.  Measured one step (batch 32, the
    shipped net, 2 threads): 0.11 s bf16 / 0.26 s fp32 on an AMX Xeon; 4.4 s bf16 / 0.42 s fp32 on an
    AVX2-only EPYC, where the default bf16 would have trained for seven hours."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            cpuinfo = ""
    flags = set()
    for line in cpuinfo.splitlines():
        if line.startswith("flags"):
            flags = set(line.partition(":")[2].split())
            break
    have = [f for f in CPU_BF16_FLAGS if f in flags]
    if have:
        return "bf16", f"the CPU has {', '.join(have)}"
    return "fp32", f"the CPU has none of {', '.join(CPU_BF16_FLAGS)} (bf16 would be emulated, ~10x slower)"
GRID_W, GRID_H = cnn.INPUT_W // cnn.STRIDE, cnn.INPUT_H // cnn.STRIDE
N_CLASSES = len(cnn.CLASSES)
CLASS_INDEX = {lab: cnn.CLASSES.index(det) for lab, det in ds.DETECTION_LABEL.items()}


def _radius(w: float, h: float) -> float:
    """Gaussian sigma [cells] for a box w x h [cells]: a third of CenterNet's IoU-0.7 radius, at least 0.5."""
    a, b = 1.0, w + h
    c = w * h * (1 - 0.7) / (1 + 0.7)
    r = (b - math.sqrt(b * b - 4 * a * c)) / 2 if b * b >= 4 * a * c else 0.0
    return max(0.5, r / 3.0 + 0.3)


def targets(frames: list[ds.Frame], flips: np.ndarray | None = None, distractor_weight: float = 1.0):
    """(heat, heat_weight, reg, reg_mask) arrays for a batch; flips[i] mirrors frame i left-right.
    `distractor_weight` multiplies the heatmap loss inside distractors' visible boxes (hard negatives: yellow
    boxes, cylinders and balls that are not markers), except at real centres."""
    n = len(frames)
    heat = np.zeros((n, N_CLASSES, GRID_H, GRID_W), np.float32)
    weight = np.ones((n, N_CLASSES, GRID_H, GRID_W), np.float32)
    reg = np.zeros((n, 4, GRID_H, GRID_W), np.float32)
    mask = np.zeros((n, 1, GRID_H, GRID_W), np.float32)
    gy, gx = np.mgrid[0:GRID_H, 0:GRID_W].astype(np.float32)
    W = float(frames[0].image.shape[1]) if frames else float(cnn.INPUT_W)
    for i, f in enumerate(frames):
        flip = bool(flips[i]) if flips is not None else False
        # far first: a nearer body's centre target overwrites a farther one in the same cell
        for lb in sorted(f.labels, key=lambda lb: -lb.range):
            if lb.label == "distractor" and distractor_weight != 1.0:
                x0, y0, x1, y1 = ds.edge_box(lb)
                if flip:
                    x0, x1 = W - x1, W - x0
                gx0, gx1 = int(x0 // cnn.STRIDE), int(math.ceil(x1 / cnn.STRIDE))
                gy0, gy1 = int(y0 // cnn.STRIDE), int(math.ceil(y1 / cnn.STRIDE))
                weight[i, :, gy0:gy1, gx0:gx1] *= distractor_weight
                continue
            if lb.label not in CLASS_INDEX:
                continue
            c = CLASS_INDEX[lb.label]
            x0, y0, x1, y1 = ds.edge_box(lb)
            if flip:
                x0, x1 = W - x1, W - x0
            if ds.is_dont_care(lb):
                gx0, gx1 = int(x0 // cnn.STRIDE), int(math.ceil(x1 / cnn.STRIDE))
                gy0, gy1 = int(y0 // cnn.STRIDE), int(math.ceil(y1 / cnn.STRIDE))
                weight[i, c, gy0:gy1, gx0:gx1] = 0.0
                continue
            cx, cy = 0.5 * (x0 + x1) / cnn.STRIDE, 0.5 * (y0 + y1) / cnn.STRIDE      # [cells]
            w, h = (x1 - x0) / cnn.STRIDE, (y1 - y0) / cnn.STRIDE
            jx, jy = min(int(cx), GRID_W - 1), min(int(cy), GRID_H - 1)
            s = _radius(w, h)
            g = np.exp(-((gx - (jx + 0.5)) ** 2 + (gy - (jy + 0.5)) ** 2) / (2 * s * s))
            heat[i, c] = np.maximum(heat[i, c], g)
            heat[i, c, jy, jx] = 1.0
            reg[i, :, jy, jx] = (math.log(w), math.log(h), cx - jx, cy - jy)
            mask[i, 0, jy, jx] = 1.0
    weight = np.where(heat >= 1.0, 1.0, weight)          # a real centre beats an overlapping don't-care box
    return heat, weight, reg, mask


def loss_fn(out: torch.Tensor, heat, weight, reg, mask) -> tuple[torch.Tensor, dict]:
    logits = out[:, :N_CLASSES]
    p = torch.sigmoid(logits).clamp(1e-4, 1 - 1e-4)
    pos = (heat >= 1.0).float()
    neg_w = (1 - heat) ** 4
    pos_loss = -(torch.log(p) * (1 - p) ** 2 * pos)
    neg_loss = -(torch.log(1 - p) * p ** 2 * neg_w * (1 - pos))
    n_pos = pos.sum().clamp(min=1.0)
    l_heat = ((pos_loss + neg_loss) * weight).sum() / n_pos
    r = out[:, N_CLASSES:N_CLASSES + 4]
    n_reg = mask.sum().clamp(min=1.0)
    l_size = (F.l1_loss(r[:, :2], reg[:, :2], reduction="none") * mask).sum() / n_reg
    l_off = (F.l1_loss(r[:, 2:], reg[:, 2:], reduction="none") * mask).sum() / n_reg
    total = l_heat + l_size + l_off
    return total, {"heat": l_heat.item(), "size": l_size.item(), "offset": l_off.item()}


def _batch(frames: list[ds.Frame], idx: np.ndarray, flips: np.ndarray, distractor_weight: float = 1.0):
    imgs = np.stack([frames[i].image for i in idx])
    imgs = np.where(flips[:, None, None, None], imgs[:, :, ::-1], imgs)
    x = cnn.to_input(np.ascontiguousarray(imgs))
    t = [torch.from_numpy(a) for a in targets([frames[i] for i in idx], flips, distractor_weight)]
    return x, t


def validate(net, frames: list[ds.Frame], score_threshold: float = 0.35) -> ev.Tally:
    net.eval()
    tally = ev.Tally()
    t0 = time.process_time()
    with torch.inference_mode():
        for i in range(0, len(frames), 32):
            chunk = frames[i:i + 32]
            dets = cnn.decode(net(cnn.to_input([f.image for f in chunk])), score_threshold=score_threshold)
            for f, d in zip(chunk, dets):
                score_frame_safe(tally, d, f)
    tally.cpu_s = time.process_time() - t0
    net.train()
    return tally


def score_frame_safe(tally: ev.Tally, dets, frame: ds.Frame) -> None:
    ev.score_frame(tally, dets, frame.labels, frame.image.shape[1])


THRESHOLD_GRID = tuple(round(0.2 + 0.025 * k, 3) for k in range(29))      # 0.2 .. 0.9
FP_COST = 2.0                   # a false positive costs as much as two missed labels (the FP target is the tightest)


def choose_thresholds(net, frames: list[ds.Frame]) -> dict:
    """Per class the heatmap score threshold on the VALIDATION frames that minimises missed labels (0.8-6 m, not
    don't care) + FP_COST x false positives of that class; returns {class: {threshold, recall, fp, ...}}."""
    net.eval()
    with torch.inference_mode():
        raw = [cnn.decode(net(cnn.to_input([f.image for f in frames[i:i + 32]])), score_threshold=THRESHOLD_GRID[0])
               for i in range(0, len(frames), 32)]
    dets = [d for chunk in raw for d in chunk]
    net.train()
    lo, hi = ev.TARGET_RANGE
    out = {}
    for cls in cnn.CLASSES:
        best = None
        for t in THRESHOLD_GRID:
            tally = ev.Tally()
            for f, d in zip(frames, dets):
                score_frame_safe(tally, [x for x in d if x.label != cls or x.score >= t], f)
            r, n = tally.recall(cls, lambda r: lo <= r.range <= hi)
            missed = round((1 - (r or 0.0)) * n)
            cost = missed + FP_COST * tally.fp[cls]
            if best is None or cost < best["cost"]:
                best = {"threshold": t, "cost": cost, "recall_0.8-6m": round(r or 0.0, 4), "labels": n,
                        "missed": missed, "fp": tally.fp[cls], "frames": len(frames)}
        out[cls] = best
    return out


def fold_thresholds(net, thresholds: dict[str, float], operating: float = cnn.DEFAULT_SCORE_THRESHOLD) -> dict:
    """Shift each class's heatmap logit bias so that score >= thresholds[cls] becomes score >= `operating` (the
    detector's one threshold): peaks and their order are unchanged (the sigmoid is monotonic).  Returns the shifts."""
    def logit(p):
        return math.log(p / (1 - p))
    shifts = {}
    with torch.no_grad():
        for c, cls in enumerate(cnn.CLASSES):
            shift = logit(operating) - logit(thresholds[cls])
            net.out.bias[c] += shift
            shifts[cls] = round(shift, 4)
    return shifts


def train(out: Path, n_train: int = 8000, n_val: int = 400, epochs: int = 10, batch: int = 32, lr: float = 3e-3,
          seed: int = 0, threads: int = 2, jobs: int = 2, max_steps: int | None = None,
          channels: tuple[int, ...] = cnn.DEFAULT_CHANNELS, command: str | None = None,
          hard_share: float = 0.0, distractor_weight: float = 1.0, calibrate: bool = True,
          precision: str = "auto", init: Path | str | None = None,
          log=functools.partial(print, flush=True)) -> dict:
    """Train, validate, write `out` (weights) and `out` with .json (provenance); returns the provenance.
    precision "auto": auto_precision().  init: weights to start from (fine-tuning; their channels are used and
    their file's sha256 and provenance go into this one's)."""
    t_start = time.perf_counter()
    torch.set_num_threads(threads)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    log(f"rendering {n_train} train + {n_val} validation frames ({ds.DATASET_VERSION}, hard share {hard_share}), "
        f"{jobs} processes")
    train_frames = ds.mixed("train", n_train, hard_share, jobs=jobs)
    val_frames = ds.mixed("validation", n_val, hard_share, jobs=jobs)
    t_data = time.perf_counter() - t_start
    data_hash = ds.frames_hash(train_frames)
    log(f"  {t_data:.1f} s; train data sha256 {data_hash[:16]}…")
    precision_why = "asked for"
    if precision == "auto":
        precision, precision_why = auto_precision()
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be auto or one of {', '.join(PRECISIONS)}, not {precision!r}")
    log(f"  precision {precision} ({precision_why})")
    bf16 = precision == "bf16"
    parent = None
    if init is not None:
        net, meta = cnn.load_weights(init)
        channels = net.channels
        init = Path(init)
        parent_prov = init.with_suffix(".json")
        parent = {"file": init.name, "sha256": hashlib.sha256(init.read_bytes()).hexdigest(),
                  "provenance": json.loads(parent_prov.read_text()) if parent_prov.is_file() else None}
        log(f"  starting from {init} (sha256 {parent['sha256'][:16]}…, channels {list(channels)})")
    else:
        net = cnn.CenterNetSmall(channels)
    if bf16:     # oneDNN's bf16 convolutions want NHWC; 2.3x faster per step on this machine's AMX cores
        net = net.to(memory_format=torch.channels_last)
    net.train()
    steps_per_epoch = max(1, n_train // batch)
    total_steps = steps_per_epoch * epochs if max_steps is None else max_steps
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=max(total_steps, 2), pct_start=0.1)
    step, losses, history = 0, [], []
    t_train = time.perf_counter()
    done = False
    for epoch in range(epochs):
        order = rng.permutation(n_train)
        flips = rng.random(n_train) < 0.5
        for b in range(steps_per_epoch):
            idx = order[b * batch:(b + 1) * batch]
            if len(idx) == 0:
                break
            x, (heat, weight, reg, mask) = _batch(train_frames, idx, flips[idx], distractor_weight)
            if bf16:
                x = x.contiguous(memory_format=torch.channels_last)
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                y = net(x)
            loss, parts = loss_fn(y.float(), heat, weight, reg, mask)     # the loss in fp32 either way
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            losses.append(loss.item())
            step += 1
            if step % 50 == 0 or step == total_steps:
                log(f"  epoch {epoch + 1}/{epochs} step {step}/{total_steps} loss {np.mean(losses[-50:]):.4f} "
                    f"(heat {parts['heat']:.3f} size {parts['size']:.3f} offset {parts['offset']:.3f}) "
                    f"{time.perf_counter() - t_train:.0f} s")
            if step >= total_steps:
                done = True
                break
        if val_frames and (done or epoch == epochs - 1 or (epoch + 1) % 3 == 0):
            s = ev.summary(validate(net, val_frames))
            history.append({"epoch": epoch + 1, "step": step, **s})
            log(f"  validation after epoch {epoch + 1}: " + ", ".join(f"{k} {v}" for k, v in s.items()))
        if done:
            break
    train_s = time.perf_counter() - t_train
    net = net.to(memory_format=torch.contiguous_format)     # the weights file holds plain fp32 NCHW tensors
    metrics = history[-1] if history else {}
    calibration, shifts = None, None
    if calibrate and val_frames:
        calibration = choose_thresholds(net, val_frames)
        shifts = fold_thresholds(net, {c: v["threshold"] for c, v in calibration.items()})
        metrics = {"after_threshold_calibration": True, **ev.summary(validate(net, val_frames))}
        log("  per-class thresholds on validation: " + ", ".join(f"{c} {v['threshold']}" for c, v in calibration.items())
            + "; after folding them into the heatmap bias: " + ", ".join(f"{k} {v}" for k, v in metrics.items()))
    prov = {
        "what": "CNN detector weights (services/perception/cnn.py), trained by pillars train perception",
        "format": cnn.FORMAT,
        "data_generator": ds.DATASET_VERSION,
        "train_seeds": _seed_ranges("train", n_train, hard_share),
        "validation_seeds": _seed_ranges("validation", n_val, hard_share) if n_val else None,
        "hard_share": hard_share, "distractor_weight": distractor_weight,
        "train_settings": ds.TRAIN.as_dict(),
        "train_hard_settings": ds.TRAIN_HARD.as_dict() if hard_share else None,
        "validation_settings": ds.VALIDATION.as_dict(),
        "validation_hard_settings": ds.VALIDATION_HARD.as_dict() if hard_share else None,
        "train_data_sha256": data_hash,
        "seed": seed, "epochs": epochs, "batch": batch, "lr": lr, "steps": step, "channels": list(channels),
        "threads": threads, "precision": precision, "precision_why": precision_why,
        "init": parent,
        "command": command or " ".join(sys.argv),
        "torch": torch.__version__, "numpy": np.__version__, "python": platform.python_version(),
        "machine": platform.machine(),
        "final_loss": float(np.mean(losses[-20:])) if losses else None,
        "validation_metrics": metrics,
        "score_thresholds": {c: v["threshold"] for c, v in calibration.items()} if calibration else None,
        "threshold_calibration": calibration, "heatmap_bias_shift": shifts,
        "validation_history": history,
        "data_seconds": round(t_data, 1), "train_seconds": round(train_s, 1),
        "total_seconds": round(time.perf_counter() - t_start, 1),
    }
    out = Path(out)
    cnn.save_weights(net, out, data_generator=ds.DATASET_VERSION, train_data_sha256=data_hash, seed=seed,
                     score_thresholds_folded=prov["score_thresholds"])
    prov["weights_bytes"] = out.stat().st_size
    out.with_suffix(".json").write_text(json.dumps(prov, indent=1) + "\n")
    log(f"wrote {out} ({out.stat().st_size / 1e3:.0f} kB) and {out.with_suffix('.json')} "
        f"in {prov['total_seconds']:.0f} s")
    return prov


def _seed_ranges(name: str, n: int, hard_share: float) -> list:
    """[first, last] seed of the plain frames, then [first, last] of the hard ones if any (ds.mixed)."""
    n_hard = int(round(n * hard_share))
    first = ds.SPLITS[name]
    plain = [first, first + n - n_hard - 1]
    return plain if not n_hard else [plain, [first + ds.HARD_OFFSET, first + ds.HARD_OFFSET + n_hard - 1]]


# ---- command line (the parser: pillars/study/perception/commands.py) ------------------------------------------
def run_train(a) -> int:
    out = Path(a.out or cnn.WEIGHTS).resolve()
    shown = out.relative_to(Path.cwd()) if out.is_relative_to(Path.cwd()) else out
    cmd = (f"pillars train perception --out {shown} --frames {a.frames} --val-frames {a.val_frames} "
           f"--epochs {a.epochs} --batch {a.batch} --lr {a.lr} --seed {a.seed} --threads {a.threads} --jobs {a.jobs}"
           + f" --channels {' '.join(str(c) for c in a.channels)} --hard-share {a.hard_share}"
           f" --distractor-weight {a.distractor_weight}"
           + f" --precision {a.precision}" + (f" --max-steps {a.max_steps}" if a.max_steps else "")
           + (f" --init {a.init}" if a.init else "")
           + ("" if a.calibrate else " --no-calibrate"))
    train(out, a.frames, a.val_frames, a.epochs, a.batch, a.lr, a.seed, a.threads, a.jobs, a.max_steps,
          channels=tuple(a.channels), command=cmd, hard_share=a.hard_share, distractor_weight=a.distractor_weight,
          calibrate=a.calibrate, precision=a.precision, init=a.init)
    return 0
