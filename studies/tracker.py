"""Beyond the paper: calibration from laser-tracker positions, spread over seeds.

    python studies/tracker.py --out results [--seed 1996] [--quick]
"""

from invcal.study import tracker
from invcal.study.common import run_main

if __name__ == "__main__":
    run_main(tracker, __doc__)
