# @package _global_
# The official Gen2SM defaults: the released NAVI evaluation (N = 64 intermediate views as in the
# paper; M = 2 samples in search and refine; 4 refinement steps; official grid and SGD schedule).
n_views: 64
n_samples: 2
n_samples_refine: 2
refine_iterations: 4
