"""Teleoperation sources for `ksyn teach`: recorded keypoints and MediaPipe hand tracking."""
