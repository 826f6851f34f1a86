"""Perception pillar (paper §3.1): camera -> bboxes.  Algorithms in `detector` and `person`, their table in
`algorithms`, the loop in `service`."""
from .algorithms import DETECTORS
from .detector import Detection, MarkerDetector, decode_image

__all__ = ["DETECTORS", "Detection", "MarkerDetector", "decode_image"]
