"""Training gen2sm's own small novel-view model: the pair sampler, the Lightning module, the curriculum.

``gen2sm train CONFIG`` (:mod:`gen2sm.training.train`) runs it on rendered view banks
(:mod:`gen2sm.data.view_bank`); :mod:`gen2sm.eval.diagnose` measures whether the model sees the
camera. ``gen2sm train-depth`` trains its depth network (:mod:`gen2sm.training.depth`).
"""
