"""Prediction pillar (paper §3.3): tracked objects -> t_obj trajectories (Eq. 8-9).  The algorithm table
(Algo_pred) is in `algorithms`; the tracker used when Mapping is off in `tracker`."""
from .algorithms import PREDICTORS
from .linear import ConstantVelocityPredictor, Observation, ls_velocity
from .tracker import PObjTracker

__all__ = ["PREDICTORS", "ConstantVelocityPredictor", "Observation", "PObjTracker", "ls_velocity"]
