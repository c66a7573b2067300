# two-triangles, tuned for its basin: triform formation tune configs/formations/two-triangles.yaml --out configs/formations/two-triangles-waffle_pi-tuned.yaml --robot unicycle --v-max 0.22 --w-max 2.84 --turtlebot3 waffle_pi --time-bound 60
# success = formed within 60 s from random starts (unicycle, waffle_pi footprint 0.255 m + L 0.05 m each); measured on fresh starts:
#   before: triplets given, edges given, gains x1: 5 edges, 2 triplets, success 96.1% [95.2, 96.9] of 2000, median 5.3 s
#   after: triplets given, edges all, gains x2: 6 edges, 2 triplets, success 100.0% [99.8, 100.0] of 2000, median 5.2 s
name: two-triangles-waffle_pi-tuned
agents: 4
delta: 0.2
edges:
- pair: [0, 1]
  k: 0.8519510558697043
  distance: 1.0000776747
  alpha: 1.4000000000000001
- pair: [0, 2]
  k: 0.851951055810348
  distance: 1.0000776746741549
  alpha: 1.4000000000000001
- pair: [0, 3]
  k: 4.246151319283136
  distance: 1.732197649305471
  alpha: 1.4000000000000001
- pair: [1, 2]
  k: 0.851902107721787
  distance: 1.0000563610970377
  alpha: 1.4000000000000001
- pair: [1, 3]
  k: 0.851951055810348
  distance: 1.0000776746741549
  alpha: 1.4000000000000001
- pair: [2, 3]
  k: 0.8519510558697043
  distance: 1.0000776747
  alpha: 1.4000000000000001
triplets:
- nodes: [0, 1, 2]
  area: 0.43307381946631796
  gain: 20.0
- nodes: [1, 3, 2]
  area: 0.43307381946631796
  gain: 20.0
targets:
- [-0.7500689127, -0.4330401832]
- [0.250008762, -0.4330401832]
- [-0.250008762, 0.4330401832]
- [0.7500689127, 0.4330401832]
