# Squeeze the lemon into the glass of water, with a ball and a soap bar as distractors.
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
  - name: lemon
    position_m: [0.45, 0.08]
    yaw_rad: 0.6
  - name: glass
    position_m: [0.42, -0.12]
  - name: ball
    position_m: [0.60, 0.25]
  - name: soap
    position_m: [0.30, 0.24]
    yaw_rad: -0.3
