"""The study behind every table and figure of the paper.

Each module ``invcal.study.<name>`` has ``compute(out, seed, quick)``, which
writes CSV tables and a JSON record of its config, seed and package versions,
and, where there is a figure, ``plot(out)``, which reads only those CSV files.
``studies/<name>.py`` at the top of the repository runs one alone.

Also owns the pipeline the studies share (:mod:`invcal.study.pipeline`),
``invcal reproduce`` (:mod:`invcal.study.reproduce`) and the figure style.

May import: every layer below (evaluate, compensate, identify, measure,
model) and the top-level helpers; never :mod:`invcal.sweep` or :mod:`invcal.cli`.
"""
