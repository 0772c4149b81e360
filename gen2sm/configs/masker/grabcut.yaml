# GrabCut (gen2sm.masks.GrabCutMasker, OpenCV, no weights; the default): candidates seeded from the
# image border and from centred boxes, the one whose inside is most unlike its surroundings kept.
_target_: gen2sm.masks.GrabCutMasker
iterations: 5          # GrabCut rounds per seed
border: 0.03           # the definite-background frame, a fraction of the shorter side
max_side: 320          # the photo is shrunk to at most this many pixels for GrabCut
boxes: [0.05, 0.12, 0.2, 0.28, 0.34]   # the box seeds' insets, fractions of the height and width
ring: 0.12             # width of the bands compared inside and outside a candidate's outline
prefer_border_by: 0.03 # how much more a box seed's candidate must score to replace the border seed's
clean: 0.8             # a border candidate scoring at least this is whole: its parts cannot replace it (null: no such rule)
part_share: 0.9
part_area: 0.8
