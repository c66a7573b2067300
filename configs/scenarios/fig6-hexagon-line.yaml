name: fig6-hexagon-line
description: "Figure 6: hexagon from a line, holonomic. Paper: conventional stuck; proposed forms it."
formation: ../formations/hexagon.yaml
method: proposed
robot: {model: holonomic}
start:
  line: {from: [0.0, 0.0], to: [2.5, 0.0]}
duration: 30.0
dt: 0.01
expect: {proposed: formed, conventional: not_formed}
