# The paper's hexagon (Table 1), literal k and Z* values; numbering anticlockwise.
name: hexagon
agents: 6
delta: 0.2
alpha: 0.7
area_gain: 10.0
edges:
  - {pair: [0, 1], k: 0.1123}
  - {pair: [1, 2], k: 0.1123}
  - {pair: [3, 4], k: 0.1123}
  - {pair: [4, 5], k: 0.1123}
  - {pair: [1, 3], k: 0.4858}
  - {pair: [1, 5], k: 0.4858}
  - {pair: [0, 5], k: 0.1493}
  - {pair: [2, 3], k: 0.1493}
  - {pair: [3, 5], k: 0.4764}
triplets:
  - {nodes: [0, 1, 5], area: 0.1}
  - {nodes: [1, 2, 3], area: 0.1}
  - {nodes: [1, 3, 5], area: 0.28}
  - {nodes: [3, 4, 5], area: 0.08}
