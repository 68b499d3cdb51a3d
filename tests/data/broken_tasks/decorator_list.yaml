root:
  retry:
    n: 0
    child:
      - wait: {seconds: 1}
      - wait: {seconds: 2}
