"""What the sensor plugins share (simulated camera, file replay, RealSense): frame pacing.

`FramePacer` (in `ksyn_runtime.sensors.pacing`) keeps a sensor that makes its own frames to its
`rate_hz` on the cell's clock.
"""

from ksyn_runtime.sensors.pacing import FramePacer

__all__ = ["FramePacer"]
