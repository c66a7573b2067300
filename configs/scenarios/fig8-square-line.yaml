name: fig8-square-line
description: "Figure 8: square from a line, all headings along it, unicycle (TurtleBot3 model, no saturation in simulation). Paper: conventional stuck; proposed forms it."
formation: ../formations/square.yaml
method: proposed
robot: {model: unicycle, L: 0.05}
start:
  line: {from: [0.0, 0.0], to: [3.0, 0.0]}
duration: 30.0
dt: 0.01
expect: {proposed: formed, conventional: not_formed}
