# rectangle, tuned for its basin: triform formation tune configs/formations/rectangle.yaml --out configs/formations/rectangle-burger-tuned.yaml --robot unicycle --v-max 0.22 --w-max 2.84 --turtlebot3 burger --time-bound 60
# success = formed within 60 s from random starts (unicycle, burger footprint 0.135 m + L 0.05 m each); measured on fresh starts:
#   before: triplets given, edges given, gains x1: 9 edges, 4 triplets, success 29.6% [27.7, 31.7] of 2000, median 12.8 s
#   after: triplets all, edges all, gains x4: 15 edges, 20 triplets, success 81.2% [79.5, 82.9] of 2000, median 22.6 s
name: rectangle-burger-tuned
agents: 6
delta: 0.2
edges:
- pair: [0, 1]
  k: 0.08322264900347151
  distance: 0.39995762599999996
  alpha: 2.7999999999999994
- pair: [0, 2]
  k: 0.4762728187812537
  distance: 0.7999154218122225
  alpha: 2.7999999999999994
- pair: [0, 3]
  k: 0.63370632584864
  distance: 0.8943020694125672
  alpha: 2.7999999999999994
- pair: [0, 4]
  k: 0.20270000053435716
  distance: 0.5655908548463328
  alpha: 2.7999999999999994
- pair: [0, 5]
  k: 0.08320274702477179
  distance: 0.3999231264554413
  alpha: 2.7999999999999994
- pair: [1, 2]
  k: 0.0832227469759459
  distance: 0.3999577958244452
  alpha: 2.7999999999999994
- pair: [1, 3]
  k: 0.20270000053435716
  distance: 0.5655908548463328
  alpha: 2.7999999999999994
- pair: [1, 4]
  k: 0.0832052978613826
  distance: 0.3999275484473688
  alpha: 2.7999999999999994
- pair: [1, 5]
  k: 0.20272088559619278
  distance: 0.5656146011304283
  alpha: 2.7999999999999994
- pair: [2, 3]
  k: 0.08320274702477179
  distance: 0.3999231264554413
  alpha: 2.7999999999999994
- pair: [2, 4]
  k: 0.20272088559619278
  distance: 0.5656146011304283
  alpha: 2.7999999999999994
- pair: [2, 5]
  k: 0.6337619658864936
  distance: 0.8943322575521033
  alpha: 2.7999999999999994
- pair: [3, 4]
  k: 0.08322264900347151
  distance: 0.39995762599999996
  alpha: 2.7999999999999994
- pair: [3, 5]
  k: 0.4762728187812537
  distance: 0.7999154218122225
  alpha: 2.7999999999999994
- pair: [4, 5]
  k: 0.0832227469759459
  distance: 0.3999577958244452
  alpha: 2.7999999999999994
triplets:
- nodes: [0, 1, 2]
  area: 8.843063110867844e-07
  gain: 40.0
- nodes: [0, 1, 3]
  area: 0.07997703633504052
  gain: 40.0
- nodes: [0, 1, 4]
  area: 0.07997703633504052
  gain: 40.0
- nodes: [0, 1, 5]
  area: 0.07997615202872943
  gain: 40.0
- nodes: [0, 2, 3]
  area: 0.15995233805313186
  gain: 40.0
- nodes: [0, 2, 4]
  area: 0.15995322235944293
  gain: 40.0
- nodes: [0, 2, 5]
  area: 0.15995233805313186
  gain: 40.0
- nodes: [0, 3, 4]
  area: 0.07997703633504052
  gain: 40.0
- nodes: [0, 3, 5]
  area: 0.1599523380531319
  gain: 40.0
- nodes: [0, 4, 5]
  area: 0.07997618602440243
  gain: 40.0
- nodes: [1, 2, 3]
  area: 0.07997618602440243
  gain: 40.0
- nodes: [1, 2, 4]
  area: 0.07997707033071351
  gain: 40.0
- nodes: [1, 2, 5]
  area: 0.07997707033071351
  gain: 40.0
- nodes: [1, 3, 4]
  area: 0.07997703633504052
  gain: 40.0
- nodes: [1, 3, 5]
  area: 0.15995322235944295
  gain: 40.0
- nodes: [1, 4, 5]
  area: 0.07997707033071351
  gain: 40.0
- nodes: [2, 3, 4]
  area: 0.07997615202872943
  gain: 40.0
- nodes: [2, 3, 5]
  area: 0.15995233805313186
  gain: 40.0
- nodes: [2, 4, 5]
  area: 0.07997707033071352
  gain: 40.0
- nodes: [3, 4, 5]
  area: 8.843063110867844e-07
  gain: 40.0
targets:
- [-0.3999481678, -0.199963774]
- [9.4582e-06, -0.199963774]
- [0.399967254, -0.199959352]
- [0.3999481678, 0.199963774]
- [-9.4582e-06, 0.199963774]
- [-0.399967254, 0.199959352]
