name: fig7-rectangle-to-hexagon-live
description: "Figure 7 as a live transition: six robots hold the rectangle (Table 2) at the figure's start positions, then the operator reshapes them to the hexagon (Table 1) while they run (triform fleet shape; version 1). Holonomic here; fleet up runs its unicycle version (Burgers, L = 0.05 m, 0.2 m/s, 0.9 rad/s)."
formation: ../formations/rectangle.yaml
method: proposed
robot: {model: holonomic}
start:
  positions: [[0.8, 0.4], [0.4, 0.4], [0.0, 0.4], [0.0, 0.0], [0.4, 0.0], [0.8, 0.0]]
reshape:
  at_s: 5.0
  formation: ../formations/hexagon.yaml
duration: 40.0
dt: 0.01
