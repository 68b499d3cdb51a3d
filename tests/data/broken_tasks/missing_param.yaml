root:
  sequence:
    memory: true
    children:
      - detect: {label: bulb}
      - synergy_grasp: {primitive: tripod}
      - manipulate:
          primitive: rotation
