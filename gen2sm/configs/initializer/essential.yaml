# Feature matches + an essential matrix (gen2sm.initializers.EssentialInitializer, no weights): its
# proposal is evaluated in the grid's coarse round (search.strategies.grid.skip_when_confident=C starts
# from it instead when its inlier share reaches C). Refused (recorded, the search runs as without it)
# when the two images do not determine the geometry.
_target_: gen2sm.initializers.EssentialInitializer
matcher: sift+flow     # SIFT keypoints + dense optical flow (no weights); or sift, flow, or loftr with
                       # matcher_options.weights=FILE (a local file, never downloaded; loftr+flow: matcher_options.loftr.weights)
matcher_options: {}
min_matches: 12
min_inliers: 10
ransac_px: 1.0
homography_share: 0.95 # a homography with this share of the essential matrix's inliers: too little parallax, its rotation
images: prepared       # match the 256-px look-at warps (or original: the full-resolution images inside their masks)
