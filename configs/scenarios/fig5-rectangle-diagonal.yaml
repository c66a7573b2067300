name: fig5-rectangle-diagonal
description: "Figure 5: rectangle from a diagonal line, holonomic. Paper: conventional stuck on the line; proposed forms it."
formation: ../formations/rectangle.yaml
method: proposed
robot: {model: holonomic}
start:
  line: {from: [0.0, 0.0], to: [2.0, 2.0]}
duration: 30.0
dt: 0.01
expect: {proposed: formed, conventional: not_formed}
