# Mount the bulb: the bulb and its socket, with a cube and a coke can as distractors.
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
  - name: bulb
    position_m: [0.45, 0.10]
    yaw_rad: 0.0
  - name: socket
    position_m: [0.40, -0.12]
  - name: cube
    position_m: [0.58, 0.22]
    yaw_rad: 0.4
  - name: coke_can
    position_m: [0.30, -0.28]
