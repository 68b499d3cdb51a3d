root:
  sequence:
    memory: true
    children:
      - detcet: {label: bulb}
