# Mount a bulb on its socket (paper, Sec. IV, task 1): tripod grasp at e_g = (-0.18, 0.21), carry it
# over the socket and lower it slowly into the socket's mouth, where the thread catches its base; then
# the rotation primitive through e_m1 -0.19 -> -0.05, e_m2 0.21 -> 0.37 closes the synergy further about
# the caught bulb, so the grip force rises (2.38 N -> about 3.57 N in the paper, Eq. 4), and the wrist
# turns the bulb in with that grip until it seats.
task: mount_bulb
description: Pick the bulb, bring it over the socket and screw it in with the rotation primitive.
cell:
  sensor: {scene: mount_bulb}
params:
  label: bulb
  above_socket_m: {default: [0.40, -0.12, 0.20], help: "hand position above the socket, base frame (m)"}
  socket_m: {default: [0.40, -0.12, 0.174], help: "hand position with the bulb's base at the socket's thread, base frame (m)"}
root:
  sequence:
    name: mount bulb
    memory: true
    children:
      - open_hand: {}
      - include: lib/pick.yaml
        name: pick bulb
        with: {label: "${label}", primitive: tripod, grasp_point: [-0.18, 0.21]}
      - include: lib/carry.yaml
        name: bring bulb over socket
        with: {position_m: "${above_socket_m}"}
      # Slowly, as into a real socket: the thread takes the base where it meets it.
      - name: lower bulb into socket
        move_arm: {position: "${socket_m}", speed_mps: 0.02, grip_min_n: 0.5}
      - name: screw bulb in
        manipulate:
          primitive: rotation
          via_points:
            - {t: 0.0, e: [-0.19, 0.21]}
            - {t: 2.0, e: [-0.05, 0.37]}
          force_band: [1.0, 6.0]
      # Then the wrist turns the held bulb about its axis (the tool frame's z), clockwise seen from
      # above: 125 degrees, past the socket's seat, while the grip must hold. A tripod's fingers alone
      # cannot turn a 3 cm bulb through the 108 degrees to the seat.
      - name: turn bulb in
        move_arm: {offset: [0.0, 0.0, 0.0], orientation: [0.461749, 0.0, 0.0, -0.887011], speed_mps: 0.1, grip_min_n: 0.5}
