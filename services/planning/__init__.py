"""Path Planning pillar (paper §3.4): straight line when free, else PRRT* with prediction, then smoothing and
resampling into a controller-feasible path.  The algorithms are plain classes (no I/O); service.py runs them."""
from services.planning.obstacles import (Obstacle, obstacles_from_map_obj, obstacles_from_p_obj,
                                         obstacles_from_t_obj, merge_obstacles, path_collides, positions_at)
from services.planning.prrt_star import PRRTResult, PRRTStar, smooth_path, straight_line_collides
from services.planning.resample import resample_path
from services.planning.planner import PlanOutput, Planner

__all__ = ["Obstacle", "obstacles_from_map_obj", "obstacles_from_p_obj", "obstacles_from_t_obj", "merge_obstacles",
           "path_collides", "positions_at", "PRRTResult", "PRRTStar", "smooth_path", "straight_line_collides",
           "resample_path", "PlanOutput", "Planner"]
