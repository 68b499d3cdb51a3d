params:
  label: {help: "what to find"}
  retries: 1
root:
  detect: {label: "${label}", retries: "${retries}"}
