root:
  move_arm:
    position: [0.4, 0.0, 0.3]
    offset: [0.0, 0.0, 0.1]
