"""Evaluation: how accurate compensated joint values are.

Owns the accuracy on a true (simulated) robot that every study reports
(:mod:`invcal.evaluate.accuracy`) and the per-row errors and ISO 9283 pose
figures of measurements taken after compensation (:mod:`invcal.evaluate.iso9283`).

May import: :mod:`invcal.compensate`, :mod:`invcal.identify`,
:mod:`invcal.measure`, :mod:`invcal.model` and the top-level helpers.

Exports: ``evaluate``, ``iso9283``, ``evaluate_measurements`` (from their modules).
"""
