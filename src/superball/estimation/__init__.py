"""State estimation (ch. 5): UWB self-calibration, in progress (the UKF follows with issue 4)."""
