"""Fig. 4: learning curves of the six pi-sigma networks.

    python studies/fig4.py --out results [--seed 1996]
"""

from invcal.study import fig4
from invcal.study.common import run_main

if __name__ == "__main__":
    run_main(fig4, __doc__)
