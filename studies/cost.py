"""Cost: the paper's operation counts beside the measured time per compensation of every method.

    python studies/cost.py --out results
"""

from invcal.study import cost
from invcal.study.common import run_main

if __name__ == "__main__":
    run_main(cost, __doc__)
