root:
  sequence:
    memory: true
    children:
      - detect: {label: bulb, output: bulb_detection}
      - pre_grasp: {}
