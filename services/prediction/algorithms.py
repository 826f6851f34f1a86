"""Algo_pred: prediction.algo -> predictor class (`observe(observations)`, `predict(now) -> list[Trajectory]`),
built with `from_config(prediction_cfg)`.  The learned one ("lstm") loads on first use (torch)."""
from __future__ import annotations

from common.registry import Registry

from .linear import ConstantVelocityPredictor

PREDICTORS = Registry("prediction.algo", {
    ConstantVelocityPredictor.name: ConstantVelocityPredictor,
    "lstm": "services.prediction.lstm:LstmPredictor",
})
