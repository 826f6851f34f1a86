"""Prediction pillar (paper §3.3): tracked objects -> t_obj trajectories (Eq. 8-9)."""
from .linear import PREDICTORS, ConstantVelocityPredictor, Observation, ls_velocity, make_predictor

__all__ = ["PREDICTORS", "ConstantVelocityPredictor", "Observation", "ls_velocity", "make_predictor"]
