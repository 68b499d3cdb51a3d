# The physics cell: hand, arm and camera over one MuJoCo world (plugin mujoco), perception and synergies
# from the core, all in one process by default. The tasks are the sim cell's.
# Override per run: ksyn run TASK --cell tasks/cells/mujoco.yaml --set world.objects.bulb.mass_kg=5
name: mujoco
clock: {type: sim, rate: 1.0}          # simulated time; rate > 1 runs faster than real time
zenoh:                                 # in-process by default: no sockets, no scouting
  mode: auto                           # router when listening, client when only connecting, else peer
  listen: []
  connect: []
  multicast_scouting: false
  gossip_scouting: false
  query_timeout_s: 10.0                # how long a detect or plan query may take
  connect_timeout_s: 10.0              # with --connect: how long to wait for the listener
world:                                 # the MuJoCo world (plugins/ksyn_mujoco/world.py)
  scene: mount_bulb                    # a scene of plugins/ksyn_sim/scenes/ (a task's sensor scene wins)
  timestep_s: 0.002                    # physics step, s
  # Where the hand's grasp centre is in the tool frame (m). z: the tasks' tool frame is 8 cm above the
  # object they grasp (lib/pick.yaml approach_m), plus 0.7 cm; x: 1.5 cm. Together: a calibration of
  # perception's bias in this camera pose: a detection's centroid is the centroid of the surface the
  # camera sees, about r/2 towards the camera (+x, up) from a round object's centre (bulb r = 3 cm).
  # The tripod grasp of the bulb holds within about 1 cm of its centre (tests/test_mujoco.py).
  grasp_centre_in_tool_m: [-0.015, 0.0, -0.087]
  log_hz: 20                           # object poses and finger forces on ksyn/<cell>/world/objects
  objects:                             # per label: mass_kg, friction (default: the catalogue's, 0.8)
    bulb: {mass_kg: 0.03, friction: 0.8}
sensor:
  plugin: mujoco
  params: {scene: mount_bulb}
  rate_hz: 1                           # frames published per second (wall time); each is 4.6 MB in the log
perception:
  plugin: ksyn
synergy:
  plugin: kernelized
hand:
  plugin: mujoco
  rate_hz: 100                         # hand/state publish rate, >= 50
  # The tree's heartbeats share one process (and a busy machine's CPU) with the physics thread: a
  # watchdog of 0.5 s wall time still holds a silent commander's hand, without tripping on a stall.
  params: {watchdog_s: 0.5}
arm:
  plugin: mujoco
  params: {approach: from_above}     # over the goal, then down: the fingers come down around the object
  rate_hz: 50
# P_o^b = T_m^b T_c^m P_o^c (Eq. 6). The marker lies on the table centre; the camera is the sim
# scenes' default: 0.55 m above and behind the marker, looking down at 45 degrees.
transforms:
  cam2marker: {xyz: [0.55, 0.0, 0.55], rpy: [-2.35619449, 0.0, 1.57079633]}
  marker2base: {xyz: [0.45, 0.0, 0.0], rpy: [0.0, 0.0, 0.0]}
recording:
  cloud_view_hz: 1.0                   # clouds shown as foxglove.PointCloud (/mujoco/cloud) at most this often
  cloud_voxel_m: 0.005                 # one point per 5 mm voxel in that view
  hand_tf_hz: 20                       # hand links and tool pose on /tf at most this often (0: every state)
