# Spray cleanser on a board (paper, Sec. IV, task 3): tripod grasp at e_g = (-0.11, 0.38); thumb,
# little and ring fingers hold the bottle while index and middle press the trigger, the two parts
# regulated independently with priority 0.5 each (Eq. 3), through e_m1 -0.1 -> 0.14,
# e_m2 0.39 -> 0.48; the grip force rises from 2.38 N to about 4.76 N.
task: spray_cleanser
description: Pick the spray bottle, aim it at the board and press it with prioritized finger groups.
cell:
  sensor: {scene: spray_cleanser}
params:
  label: spray
  board_m: {default: [0.40, -0.02, 0.25], help: "hand position in front of the board, base frame (m)"}
root:
  sequence:
    name: spray cleanser
    memory: true
    children:
      - open_hand: {}
      - include: lib/pick.yaml
        name: pick spray
        with: {label: "${label}", primitive: tripod, grasp_point: [-0.11, 0.38],
               approach_m: [-0.106, -0.016, -0.038], approach_via_m: [-0.106, 0.044, -0.038],
               approach_orientation: [0.5, -0.5, -0.5, 0.5]}
      - include: lib/carry.yaml
        name: aim at board
        with: {position_m: "${board_m}"}
      - name: press spray
        manipulate:
          primitive: press
          via_points:
            - {t: 0.0, e: [-0.10, 0.39]}
            - {t: 2.0, e: [0.14, 0.48]}
          priorities:
            - {fingers: [thumb_bend, thumb_rotation, little, ring], weight: 0.5}
            - {fingers: [index, middle], weight: 0.5}
          force_band: [1.0, 7.0]
