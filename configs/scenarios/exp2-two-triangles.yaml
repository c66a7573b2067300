name: exp2-two-triangles
description: "Experiment 2: two equilateral triangles from a folded start, four TurtleBot3 with L = 0.05 m, |v| <= 0.2 m/s, |w| <= 0.9 rad/s. Paper: conventional with virtual relabeling fails; proposed forms it."
formation: ../formations/two-triangles.yaml
method: proposed
robot: {model: unicycle, L: 0.05, v_max: 0.2, w_max: 0.9}
start:
  positions: [[0.0, 0.0], [1.0, 0.0], [0.5, 0.9], [0.45, 0.35]]
  headings: [0.0, 1.57, 3.14, -1.57]
duration: 60.0
dt: 0.01
expect: {proposed: formed, conventional: [folded, reflected]}
