root:
  include: lib/find.yaml
  with:
    lable: bulb
