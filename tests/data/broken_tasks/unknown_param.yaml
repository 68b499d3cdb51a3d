root:
  detect: {label: bulb, retires: 3}
