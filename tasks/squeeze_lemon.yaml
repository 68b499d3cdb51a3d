# Squeeze a lemon into a glass of water (paper, Sec. IV, task 2): tripod grasp at e_g = (0.12, 0.32),
# carry it over the glass, then the translation primitive (index and middle fingers stretch in)
# through e_m1 0.13 -> 0.26, e_m2 0.33 -> 0.47; the grip force rises from 2.38 N to about 4.16 N.
task: squeeze_lemon
description: Pick the lemon, hold it over the glass and squeeze it with the translation primitive.
cell:
  sensor: {scene: squeeze_lemon}
params:
  label: lemon
  glass_m: {default: [0.42, -0.12, 0.22], help: "hand position over the glass, base frame (m)"}
root:
  sequence:
    name: squeeze lemon
    memory: true
    children:
      - open_hand: {}
      - include: lib/pick.yaml
        name: pick lemon
        with: {label: "${label}", primitive: tripod, grasp_point: [0.12, 0.32]}
      - include: lib/carry.yaml
        name: bring lemon over glass
        with: {position_m: "${glass_m}"}
      - name: squeeze
        manipulate:
          primitive: translation
          via_points:
            - {t: 0.0, e: [0.13, 0.33]}
            - {t: 2.0, e: [0.26, 0.47]}
          force_band: [1.0, 6.5]
