name: fig7-hexagon-from-rectangle
description: "Figure 7: hexagon starting at the rectangle's positions (agents already in order), holonomic. Paper: conventional fails even in the right order; proposed forms it."
formation: ../formations/hexagon.yaml
method: proposed
robot: {model: holonomic}
start:
  positions: [[0.8, 0.4], [0.4, 0.4], [0.0, 0.4], [0.0, 0.0], [0.4, 0.0], [0.8, 0.0]]
duration: 30.0
dt: 0.01
expect: {proposed: formed, conventional: [not_formed, folded]}
