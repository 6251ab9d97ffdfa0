"""Beyond the paper: which poses to measure and how many (planned, random and grid poses; CMM and tracker).

    python studies/planning.py --out results [--seed 1996] [--quick]
"""

from invcal.study import planning
from invcal.study.common import run_main

if __name__ == "__main__":
    run_main(planning, __doc__)
