"""Fig. 5: per-pose errors before, after the network, after optimisation, sorted.

    python studies/fig5.py --out results [--seed 1996]
"""

from invcal.study import fig5
from invcal.study.common import run_main

if __name__ == "__main__":
    run_main(fig5, __doc__)
