root:
  parallel:
    policy: success_on_some
    children:
      - wait: {seconds: 1}
      - open_hand: {}
