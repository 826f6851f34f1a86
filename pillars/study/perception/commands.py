"""`pillars train perception` and `pillars eval perception`: the argument parsers (no heavy imports here: torch,
the renderer and the detectors load when the command runs).

    add_train_parser(train_subparsers)   # under a `train` command
    add_eval_parser(eval_subparsers)     # under an `eval` command
"""
from __future__ import annotations

import argparse

DETECTOR_NAMES = ("marker", "hog", "marker+hog", "ssdlite", "cnn")


def _run_train(a) -> int:
    from pillars.study.perception.train import run_train
    return run_train(a)


def _run_eval(a) -> int:
    from pillars.study.perception.evaluate import run_eval
    return run_eval(a)


def add_train_parser(train_subparsers) -> argparse.ArgumentParser:
    p = train_subparsers.add_parser("perception", help="train the CNN detector on simulator frames (CPU)")
    p.add_argument("--out", help="weights file (default services/perception/weights/cnn_detector.pt; "
                                 "the provenance goes beside it as .json)")
    p.add_argument("--frames", type=int, default=12000, help="training frames (default 12000)")
    p.add_argument("--val-frames", type=int, default=600, help="validation frames (default 600)")
    p.add_argument("--epochs", type=int, default=16)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--lr", type=float, default=3e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    p.add_argument("--jobs", type=int, default=2, help="processes rendering the frames (default 2)")
    p.add_argument("--precision", choices=("auto", "bf16", "fp32"), default="auto",
                   help="training precision: auto (default: bf16 mixed precision on a CPU with bf16 instructions, "
                        "about 2x faster there; else fp32, as emulated bf16 is ~10x slower), bf16 or fp32; "
                        "inference is fp32 either way")
    p.add_argument("--init", help="weights to start from (fine-tuning; their channel widths are used)")
    p.add_argument("--max-steps", type=int, help="stop after this many steps (smoke runs)")
    p.add_argument("--channels", type=int, nargs=5, default=[8, 16, 48, 96, 96],
                   help="channel widths at strides 2, 4, 8, 16, 32 (default 8 16 48 96 96)")
    p.add_argument("--hard-share", type=float, default=0.35,
                   help="share of train and validation frames drawn with the hard settings (default 0.35)")
    p.add_argument("--distractor-weight", type=float, default=2.0,
                   help="heatmap loss weight inside distractors' boxes (hard negatives; default 2)")
    p.add_argument("--no-calibrate", dest="calibrate", action="store_false",
                   help="keep the 0.35 threshold instead of per-class thresholds chosen on the validation frames")
    p.set_defaults(fn=_run_train)
    return p


def add_eval_parser(eval_subparsers) -> argparse.ArgumentParser:
    p = eval_subparsers.add_parser("perception", help="detectors side by side on the held-out simulator frames")
    p.add_argument("--frames", type=int, default=500, help="held-out frames (default 500)")
    p.add_argument("--offset", type=int, default=0, help="first held-out frame")
    p.add_argument("--detectors", nargs="+", default=list(DETECTOR_NAMES), choices=DETECTOR_NAMES)
    p.add_argument("--weights", help="CNN weights (default services/perception/weights/cnn_detector.pt)")
    p.add_argument("--jobs", type=int, default=2, help="processes rendering the frames (default 2)")
    p.add_argument("--out", help="also write the markdown table to this file")
    p.set_defaults(fn=_run_eval)
    return p
