"""Parameter sweeps: the paper's fixed choices (Q = I, Λ = 0, a local area) made measurable.

:mod:`invcal.sweep.engine` runs a sweep's points on a process pool or a
Dask cluster, each point cached under the hash of its configuration;
:mod:`invcal.sweep.definitions` defines the ``weights``, ``workspace`` and
``noise`` sweeps.

May import: :mod:`invcal.study` and every layer below it; never :mod:`invcal.cli`.
"""
