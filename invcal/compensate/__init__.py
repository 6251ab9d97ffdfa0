"""Compensation: corrected joint values that drive the real robot onto desired poses.

Owns the compensator interface (:mod:`invcal.compensate.base`:
``CompensationResult``, ``Compensator``) and every compensator:
Newton-Raphson, per-point optimisation (batched LM and IPOPT solvers),
Hopfield network (and its batched linear algebra), pi-sigma networks,
hybrid, polynomial; the real-time single-pose path; fitting, saving and
loading a compensator for ``invcal fit`` / ``invcal compensate``. Every
compensator works on a :class:`~invcal.DHRobot` and on any
:class:`~invcal.model.chain.SerialChain` (prismatic joints in mm, redundant
chains by least-norm steps): see :mod:`invcal.compensate.base`.

May import: :mod:`invcal.identify`, :mod:`invcal.measure`,
:mod:`invcal.model` and the top-level helpers.

Exports: ``NewtonRaphson``, ``BatchedOptimisation``, ``IpoptOptimisation``,
``KinematicCalibration``, ``Hopfield``, ``hopfield_settle`` (also from
:mod:`invcal`), ``PiSigma``, ``Hybrid``, ``PolynomialCompensator``,
``RealtimeCompensator`` (from their modules).
"""
