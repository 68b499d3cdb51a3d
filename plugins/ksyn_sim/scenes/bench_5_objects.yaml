# Perception benchmark: a table with five separated objects (ksyn bench perception).
# Format: plugins/ksyn_sim/scene.py (base frame, metres, radians). The camera sits 0.55 m above the
# table top, behind the table, looking down at its middle; the robot base is at the origin.
camera:
  position_m: [1.0, 0.0, 0.55]
  look_at_m: [0.45, 0.0, 0.0]
table:
  size_m: [0.8, 1.0]
  center_m: [0.45, 0.0]
  height_m: 0.0
  color: [0.55, 0.42, 0.30]
objects:
  - name: coke_can
    position_m: [0.45, 0.0]
  - name: cube
    position_m: [0.38, 0.20]
    yaw_rad: 0.5
  - name: lemon
    position_m: [0.55, -0.18]
    yaw_rad: 1.0
  - name: juice
    position_m: [0.32, -0.20]
    yaw_rad: -0.4
  - name: mouse
    position_m: [0.60, 0.16]
    yaw_rad: 2.0
