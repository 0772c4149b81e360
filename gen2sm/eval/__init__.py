"""Evaluation: running an estimator on posed datasets and synthetic pairs, and reading the results.

* ``gen2sm eval`` (:mod:`gen2sm.eval.runner`, resumable, on one or many devices) writes results files
  (:mod:`gen2sm.eval.results` reads them); ``gen2sm report`` (:mod:`gen2sm.eval.report`) turns them
  into the paper's tables with :mod:`gen2sm.eval.metrics`;
* :mod:`gen2sm.eval.synthetic` estimates synthetic pairs of rendered objects (tests, benchmarks);
* :mod:`gen2sm.eval.diagnose` measures whether a novel-view model sees the camera (the
  pose-sensitivity gap), and :mod:`gen2sm.eval.ceilings` what non-learned predictors reach on it.
"""
