"""State estimation pillar (paper §3.2): x_imu -> x_v (Eq. 3-5, optionally + EKF) and Simple Mapping
p_obj -> map_obj."""
from .mapping import LOOMO_FOV_HALF, MAPPING_ALGOS, SimpleMapping, make_mapping
from .ekf import EKFRobotStateEstimator, UnicycleEKF
from .robot_state import ROBOT_STATE_ALGOS, RobotState, RobotStateEstimator, make_robot_state_estimator

__all__ = ["LOOMO_FOV_HALF", "MAPPING_ALGOS", "SimpleMapping", "make_mapping",
           "EKFRobotStateEstimator", "UnicycleEKF", "ROBOT_STATE_ALGOS", "RobotState", "RobotStateEstimator", "make_robot_state_estimator"]
