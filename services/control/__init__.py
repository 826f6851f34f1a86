"""Control pillar (paper §3.5): kinematic MPC (CasADi) following the planned path.  The algorithms are plain
classes (no I/O); service.py runs them every Δt_control."""
from services.control.algorithms import CONTROL_ALGOS
from services.control.mpc import MPC, MPCResult
from services.control.tracker import PathTracker, Reference, path_array
from services.control.controller import Controller, ControlOutput

__all__ = ["CONTROL_ALGOS", "MPC", "MPCResult", "PathTracker", "Reference", "path_array", "Controller", "ControlOutput"]
