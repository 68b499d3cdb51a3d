root:
  sequence:
    memory: false
    children:
      - wait: {seconds: 0.1}
      - include: include_cycle_a.yaml
