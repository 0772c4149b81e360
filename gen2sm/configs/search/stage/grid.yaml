# The official coarse-to-fine grid stage (gen2sm.search.GridSearch). The searches that start with the
# grid include it through their defaults list (first, so that it runs first) and set what they change.
_target_: gen2sm.search.GridSearch
skip_when_confident: null   # an initializer's first proposal at least this confident: start from it, no coarse grid
schedule: official
