# Dense optical flow (gen2sm.matching.FlowMatcher, OpenCV DIS, no weights): forward-backward
# consistent flow sampled on the first image's object pixels.
_target_: gen2sm.matching.FlowMatcher
stride: 4              # sample spacing on the first image, pixels
max_fb_error: 1.0      # forward-backward error a kept sample may have, pixels
min_coverage: 0.2      # under this share of kept samples, no matches at all (the flow is not trusted)
preset: medium         # DIS preset: ultrafast, fast or medium
