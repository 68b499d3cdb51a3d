root:
  include: lib/find.yaml
  with: {label: bulb, retries: -1}
