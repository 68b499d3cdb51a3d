# four independent mistakes: every one must be reported
task: many
root:
  sequence:
    memory: yes please
    children:
      - detect: {label: bulb, min_score: -0.2}
      - wiat: {seconds: 1}
      - synergy_grasp: {primitive: tripd, duration_s: 0}
