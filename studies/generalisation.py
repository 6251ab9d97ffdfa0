"""Beyond the paper: how a calibration generalises (a simulated mobile manipulator, motion capture, held-out postures).

    python studies/generalisation.py --out results [--seed 1996] [--quick]
"""

from invcal.study import generalisation
from invcal.study.common import run_main

if __name__ == "__main__":
    run_main(generalisation, __doc__)
