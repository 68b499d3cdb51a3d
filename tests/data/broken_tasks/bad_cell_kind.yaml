cell:
  sensr: {scene: mount_bulb}
root:
  wait: {seconds: 0.1}
