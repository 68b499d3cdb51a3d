# Squeeze a lemon into a glass of water (paper, Sec. IV, task 2): tripod grasp at e_g = (0.12, 0.32),
# carry it over the glass, then the translation primitive (index and middle fingers stretch in)
# through e_m1 0.13 -> 0.26, e_m2 0.33 -> 0.47; the grip force rises from 2.38 N to about 4.16 N.
# The lemon lies low (5.2 cm high). Held upright over it, the INSPIRE's preshaped fingers reach 5 cm
# below the grasp centre and its thumb stays 3.5 cm above it: the fingertips hit the table before the
# hand closes, and the thumb meets the lemon's top. So the hand approaches tilted, 35 degrees about the tool
# x axis (thumb side down) and 30 about y (fingers forward): the fingertips hang 2 cm below the grasp
# centre, clear of the table, and the thumb closes at the lemon's equator, opposite the index. The
# approach offset puts the tilted grasp centre (8.7 cm along the tool's -z, 1.5 cm back) where the
# upright hand's was, then 0.5 cm lower and 1.5 cm along the tool's -x (towards the robot and down,
# where the closing fingers go), then 7 mm along the lemon's long axis (the scene's lemon lies at yaw
# 0.6 rad: base (0.825, 0.565, 0)). That centres the tripod on the lemon: index and middle straddle the
# thumb symmetrically along the long axis (about +10 and -10 mm from the equator's plane, thumb at
# +2 mm), so their pushes along that axis cancel; without the shift the middle sat 2 cm out on the
# lemon's curved end and pushed the lemon out along the axis, off itself. On the physics cell each of
# +-3 to 4 mm across and along the lemon and in z still lifts, carries and squeezes with the middle
# pressing. The glass is 12 cm high: the lemon is carried with its bottom 3 cm over the rim.
task: squeeze_lemon
description: Pick the lemon, hold it over the glass and squeeze it with the translation primitive.
cell:
  sensor: {scene: squeeze_lemon}
params:
  label: lemon
  glass_m: {default: [0.42, -0.12, 0.27], help: "hand position over the glass, base frame (m)"}
root:
  sequence:
    name: squeeze lemon
    memory: true
    children:
      - open_hand: {}
      - include: lib/pick.yaml
        name: pick lemon
        with: {label: "${label}", primitive: tripod, grasp_point: [0.12, 0.32],
               approach_m: [-0.0448, 0.0539, 0.0497], approach_orientation: [0.9212, -0.2905, -0.2468, -0.0778]}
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
