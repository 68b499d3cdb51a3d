# The simulated cell: every backend from the sim plugin or the core, all in one process by default.
# Override per run: ksyn run TASK --set sensor.scene=squeeze_lemon --set hand=inspire --set hand.port=/dev/ttyUSB0
name: sim
clock: {type: sim, rate: 1.0}          # simulated time; rate > 1 runs faster than real time
zenoh:                                 # in-process by default: no sockets, no scouting
  mode: auto                           # router when listening, client when only connecting, else peer
  listen: []
  connect: []
  multicast_scouting: false
  gossip_scouting: false
  query_timeout_s: 10.0                # how long a detect or plan query may take
  connect_timeout_s: 10.0              # with --connect: how long to wait for the listener
sensor:
  plugin: sim
  params: {scene: mount_bulb}          # a scene of plugins/ksyn_sim/scenes/
  rate_hz: 1                           # frames published per second (wall time); each is ~0.2 MB in the log
perception:
  plugin: ksyn
synergy:
  plugin: kernelized
hand:
  plugin: sim
  params: {spec: inspire}              # any hand a plugin publishes (ksyn plugins lists them)
  rate_hz: 100                         # hand/state publish rate, >= 50
arm:
  plugin: sim
  rate_hz: 50
# P_o^b = T_m^b T_c^m P_o^c (Eq. 6). The marker lies on the table centre; the camera is the sim
# scenes' default: 0.55 m above and behind the marker, looking down at 45 degrees.
transforms:
  cam2marker: {xyz: [0.55, 0.0, 0.55], rpy: [-2.35619449, 0.0, 1.57079633]}
  marker2base: {xyz: [0.45, 0.0, 0.0], rpy: [0.0, 0.0, 0.0]}
recording:
  cloud_voxel_m: 0.005                 # the 3D view of each cloud (/sim/cloud): one point per 5 mm voxel
  hand_tf_hz: 20                       # hand links and tool pose on /tf at most this often (0: every state)
