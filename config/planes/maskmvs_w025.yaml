planes:
- 0.5
- 0.533808
- 0.572519
- 0.617284
- 0.669643
- 0.731707
- 0.806452
- 0.898204
- 1.013514
- 1.162791
- 1.363636
- 1.648352
- 2.083333
- 2.830189
- 4.411765
- 10.0
units: m
method: inverse
source: 16 planes uniform in inverse depth over 0.5-10 m (config/training/train_w025_ft_inverse.yaml)
note: planes of the shipped weights maskmvs_ros/weights/maskmvs_w025.safetensors
