"""Robots and their kinematics: the lowest layer.

Owns the D-H robot (:class:`~invcal.model.robot.DHRobot`), the batched
kinematics, rotation conversions, the one
pose-error definition (:mod:`invcal.model.pose`), the one parameter layout
(:mod:`invcal.model.parameters`), the CasADi chain (:mod:`invcal.model.symbolic`),
the Puma 560 (tables and closed-form IK), robot files (TOML), URDF export,
the Pinocchio bridge (metres only there) and the built-in robots.

May import: numpy, scipy, casadi, pinocchio and :mod:`invcal.fileio`; no
other invcal package.

Exports (also from :mod:`invcal`): ``DHRobot``, ``pose_error``,
``position_error_mm``, ``orientation_error_deg``, ``puma560``,
``puma560_actual``, ``puma560_ik``, ``puma560_ik_nearest``,
``parameter_names``, ``RobotFileError``.
"""
