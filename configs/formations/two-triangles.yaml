# Two equilateral triangles (Figure 9, Experiment 2): k = 0.852 on every edge, Z*(0,1,2) = Z*(1,3,2) = 0.433.
name: two-triangles
agents: 4
delta: 0.2
alpha: 0.7
area_gain: 10.0
edges:
  - {pair: [0, 1], k: 0.852}
  - {pair: [0, 2], k: 0.852}
  - {pair: [1, 2], k: 0.852}
  - {pair: [1, 3], k: 0.852}
  - {pair: [2, 3], k: 0.852}
triplets:
  - {nodes: [0, 1, 2], area: 0.433}
  - {nodes: [1, 3, 2], area: 0.433}
