name: move-square-path
description: "The square of Experiment 1, formed from its line, then led 3 m along an L-shaped path (2 m east, 1 m north) at 0.05 m/s by a virtual leader every agent follows through a feed-forward velocity. Waffle Pi bodies, L = 0.05 m, |v| <= 0.2 m/s, |w| <= 0.9 rad/s, safety filter on."
formation: ../formations/square.yaml
method: proposed
robot: {model: unicycle, L: 0.05, v_max: 0.2, w_max: 0.9, turtlebot3: waffle_pi}
start:
  line: {from: [0.0, 0.0], to: [3.0, 0.0]}
move:
  path: [[0.0, 0.0], [2.0, 0.0], [2.0, 1.0]]
  speed_mps: 0.05
  start_s: 30.0
duration: 100.0
dt: 0.01
