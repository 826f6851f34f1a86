"""Algo_perc: perception.algo -> detector class (`update(image_bgr) -> list[Detection]`).

The person detectors are loaded by name, on first use: a marker-only pipeline never imports person.py (or
builds cv2's HOG).  A learned detector joins here later."""
from __future__ import annotations

from common.registry import Registry

from .detector import MarkerDetector

DETECTORS = Registry("perception.algo", {
    MarkerDetector.name: MarkerDetector,
    "hog": "services.perception.person:HogPersonDetector",
    "marker+hog": "services.perception.person:MarkerAndPersonDetector",
    "ssdlite": "services.perception.ssdlite:SsdlitePersonDetector",
    "cnn": "services.perception.cnn:CnnDetector",
})
