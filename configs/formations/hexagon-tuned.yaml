# hexagon, tuned for its basin: triform formation tune configs/formations/hexagon.yaml --out configs/formations/hexagon-tuned.yaml --workers 1
# success = formed within 30 s from random starts (holonomic); measured on fresh starts:
#   before: triplets given, edges given, gains x1: 9 edges, 4 triplets, success 84.6% [83.0, 86.1] of 2000, median 2.3 s
#   after: triplets delaunay, edges sides, gains x4: 9 edges, 4 triplets, success 99.9% [99.6, 100.0] of 2000, median 0.8 s
name: hexagon-tuned
agents: 6
delta: 0.2
edges:
- pair: [0, 1]
  k: 0.11230700700245758
  distance: 0.44719978832077756
  alpha: 2.8
- pair: [0, 4]
  k: 0.4856518913519127
  distance: 0.8061150317803417
  alpha: 2.8
- pair: [0, 5]
  k: 0.1493076811933374
  distance: 0.49993236354142806
  alpha: 2.8
- pair: [1, 2]
  k: 0.11230700700245852
  distance: 0.44719978832077895
  alpha: 2.8
- pair: [1, 4]
  k: 0.6441670180472316
  distance: 0.8999438606020057
  alpha: 2.8
- pair: [2, 3]
  k: 0.14930768119345664
  distance: 0.4999323635415872
  alpha: 2.8
- pair: [2, 4]
  k: 0.4856518913524433
  distance: 0.8061150317806901
  alpha: 2.8
- pair: [3, 4]
  k: 0.11230443116647702
  distance: 0.44719585704237047
  alpha: 2.8
- pair: [4, 5]
  k: 0.11230443116640176
  distance: 0.4471958570422556
  alpha: 2.8
triplets:
- nodes: [3, 4, 2]
  area: 0.099990014372874
  gain: 40.0
- nodes: [4, 1, 2]
  area: 0.1799708720593321
  gain: 40.0
- nodes: [0, 4, 5]
  area: 0.09999001437283958
  gain: 40.0
- nodes: [0, 1, 4]
  area: 0.17997087205926132
  gain: 40.0
targets:
- [-0.24582873641536482, -0.4025075747471515]
- [0.2013710452397335, -0.40243036217924544]
- [0.469530995146452, -0.04455064503928835]
- [0.24585039238259268, 0.40255041295931926]
- [-0.2013454318750314, 0.4023791750999268]
- [-0.4695782644783821, 0.04455899390643914]
