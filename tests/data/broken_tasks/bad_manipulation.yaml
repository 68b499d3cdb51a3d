root:
  sequence:
    memory: true
    children:
      - detect: {label: bulb}
      - synergy_grasp: {primitive: tripod}
      - manipulate:
          primitive: rotation
          via_points:
            - {t: 0.0, e: [-0.19, 0.21]}
            - {t: 2.0}
          priorities:
            - {fingers: [indx, middle], weight: 0.5}
          force_band: [5.0, 1.0]
