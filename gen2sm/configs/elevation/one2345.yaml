# One-2-3-45 (gen2sm.elevation.one2345): the backbone generates 4 views at +-offset degrees and the
# elevation whose cameras best explain their feature matches wins (coarse, then fine). Used for every
# image whose elevation is not given. Official: 10 repeats on GSO, 5 on NAVI, 8 custom; DDIM 75, cfg 3.
_target_: gen2sm.elevation.One2345Elevation
matcher: sift          # sift (OpenCV, no weights) or loftr (kornia; needs matcher_weights=PATH)
matcher_weights: null
matcher_options: null  # more keyword arguments of the matcher, e.g. {ratio: 0.8}
offset: 10.0
repeats: 4             # independent generations (a deterministic backbone such as the oracle needs 1)
steps: 50
guidance: 3.0
eta: 1.0
seed: ${seed}
step_spacing: scheduler  # scheduler (the backbone's DDIM spacing) or ldm (the official code's: 75 steps are 77)
search: grid           # grid (elevation_range, coarse_step, fine_step) or official (polar 11..81 by 10, then -9..+10 by 1 without 80)
elevation_range: [0.0, 89.0]
coarse_step: 10.0
fine_step: 1.0
focal: null            # generated views' focal / side when the backbone reports no K (null: Zero123's 280/256)
max_error: 2.0         # Sampson distance cap, pixels of a 256-px image
min_matches: 5
min_pairs: 2
fallback: 45.0
prior_elevation: 30.0
translation: free      # fit each pair's translation; only the hypothesised rotations are trusted
use_image: true        # match the image itself too, as a fifth view
pair_weight: equal
drop: pairs            # pairs (drop the pairs short of min_matches) or repeats (the authors': drop a repeat with such a pair)
