"""Figs. 7-9: Newton-Raphson, Hopfield and optimisation near the wrist singularity.

    python studies/fig7_9.py --out results
"""

from invcal.study import fig7_9
from invcal.study.common import run_main

if __name__ == "__main__":
    run_main(fig7_9, __doc__)
