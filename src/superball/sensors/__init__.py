"""Sensor models (ch. 5): UWB ranging so far (IMU, encoders and the MCAP sensor log follow with issue 4)."""
