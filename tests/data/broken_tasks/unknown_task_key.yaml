task: x
parmas: {label: bulb}
root:
  wait: {seconds: 1}
