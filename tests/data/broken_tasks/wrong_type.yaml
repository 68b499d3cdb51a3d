root:
  detect:
    label: bulb
    retries: three
