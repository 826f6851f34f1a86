"""Learned perception: the dataset from the simulator, training and evaluation of the detectors (`pillars train perception`, `pillars eval perception`)."""
