# The CMA-ES stage (gen2sm.search.CMASearch, pycma, batched asks). The searches with a CMA-ES include it
# through their defaults list (in its place among the stages) and set what they change.
_target_: gen2sm.search.CMASearch
iterations: 12
popsize: 16
sigma: 30.0
stds: [0.5, 2.0]
seed: 1
