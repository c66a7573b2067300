# The paper's rectangle (Table 2), literal k and Z* values; numbering anticlockwise.
name: rectangle
agents: 6
delta: 0.2
alpha: 0.7
area_gain: 10.0
edges:
  - {pair: [0, 1], k: 0.08322}
  - {pair: [1, 2], k: 0.08322}
  - {pair: [3, 4], k: 0.08322}
  - {pair: [4, 5], k: 0.08322}
  - {pair: [0, 5], k: 0.0832}
  - {pair: [1, 4], k: 0.0832}
  - {pair: [2, 3], k: 0.0832}
  - {pair: [0, 4], k: 0.2027}
  - {pair: [1, 3], k: 0.2027}
triplets:
  - {nodes: [0, 1, 4], area: 0.08}
  - {nodes: [0, 4, 5], area: 0.08}
  - {nodes: [1, 2, 3], area: 0.08}
  - {nodes: [1, 3, 4], area: 0.08}
