params:
  label: bulb
root:
  detect: {label: "${lable}"}
