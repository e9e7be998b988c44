"""The paper's verification (:mod:`.compare`) and the sim-to-real gap diagnosis (``ntv gap``):

* :mod:`.compare`         the paper's verification (`ntv compare`)
* :mod:`.runs`            bags -> measured runs (the five measured topics only)
* :mod:`.residuals`       where: residual of measurement against the nominal replay
* :mod:`.candidates`      which: the data set, every library effect fitted, scored on
                          held-out runs
* :mod:`.verdict`         none / effect / set / unexplained, with explicit thresholds
* :mod:`.identifiability` signatures, confusable pairs, the run that separates them
* :mod:`.diagnose`        the pipeline -> a :class:`~.diagnose.Diagnosis` (data only)
* :mod:`.report`          JSON (CONTRACT.md), text summary, HTML with figures
* :mod:`.blind`           the blind validation suite and the calibration-only baseline

Plain Python, no ROS client library (STYLE.md).
"""
