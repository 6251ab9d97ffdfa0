"""Table 4: the experimental evaluation, simulated (12 poses measured again, later, after a set-up drift).

    python studies/table4.py --out results [--seed 1996]
"""

from invcal.study import table4
from invcal.study.common import run_main

if __name__ == "__main__":
    run_main(table4, __doc__)
