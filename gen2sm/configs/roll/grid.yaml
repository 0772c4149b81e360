# The query's in-plane roll (gen2sm.search.roll): a coarse grid of de-rolls, each with the search's
# first stage (the grid), then a joint CMA-ES over (elevation, azimuth, roll) from the best starts of
# every roll and azimuth basin, and the search's
# refinement at the chosen roll. The estimated roll (PoseEstimate.roll) is the negative of the
# chosen de-roll; the rotation includes it.
_target_: gen2sm.search.RollSearch
range: [-45.0, 45.0]
step: 15.0
iterations: 8
extra_iterations: 16   # the best start's CMA-ES runs on for 16 more generations
popsize: 12
sigma: 5.0
seed: 1
keep: 4             # the joint CMA-ES starts from the best 4 of all coarse rolls and their azimuth basins
separation: 60.0    # ... one per basin (azimuth within this) of neighbouring rolls
stagger: false      # true: every other roll's coarse azimuths shifted by half a step (a staggered lattice)
midpoints: 1        # the best start also starts half-way to its neighbouring roll's best point in its basin
