# Spray cleanser on a board (paper, Sec. IV, task 3): tripod grasp at e_g = (-0.11, 0.38); thumb,
# little and ring fingers hold the bottle while index and middle press the trigger, the two parts
# regulated independently with priority 0.5 each (Eq. 3), through e_m1 -0.1 -> 0.14,
# e_m2 0.39 -> 0.48; the grip force rises from 2.38 N to about 4.76 N.
# The hand takes the 23.5 cm bottle from the side, as a person does, not from above (from above the
# thumb only reaches the top of the head and the grasp cannot hold 0.45 kg): the tool is turned so the
# fingers point along the base's +x and close horizontally around the body's far side, index lowest,
# the thumb below them on the near side (approach_orientation: tool x = base +y, y = -z, z = -x). The
# hand goes down beside the bottle, 6 cm to its +y (approach_via_m), then straight in to the grasp
# (approach_m): so the fingers never come down on the bottle. Both offsets are from the detected
# centroid, which lies about 2 cm towards the camera from the axis; on the physics cell they put the
# bottle's axis 8.5 cm out from the tool along the fingers and 2 cm along the tool's x, the tool 10 cm
# above the table. The index and middle then meet the bottle where its trigger is (ksyn_mujoco.spray).
# That placement was found by search on the physics cell (the hand turned about the bottle, thumb up or
# down, 0.5-2 cm steps). It is narrow: 3 mm shallower, 6 mm deeper, 5 mm along x or 1 cm up or down,
# the bottle slips out at the lift or the carry (3 mm deeper: half the runs). It held 10 of 10 runs
# (slip in the hand 0.8-0.9 cm: the bottle's base in the tool frame), earlier 6 of 7 (a lost run fails with "grip lost"). The carry goes at 0.2 m/s:
# the bottle hangs from a two-digit grip (index and thumb), and a faster carry shakes it out more often.
# Middle, ring and little let go because the bottle turns in the hand. Thumb and fingers meet it within
# 50 ms and push along the same horizontal line, but the thumb (its rotation frozen with it at 2.3 rad;
# the plan goes on to 1.9) presses at 6 cm and middle, ring and little at 12-16 cm: that couple (about
# 0.3 N m against the 0.15 N m that keeps the bottle standing) tips it 20 deg on the table, then 33 deg
# at the lift and about 48 deg in the press, away from the stopped digits. The hand turned 20-35 deg so
# the thumb meets the bottle at the fingers' height keeps it within about 10 deg with the middle on it
# (slip 0.1-0.3 cm), but then the grip at the press's start falls to 1.5-2.0 N and at its end to 3.1-3.3 N.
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
        with: {position_m: "${board_m}", speed_mps: 0.2}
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
