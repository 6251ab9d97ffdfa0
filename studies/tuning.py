"""Every hyper-parameter chosen on validation poses of the tuning seeds (never the reported ones).

    python studies/tuning.py --out results [--quick] [--workers N]

Writes results/tuning.csv, which the reporting studies and `invcal reproduce` read.
"""

from invcal.study.tuning import main

if __name__ == "__main__":
    main()
