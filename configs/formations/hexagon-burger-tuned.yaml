# hexagon, tuned for its basin: triform formation tune configs/formations/hexagon.yaml --out configs/formations/hexagon-burger-tuned.yaml --robot unicycle --v-max 0.22 --w-max 2.84 --turtlebot3 burger --time-bound 60
# success = formed within 60 s from random starts (unicycle, burger footprint 0.135 m + L 0.05 m each); measured on fresh starts:
#   before: triplets given, edges given, gains x1: 9 edges, 4 triplets, success 84.2% [82.5, 85.7] of 2000, median 7.2 s
#   after: triplets all, edges near, gains x2: 15 edges, 20 triplets, success 100.0% [99.7, 100.0] of 2000, median 6.9 s
name: hexagon-burger-tuned
agents: 6
delta: 0.2
edges:
- pair: [0, 1]
  k: 0.11230700705436564
  distance: 0.44719978839999996
  alpha: 1.3999999999999997
- pair: [0, 2]
  k: 0.47628035783158823
  distance: 0.7999204392346283
  alpha: 1.3999999999999997
- pair: [0, 3]
  k: 0.7289081669761044
  distance: 0.9433274772855035
  alpha: 1.3999999999999997
- pair: [0, 4]
  k: 0.4856518914244685
  distance: 0.8061150318279764
  alpha: 1.3999999999999997
- pair: [0, 5]
  k: 0.14930768116647822
  distance: 0.49993236350559
  alpha: 1.3999999999999997
- pair: [1, 2]
  k: 0.11230700698968621
  distance: 0.4471997883012858
  alpha: 1.3999999999999997
- pair: [1, 3]
  k: 0.4857945719819646
  distance: 0.8062086955450343
  alpha: 1.3999999999999997
- pair: [1, 4]
  k: 0.6441670181170056
  distance: 0.8999438606394126
  alpha: 1.3999999999999997
- pair: [1, 5]
  k: 0.4857945718952014
  distance: 0.8062086954880838
  alpha: 1.3999999999999997
- pair: [2, 3]
  k: 0.14930768122189847
  distance: 0.499932363579537
  alpha: 1.3999999999999997
- pair: [2, 4]
  k: 0.4856518912856476
  distance: 0.8061150317368371
  alpha: 1.3999999999999997
- pair: [2, 5]
  k: 0.7289081667300712
  distance: 0.9433274771651056
  alpha: 1.3999999999999997
- pair: [3, 4]
  k: 0.11230443112876022
  distance: 0.4471958569848062
  alpha: 1.3999999999999997
- pair: [3, 5]
  k: 0.4763961758201828
  distance: 0.7999975119816903
  alpha: 1.3999999999999997
- pair: [4, 5]
  k: 0.11230443120195102
  distance: 0.44719585709651166
  alpha: 1.3999999999999997
triplets:
- nodes: [0, 1, 2]
  area: 0.08001151304206501
  gain: 20.0
- nodes: [0, 1, 3]
  area: 0.17999189630444776
  gain: 20.0
- nodes: [0, 1, 4]
  area: 0.1799708721007957
  gain: 20.0
- nodes: [0, 1, 5]
  area: 0.09997267409703045
  gain: 20.0
- nodes: [0, 2, 3]
  area: 0.19995305733703095
  gain: 20.0
- nodes: [0, 2, 4]
  area: 0.279930231102528
  gain: 20.0
- nodes: [0, 2, 5]
  area: 0.19995305730745808
  gain: 20.0
- nodes: [0, 3, 4]
  area: 0.17996718813891352
  gain: 20.0
- nodes: [0, 3, 5]
  area: 0.19997232288770256
  gain: 20.0
- nodes: [0, 4, 5]
  area: 0.09999001437103278
  gain: 20.0
- nodes: [1, 2, 3]
  area: 0.09997267407464822
  gain: 20.0
- nodes: [1, 2, 4]
  area: 0.1799708720437973
  gain: 20.0
- nodes: [1, 2, 5]
  area: 0.17999189625249262
  gain: 20.0
- nodes: [1, 3, 4]
  area: 0.17998821234256554
  gain: 20.0
- nodes: [1, 3, 5]
  area: 0.2799915450951198
  gain: 20.0
- nodes: [1, 4, 5]
  area: 0.17998821237479806
  gain: 20.0
- nodes: [2, 3, 4]
  area: 0.09999001437341647
  gain: 20.0
- nodes: [2, 3, 5]
  area: 0.19997232291727549
  gain: 20.0
- nodes: [2, 4, 5]
  area: 0.17996718816610274
  gain: 20.0
- nodes: [3, 4, 5]
  area: 0.07998487962224372
  gain: 20.0
targets:
- [-0.2458982289, -0.4024651245]
- [0.2013015595, -0.4024651245]
- [0.4695232961, -0.04463171260000001]
- [0.2459198922, 0.402507959]
- [-0.2012759549, 0.402413933]
- [-0.469570564, 0.044640069599999985]
