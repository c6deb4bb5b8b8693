planes:
- 0.5
- 0.556075
- 0.62214
- 0.700718
- 0.79518
- 0.910116
- 1.051898
- 1.229589
- 1.456425
- 1.752349
- 2.148559
- 2.69607
- 3.483006
- 4.672402
- 6.59399
- 10.0
units: m
method: sqrt
source: '16 planes uniform in 1/sqrt(depth) over 0.5-10 m: between inverse (uniform
  disparity) and log spacing'
note: planes of experiments/train_w025_ft91_sqrt_planes_seed91.yaml
