# Rendered by `triform deploy render`; edit the inventory, not this file.
name: square
frame: fleet
scenario: exp1-square-line
formation:
  name: square
  agents: 4
  delta: 0.2
  edges:
  - pair:
    - 0
    - 1
    k: 0.8517
    distance: 0.9999683471060875
    alpha: 0.7
  - pair:
    - 1
    - 2
    k: 0.8517
    distance: 0.9999683471060875
    alpha: 0.7
  - pair:
    - 2
    - 3
    k: 0.8517
    distance: 0.9999683471060875
    alpha: 0.7
  - pair:
    - 0
    - 3
    k: 0.8517
    distance: 0.9999683471060875
    alpha: 0.7
  - pair:
    - 0
    - 2
    k: 2.2881
    distance: 1.4141945721828595
    alpha: 0.7
  triplets:
  - nodes:
    - 0
    - 1
    - 2
    area: 0.5
    gain: 10.0
  - nodes:
    - 0
    - 2
    - 3
    area: 0.5
    gain: 10.0
  targets:
  - - -0.4999971226
    - -0.4999894489
  - - 0.4999817754
    - -0.4999894489
  - - 0.4999971226
    - 0.4999894489
  - - -0.4999817754
    - 0.4999894489
shapes: []
robots:
- name: tb3_0
  model: waffle_pi
  start:
  - 0.0
  - 0.0
  - 0.0
  cmd_vel: Twist
  backend: ros2dds
  ros_domain_id: 30
  options: {}
  pose: null
  rmw_zenoh:
    attachment: auto
    type_hash: rihs01
  drift: null
- name: tb3_1
  model: waffle_pi
  start:
  - 1.0
  - 0.0
  - 0.0
  cmd_vel: TwistStamped
  backend: rmw_zenoh
  ros_domain_id: 31
  options: {}
  pose: null
  rmw_zenoh:
    attachment: auto
    type_hash: rihs01
  drift: null
- name: tb3_2
  model: waffle_pi
  start:
  - 2.0
  - 0.0
  - 0.0
  cmd_vel: TwistStamped
  backend: dds
  ros_domain_id: 32
  options: {}
  pose: null
  rmw_zenoh:
    attachment: auto
    type_hash: rihs01
  drift: null
- name: tb3_3
  model: waffle_pi
  start:
  - 3.0
  - 0.0
  - 0.0
  cmd_vel: Twist
  backend: dds
  ros_domain_id: 33
  options: {}
  pose: null
  rmw_zenoh:
    attachment: auto
    type_hash: rihs01
  drift: null
control:
  L: 0.05
  v_max: 0.2
  w_max: 0.9
rates:
  agent_mode: arrival
  agent_hz: 20.0
  bridge_hz: 20.0
  odom_hz: 20.0
  status_hz: 2.0
timeouts:
  neighbour_s: 0.5
  pose_s: 0.5
  command_s: 0.5
  odom_s: 0.5
  loop_s: 0.1
  clock_offset_s: null
ops:
  stop_channel: true
zenoh:
  router:
  - tcp/127.0.0.1:7447
  mode: client
network:
  emulated: false
  proximity: auto
  cell_m: null
  seed: 1
  default:
    loss: 0.0
    latency_s: 0.0
    jitter_s: 0.0
    duplicate: 0.0
    reorder: 0.0
  links: []
run:
  timeout_s: 60.0
  hold_s: 2.0
  shape_tolerance: null
safety:
  enabled: true
  margin_m: 0.02
  gamma: auto
  share: 0.5
  sensing_range_m: 2.0
  escape: true
  escape_angle_deg: auto
  escape_s: auto
  stall_ratio: 0.1
  stall_speed_mps: 0.02
  stall_hold_s: 0.2
  release_ratio: 0.9
  latency_s: 0.05
pose:
  source: odometry
  topic: null
  frame: null
  timeout_s: 1.0
drift:
  wheel_scale: 1.0
  heading_bias_rad_s: 0.0
  map_noise_m: 0.005
description: 'Experiment 1: square from a line, four Waffle Pi, L = 0.05 m, |v| <=
  0.2 m/s, |w| <= 0.9 rad/s'
