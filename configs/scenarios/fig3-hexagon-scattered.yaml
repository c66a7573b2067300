name: fig3-hexagon-scattered
description: "Figures 3 and 4: hexagon from scattered starts, holonomic. Paper: conventional + relabeling forms it out of order; proposed forms it in order 0..5 anticlockwise."
formation: ../formations/hexagon.yaml
method: proposed
robot: {model: holonomic}
start:
  positions: [[-0.9, 0.6], [0.8, -0.7], [0.1, 1.0], [1.0, 0.5], [-0.6, -0.9], [-0.1, -0.1]]
duration: 30.0
dt: 0.01
expect: {proposed: formed, conventional: out_of_order}
