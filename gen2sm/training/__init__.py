"""Training gen2sm's own small novel-view model: rendered view banks, the Lightning module, the curriculum.

``gen2sm train CONFIG`` (:mod:`gen2sm.training.train`) runs it; :mod:`gen2sm.eval.diagnose` measures
whether a model sees the camera.
"""
