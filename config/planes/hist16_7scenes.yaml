planes:
- 0.854463
- 0.980959
- 1.092581
- 1.193267
- 1.303477
- 1.431215
- 1.577366
- 1.708535
- 1.865395
- 2.028821
- 2.190981
- 2.299563
- 2.414369
- 2.496054
- 2.623692
- 2.74428
units: m
method: histogram
source: 7-Scenes redkitchen frames 0-759 depth (train split), theta 0.02-1.0, 200
  bins
note: histogram planes of the first shipped weights (session 1); planesweep baseline "histogram planes"
