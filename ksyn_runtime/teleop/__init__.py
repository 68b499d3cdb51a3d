"""Teaching from a human hand: wrist frame, vector retargeting, the teleoperation loop's pure parts.

`wrist` puts 21 MediaPipe hand keypoints into the hand's own (MANO) wrist frame, `kinematics` is the
robot hand's forward kinematics and frame Jacobians (pinocchio, from URDF text), `retarget` the
vector retargeting of AnyTeleop / dex-retargeting (and its DexPilot variant) on top of them, `config`
the per-hand configurations a hand plugin publishes (one per method), and `stream` the low-pass filter and speed limit between the
retargeted joints and the hand. No file, camera or bus access here: sources are `teleop` plugins.
"""
