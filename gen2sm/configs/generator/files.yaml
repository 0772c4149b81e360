# Intermediate views made by any other tool (SyncDreamer, Wonder3D, a renderer, an exported reference
# state), read from a folder: generator.path=DIR holding views.json and the images
# ({"views": [{"image": "000.png", "elevation": 20.0, "azimuth": 30.0}, ...]}: absolute elevation,
# azimuth relative to the reference, degrees; gen2sm.generators.files).
_target_: gen2sm.generators.FilesGenerator
path: ???
fov: null          # the views' field of view (degrees) if views.json gives none; null: load_view's default camera
tolerance: 12.0    # matting tolerance for RGB views on white (8-bit levels)
