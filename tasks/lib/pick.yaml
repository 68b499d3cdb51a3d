# Find an object, approach it and close the hand on it along a synergy grasp plan.
# Writes the detection to `detection` and the grasp (reached synergy values, grip force) to `grasp`.
task: pick
description: Detect an object, approach it with a preshaped hand, and grasp it on its synergies.
params:
  label: {help: "object label to pick, e.g. bulb"}
  primitive: {default: tripod, help: "grasp primitive: power, precision or tripod"}
  grasp_point: {default: null, help: "synergy end-point e_g [e1, e2]; null: from the object (Eq. 7)"}
  current_threshold_a: {default: 0.288, help: "motor current (A) at which a finger stops closing: 0.288 A is a moving INSPIRE digit pressing 2.38 N, the paper's grasp force"}
  approach_m: {default: [0.0, 0.0, 0.08], help: "pre-grasp position relative to the object (m)"}
  approach_orientation: {default: null, help: "tool orientation (w, x, y, z) to approach with; null: keep the current one"}
  approach_via_m: {default: null, help: "point relative to the object to pass first, then straight in (a side approach); null: none"}
  retries: {default: 2, help: "perception queries after the first"}
root:
  sequence:
    memory: true
    children:
      - name: find ${label}
        detect: {label: "${label}", retries: "${retries}", min_score: 0.5, timeout_s: 5.0}
      - name: approach ${label}
        pre_grasp: {offset_m: "${approach_m}", preshape: "${primitive}", orientation: "${approach_orientation}", via_m: "${approach_via_m}"}
      - name: grasp ${label}
        synergy_grasp:
          primitive: ${primitive}
          end_point: ${grasp_point}
          current_threshold_a: ${current_threshold_a}
          duration_s: 1.5
