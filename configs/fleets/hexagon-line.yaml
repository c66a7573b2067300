# The hexagon of Table 1 from a line (Figure 6's start), as six TurtleBot3 Burgers: the unicycle version of
# configs/scenarios/fig6-hexagon-line.yaml with the paper's real-robot settings. Two robots take Humble's
# Twist to show a mixed fleet.
name: hexagon
scenario: fig6-hexagon-line
description: "hexagon from a line, six Burgers, L = 0.05 m, |v| <= 0.2 m/s, |w| <= 0.9 rad/s"
formation: ../formations/hexagon.yaml
control: {L: 0.05, v_max: 0.2, w_max: 0.9}
robots:
  - {name: tb3_0, model: burger, start: [0.0, 0.0, 0.0], cmd_vel: TwistStamped}
  - {name: tb3_1, model: burger, start: [0.5, 0.0, 0.0], cmd_vel: TwistStamped}
  - {name: tb3_2, model: burger, start: [1.0, 0.0, 0.0], cmd_vel: Twist}
  - {name: tb3_3, model: burger, start: [1.5, 0.0, 0.0], cmd_vel: TwistStamped}
  - {name: tb3_4, model: burger, start: [2.0, 0.0, 0.0], cmd_vel: Twist}
  - {name: tb3_5, model: burger, start: [2.5, 0.0, 0.0], cmd_vel: TwistStamped}
zenoh:
  router: [tcp/127.0.0.1:7447]
network:
  emulated: true
  seed: 2
run: {timeout_s: 60, hold_s: 2.0}
