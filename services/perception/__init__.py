"""Perception pillar (paper §3.1): camera -> bboxes.  Algorithms in `detector`, the loop in `service`."""
from .detector import DETECTORS, Detection, MarkerDetector, decode_image, make_detector

__all__ = ["DETECTORS", "Detection", "MarkerDetector", "decode_image", "make_detector"]
