"""State estimation pillar (paper §3.2): x_imu -> x_v (Eq. 3-5, optionally + EKF) and Simple Mapping
p_obj -> map_obj.  The algorithm tables (Algo_Robot, Algo_Map) are in `algorithms`."""
from .algorithms import MAPPING_ALGOS, ROBOT_STATE_ALGOS
from .ekf import EKFRobotStateEstimator, UnicycleEKF
from .mapping import LOOMO_FOV_HALF, SimpleMapping, TrackingMapping
from .robot_state import RobotState, RobotStateEstimator

__all__ = ["MAPPING_ALGOS", "ROBOT_STATE_ALGOS", "EKFRobotStateEstimator", "UnicycleEKF", "LOOMO_FOV_HALF",
           "SimpleMapping", "TrackingMapping", "RobotState", "RobotStateEstimator"]
