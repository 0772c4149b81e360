# @package _global_
# Gen2SM's two-side score as the paper writes it (Eq. 5): the query->view direction only in search;
# everything else as score=two_side.
defaults:
  - two_side
score:
  directions: query_to_view
