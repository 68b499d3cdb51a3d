root:
  sequence:
    memory: true
    children:
      - open_hand
      - {}
