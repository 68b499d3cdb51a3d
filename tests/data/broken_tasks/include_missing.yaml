root:
  sequence:
    memory: true
    children:
      - include: lib/no_such_file.yaml
