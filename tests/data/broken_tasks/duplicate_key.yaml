root:
  detect:
    label: bulb
    label: lemon
