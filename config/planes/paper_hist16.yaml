# The 16 histogram-based depth planes of the MaskMVS paper (Hou et al. 2019,
# Fig. 4a), computed there from the mixed DeMoN training set with
# theta_min = 0.1, theta_max = 1 and 200 bins.
units: m
method: histogram
source: paper
planes: [1.116, 1.354, 1.596, 1.836, 2.078, 2.375, 2.727, 3.152, 3.701, 4.523, 5.426, 6.289, 8.023, 11.766, 17.859, 25.703]
