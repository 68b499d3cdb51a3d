# Lift what the hand holds, find the target object and move the hand to an offset above it.
# Writes the target's detection to `target_detection` (the held object's stays in `detection`).
task: place_over
description: Lift, detect the target and move over it.
params:
  target: {help: "label of the object to move over, e.g. socket"}
  offset_m: {default: [0.0, 0.0, 0.12], help: "hand position relative to the target's centroid (m)"}
  lift_m: {default: 0.10, help: "lift height before moving (m)"}
root:
  sequence:
    memory: true
    children:
      - name: lift
        move_arm: {offset: [0.0, 0.0, "${lift_m}"]}
      - name: find ${target}
        detect: {label: "${target}", output: target_detection, min_score: 0.3}
      - name: move over ${target}
        move_arm: {relative_to: target_detection, offset: "${offset_m}"}
