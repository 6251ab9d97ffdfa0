"""Default hyper-parameters of the fitted compensators (``invcal fit``).

The studies do not use these: they read the values chosen on validation poses of tuning seeds
from ``results/tuning.csv`` (``studies/tuning.py``, :class:`invcal.study.pipeline.Tuned`).
"""

#: Weight decay of the networks that must also work off the grid (the hybrid's, ``pisigma_ridge``).
RIDGE = 0.1
#: Summing units and weight decay of the hybrid's network: it learns a small, smooth remainder, for
#: which few units with weight decay keep it smooth between the calibration poses.
HYBRID_HIDDEN = 2
HYBRID_RIDGE = 0.3
