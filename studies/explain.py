"""The runs behind REPORT.md's explanations of where we differ from the paper.

    python studies/explain.py --out results [--seed 1996]

Reads results/tuning.csv; writes results/explain.csv and explain.json.
"""

from invcal.study import explain
from invcal.study.common import run_main

if __name__ == "__main__":
    run_main(explain, __doc__)
