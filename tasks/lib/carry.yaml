# Lift what the hand holds and carry it to a position in the robot base frame.
# The target (socket, glass, board) is a task prop the recogniser is not trained on (the paper's 24
# training objects), so its place is a parameter: the simulated scenes' layout by default.
task: carry
description: Lift the held object and move the hand to a fixed position.
params:
  position_m: {help: "hand position to carry the object to, base frame (m)"}
  lift_m: {default: 0.10, help: "lift height before moving (m)"}
  speed_mps: {default: 0.25, help: "arm speed (m/s)"}
  grip_min_n: {default: 0.5, help: "the move fails when the grip force stays below this (N): the object is not held"}
root:
  sequence:
    memory: true
    children:
      - name: lift
        move_arm: {offset: [0.0, 0.0, "${lift_m}"], speed_mps: "${speed_mps}", grip_min_n: "${grip_min_n}"}
      - name: carry
        move_arm: {position: "${position_m}", speed_mps: "${speed_mps}", grip_min_n: "${grip_min_n}"}
