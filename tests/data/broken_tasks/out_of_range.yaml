root:
  detect: {label: bulb, min_score: 1.5}
