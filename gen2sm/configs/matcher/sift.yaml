# SIFT (gen2sm.matching.SIFTMatcher, OpenCV, no weights; the elevation estimator's default): keypoints
# matched by brute force with Lowe's ratio test.
_target_: gen2sm.matching.SIFTMatcher
ratio: 0.75            # Lowe's ratio test
max_features: 0        # keypoints kept per image (0: all)
upscale: 2.0           # both images enlarged by this factor before detection
cross_check: true
contrast_threshold: 0.01
