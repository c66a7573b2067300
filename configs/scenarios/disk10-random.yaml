name: disk10-random
description: "Ten TurtleBot3 Burgers from a random start to a sunflower disk (the large experiments' disk-10: targets about 0.5 m apart, Delaunay edges); the runtime's ten-robot case of docs/safety.md. Seed 0, the first of seeds 0-5 that triform sim forms (0, 3 and 4 do)."
formation: {name: disk-10, agents: 10, targets: [[0.1237, 0.2105], [-0.2776, -0.1453], [0.4974, -0.1157], [-0.2399, 0.4888], [-0.0744, -0.6011], [0.6077, 0.4264], [-0.703, 0.0968], [0.5832, -0.5941], [0.0656, 0.8786], [-0.5827, -0.645]]}
method: proposed
robot: {model: unicycle, L: 0.05, v_max: 0.22, w_max: 2.84, turtlebot3: burger}
start:
  random: {seed: 0, low: [-1.5, -1.5], high: [1.5, 1.5], min_separation: 0.45}
duration: 90.0
dt: 0.01
