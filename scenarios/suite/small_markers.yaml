name: small_markers
description: "Four small markers (radius 0.08 m, 0.4 m tall, the smallest of issue 11's range) on and beside the straight path to (3, 1): (0.9, 0.3) on it, (1.5, 0.1) and (2.4, 0.6) just off it, (1.8, 0.9) near the work area's edge. Tests that thin bodies are seen and kept apart at range. Expected: reached, no collision."
goal: [3.0, 1.0]
objects:
  - {x: 0.9, y: 0.30, radius: 0.08, height: 0.4}
  - {x: 1.5, y: 0.10, radius: 0.08, height: 0.4}
  - {x: 1.8, y: 0.90, radius: 0.08, height: 0.4}
  - {x: 2.4, y: 0.60, radius: 0.08, height: 0.4}
