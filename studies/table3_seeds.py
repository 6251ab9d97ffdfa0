"""Table 3 over the report seeds: every method and baseline, IPOPT cross-check, pose sets.

    python studies/table3_seeds.py --out results [--quick]

Reads results/tuning.csv (make it with studies/tuning.py).
"""

from invcal.study import table3_seeds
from invcal.study.common import run_main

if __name__ == "__main__":
    run_main(table3_seeds, __doc__)
