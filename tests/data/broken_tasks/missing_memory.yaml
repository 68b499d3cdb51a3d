root:
  selector:
    children:
      - wait: {seconds: 1}
