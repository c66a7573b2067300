# The paper's square (Table 3, Experiment 1), literal k and Z* values; numbering anticlockwise.
name: square
agents: 4
delta: 0.2
alpha: 0.7
area_gain: 10.0
edges:
  - {pair: [0, 1], k: 0.8517}
  - {pair: [1, 2], k: 0.8517}
  - {pair: [2, 3], k: 0.8517}
  - {pair: [0, 3], k: 0.8517}
  - {pair: [0, 2], k: 2.2881}
triplets:
  - {nodes: [0, 1, 2], area: 0.5}
  - {nodes: [0, 2, 3], area: 0.5}
