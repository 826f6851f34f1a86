"""The estimation pillar's two algorithm tables.

Algo_Robot: estimation.algo -> robot state estimator (`update(x_imu) -> RobotState`), built with
`from_config(estimation_cfg, robot_cfg)`.
Algo_Map: estimation.mapping.algo -> mapping (`update(detections, pose, stamp) -> list[MappedObject]`), built
with `from_config(mapping_cfg, robot_cfg)`."""
from __future__ import annotations

from common.registry import Registry

from .ekf import EKFRobotStateEstimator
from .mapping import SimpleMapping, TrackingMapping
from .robot_state import RobotStateEstimator

ROBOT_STATE_ALGOS = Registry("estimation.algo", {
    RobotStateEstimator.name: RobotStateEstimator,
    EKFRobotStateEstimator.name: EKFRobotStateEstimator,
})

MAPPING_ALGOS = Registry("estimation.mapping.algo", {
    SimpleMapping.name: SimpleMapping,
    TrackingMapping.name: TrackingMapping,
})
