"""`pillars train prediction` and `pillars eval prediction` (`--bench`: the in-loop predictor's timing): the
argument parsers (no heavy imports here: torch and the data load when the command runs).

    add_train_parser(train_subparsers)   # under a `train` command
    add_eval_parser(eval_subparsers)     # under an `eval` command
"""
from __future__ import annotations

import argparse

SPLITS = ("eth", "hotel", "univ", "zara1", "zara2", "all")


def _run_train(a) -> int:
    from pillars.study.prediction.train import run_train
    return run_train(a)


def _run_eval(a) -> int:
    from pillars.study.prediction.evaluate import run_eval
    return run_eval(a)


def add_train_parser(train_subparsers) -> argparse.ArgumentParser:
    p = train_subparsers.add_parser("prediction", help="train the trajectory model on ETH/UCY (CPU)")
    p.add_argument("--splits", nargs="+", choices=SPLITS,
                   help="leave-one-scene-out splits to train (default all five and 'all': the deployed lstm.pt, "
                        "trained on every scene's train files)")
    p.add_argument("--out-dir", help="weights folder (default services/prediction/weights; lstm_<scene>.pt, "
                                     "lstm.pt and the provenance lstm.json)")
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--batch", type=int, default=128)
    p.add_argument("--lr", type=float, default=3e-3)
    p.add_argument("--hidden", type=int, default=64, help="LSTM units (default 64)")
    p.add_argument("--social", type=int, default=32, help="neighbour encoding width; 0: no neighbours (default 32)")
    p.add_argument("--no-mirror", dest="mirror", action="store_false", help="no y -> -y augmentation")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    p.add_argument("--max-steps", type=int, help="stop each split after this many steps (smoke runs)")
    p.set_defaults(fn=_run_train)
    return p


def add_eval_parser(eval_subparsers) -> argparse.ArgumentParser:
    p = eval_subparsers.add_parser("prediction", help="trajectory predictors on ETH/UCY (leave one scene out) "
                                                      "beside the published figures")
    p.add_argument("--weights-dir", help="folder with lstm_<scene>.pt (default services/prediction/weights)")
    p.add_argument("--scenes", nargs="+", choices=SPLITS[:5], default=list(SPLITS[:5]))
    p.add_argument("--no-loop", dest="loop", action="store_false",
                   help="skip the learned model driven through LstmPredictor.observe/predict (the slow row)")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    p.add_argument("--bench", action="store_true",
                   help="only time LstmPredictor.predict() for 5 persons (and the linear predictor's)")
    p.add_argument("--out", help="also write the markdown to this file")
    p.set_defaults(fn=_run_eval)
    return p
