"""Fig. 6: the spiral trajectory, before and after Hopfield compensation, against the 25 ms cycle.

    python studies/fig6.py --out results
"""

from invcal.study import fig6
from invcal.study.common import run_main

if __name__ == "__main__":
    run_main(fig6, __doc__)
