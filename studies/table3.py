"""Table 3: every compensation method on 100 test poses of the simulated Puma 560.

    python studies/table3.py --out results [--seed 1996]
"""

from invcal.study import table3
from invcal.study.common import run_main

if __name__ == "__main__":
    run_main(table3, __doc__)
