"""Prediction pillar (paper §3.3): tracked objects -> t_obj trajectories (Eq. 8-9).  The algorithm table
(Algo_pred) is in `algorithms`."""
from .algorithms import PREDICTORS
from .linear import ConstantVelocityPredictor, Observation, ls_velocity

__all__ = ["PREDICTORS", "ConstantVelocityPredictor", "Observation", "ls_velocity"]
