# Spray cleanser on the board: the spray bottle and the board, with a duster and a box as distractors.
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
  - name: spray
    position_m: [0.45, 0.10]
    yaw_rad: 1.2
  - name: board
    position_m: [0.35, -0.15]
    yaw_rad: 1.5708
  - name: duster
    position_m: [0.58, 0.26]
    yaw_rad: 0.3
  - name: box
    position_m: [0.62, -0.05]
    yaw_rad: -0.5
