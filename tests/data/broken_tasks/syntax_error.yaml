root:
  sequence:
    memory: true
    children:
      - wait: {seconds: 1
      - open_hand: {}
