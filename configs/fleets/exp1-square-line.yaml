# The paper's Experiment 1 as a fleet: four TurtleBot3 Waffle Pi on a line 3 m long, headings along it,
# forming the square of Table 3. Same start, L and limits as configs/scenarios/exp1-square-line.yaml.
name: square
scenario: exp1-square-line
description: "Experiment 1: square from a line, four Waffle Pi, L = 0.05 m, |v| <= 0.2 m/s, |w| <= 0.9 rad/s"
formation: ../formations/square.yaml
frame: fleet
control: {L: 0.05, v_max: 0.2, w_max: 0.9}
robots:
  - {name: tb3_0, model: waffle_pi, start: [0.0, 0.0, 0.0], cmd_vel: TwistStamped}
  - {name: tb3_1, model: waffle_pi, start: [1.0, 0.0, 0.0], cmd_vel: TwistStamped}
  - {name: tb3_2, model: waffle_pi, start: [2.0, 0.0, 0.0], cmd_vel: TwistStamped}
  - {name: tb3_3, model: waffle_pi, start: [3.0, 0.0, 0.0], cmd_vel: TwistStamped}
rates: {agent_hz: 20, bridge_hz: 20, odom_hz: 20, status_hz: 2}
timeouts: {neighbour_s: 0.5, pose_s: 0.5, command_s: 0.5, odom_s: 0.5}
zenoh:
  router: [tcp/127.0.0.1:7447]
  mode: client
network:
  emulated: true
  seed: 1
  default: {loss: 0.0, latency_s: 0.0, jitter_s: 0.0, duplicate: 0.0, reorder: 0.0}
run: {timeout_s: 60, hold_s: 2.0}
