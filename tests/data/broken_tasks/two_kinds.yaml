root:
  sequence:
    memory: true
    children:
      - detect: {label: bulb}
        wait: {seconds: 1}
