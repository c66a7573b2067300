name: disk10-random-tuned
description: "disk10-random's ten Burgers and start, to the same disk tuned for Burger bodies (configs/formations/disk-10-burger-tuned.yaml: every triangle of the near edges, 45 edges, 120 triplets, gains x0.5; 97.3% of 2000 random starts formed within 150 s, against 58.8% for the disk's Delaunay edges)."
formation: ../formations/disk-10-burger-tuned.yaml
method: proposed
robot: {model: unicycle, L: 0.05, v_max: 0.22, w_max: 2.84, turtlebot3: burger}
start:
  random: {seed: 0, low: [-1.5, -1.5], high: [1.5, 1.5], min_separation: 0.45}
duration: 90.0
dt: 0.01
