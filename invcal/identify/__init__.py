"""Kinematic identification: parameter errors, base and tool from measurements.

Owns the weighted least-squares identification (IPOPT, BFGS, linear), the
identifiability analysis (which parameters the data can tell apart, and
what absorbs what) and the identification report (tables, ``report.md``).

May import: :mod:`invcal.measure`, :mod:`invcal.model` and the top-level helpers.

Exports: ``identify``, ``IdentificationResult``, ``PoseWeights``,
``identifiability``, ``select_free`` (from their modules).
"""
