# includes include_cycle_b.yaml, which includes this file again
root:
  include: include_cycle_b.yaml
