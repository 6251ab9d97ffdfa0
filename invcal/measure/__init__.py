"""The measuring set-up: what the robot is measured with and what comes back.

Owns measurement files (read with every rejection, written atomically), the
simulated true robot and its instruments (CMM, laser tracker), the paper's
calibration area, the closed-form registration of a model onto
measurements, the paper's data sets and test paths.

May import: :mod:`invcal.model` and the top-level helpers.

Exports: ``Measurements``, ``read_measurements``, ``SimulationConfig``,
``SimulatedRobot``, ``CalibrationArea``, ``simulate_dataset`` (from their
modules).
"""
