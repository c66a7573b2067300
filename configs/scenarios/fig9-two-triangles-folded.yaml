name: fig9-two-triangles-folded
description: "Figure 9: two equilateral triangles from a folded (ambiguous) start, unicycle. Paper: conventional meets the edge lengths in the wrong (flipped) shape; proposed forms it."
formation: ../formations/two-triangles.yaml
method: proposed
robot: {model: unicycle, L: 0.05}
start:
  positions: [[0.0, 0.0], [1.0, 0.0], [0.5, 0.9], [0.45, 0.35]]
  headings: [0.0, 1.57, 3.14, -1.57]
duration: 30.0
dt: 0.01
expect: {proposed: formed, conventional: [folded, reflected]}
