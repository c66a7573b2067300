name: exp1-square-line
description: "Experiment 1: four TurtleBot3 Waffle Pi on a line, headings along it, L = 0.05 m, |v| <= 0.2 m/s, |w| <= 0.9 rad/s. The paper runs the conventional method here without virtual relabeling; it stays on the line in simulation (real robots drift off it through odometry noise)."
formation: ../formations/square.yaml
method: proposed
robot: {model: unicycle, L: 0.05, v_max: 0.2, w_max: 0.9}
start:
  line: {from: [0.0, 0.0], to: [3.0, 0.0]}
duration: 60.0
dt: 0.01
baseline: {relabel: false}
expect: {proposed: formed, conventional: not_formed}
