# hexagon, tuned for its basin: triform formation tune configs/formations/hexagon.yaml --out configs/formations/hexagon-tuned.yaml
# success = formed within 30 s from random starts (holonomic); measured on fresh starts:
#   before: triplets given, edges given, gains x1: 9 edges, 4 triplets, success 89.2% [87.8, 90.5] of 2000, median 2.7 s
#   after: triplets delaunay, edges sides, gains x2: 9 edges, 4 triplets, success 100.0% [99.8, 100.0] of 2000, median 2.2 s
name: hexagon-tuned
agents: 6
delta: 0.2
edges:
- pair: [0, 1]
  k: 0.11230700705436564
  distance: 0.44719978839999996
  alpha: 1.4
- pair: [0, 4]
  k: 0.4856518914244685
  distance: 0.8061150318279764
  alpha: 1.4
- pair: [0, 5]
  k: 0.14930768116647822
  distance: 0.49993236350559
  alpha: 1.4
- pair: [1, 2]
  k: 0.11230700698968621
  distance: 0.4471997883012858
  alpha: 1.4
- pair: [1, 4]
  k: 0.6441670181170056
  distance: 0.8999438606394126
  alpha: 1.4
- pair: [2, 3]
  k: 0.14930768122189847
  distance: 0.499932363579537
  alpha: 1.4
- pair: [2, 4]
  k: 0.4856518912856476
  distance: 0.8061150317368371
  alpha: 1.4
- pair: [3, 4]
  k: 0.11230443112876022
  distance: 0.4471958569848062
  alpha: 1.4
- pair: [4, 5]
  k: 0.11230443120195102
  distance: 0.44719585709651166
  alpha: 1.4
triplets:
- nodes: [3, 4, 2]
  area: 0.09999001437341645
  gain: 20.0
- nodes: [0, 4, 5]
  area: 0.09999001437103278
  gain: 20.0
- nodes: [4, 1, 2]
  area: 0.17997087204379733
  gain: 20.0
- nodes: [1, 4, 0]
  area: 0.1799708721007957
  gain: 20.0
targets:
- [-0.2458982289, -0.4024651245]
- [0.2013015595, -0.4024651245]
- [0.4695232961, -0.04463171260000001]
- [0.2459198922, 0.402507959]
- [-0.2012759549, 0.402413933]
- [-0.469570564, 0.044640069599999985]
