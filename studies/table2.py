"""Table 2: identified against true D-H errors, residuals, solvers, identifiability.

    python studies/table2.py --out results [--seed 1996]
"""

from invcal.study import table2
from invcal.study.common import run_main

if __name__ == "__main__":
    run_main(table2, __doc__)
