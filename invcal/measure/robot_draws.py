"""Random simulated robots for studies over several seeds.

The default :class:`~invcal.measure.simulation.SimulationConfig` is one
robot: Table 2's errors, fixed transmission phases, one registration error.
A verdict drawn from it could hold for that robot only. :func:`drawn_config`
draws a new robot of the same kind and magnitudes for each seed:

* every D-H error: its Table 2 value times a factor uniform in [0.5, 1.5] and a
  random sign (the same magnitudes, a new pattern);
* the transmission error's phase per joint: uniform in [0, 2π);
* the measuring frame's registration error and the cube's misalignment on the
  flange: their default magnitudes in uniformly random directions;
* the stiffness of joints 2 and 3: the default times a factor log-uniform in
  [0.8, 1.25];
* the lumped bodies: each mass the published one (Armstrong et al.) times a
  factor uniform in [0.8, 1.2], each centre of mass moved by up to ±20 mm per
  coordinate, so that a model built on the published masses (the
  ``compliance`` baseline's gravity torque) no longer has the simulation's
  own sag model.

The noise and the repeatability are those of the default. The errors keep
Table 2's magnitudes per parameter but not its pattern, so the drawn robots'
errors before compensation differ from the paper robot's (REPORT.md gives
both).
"""

from __future__ import annotations

import numpy as np

from .simulation import SimulationConfig

#: Range of the factor on each D-H error's magnitude, and of the stiffness factor.
ERROR_FACTOR = (0.5, 1.5)
STIFFNESS_FACTOR = (0.8, 1.25)
#: Range of the factor on each body's mass, and of each centre-of-mass coordinate's shift (mm).
MASS_FACTOR = (0.8, 1.2)
COM_SHIFT_MM = 20.0


def _direction(rng, size=3):
    v = rng.normal(size=size)
    return v / np.linalg.norm(v)


def drawn_config(rng: np.random.Generator, base: SimulationConfig | None = None) -> SimulationConfig:
    """A simulated robot drawn around ``base`` (default the default config); see the module docstring.

    Parameters
    ----------
    rng : numpy.random.Generator
    base : SimulationConfig, optional

    Returns
    -------
    SimulationConfig
    """
    base = base or SimulationConfig()
    errors = np.array(base.geometric_errors, dtype=float)
    factor = rng.uniform(*ERROR_FACTOR, errors.shape) * rng.choice([-1.0, 1.0], errors.shape)
    errors = errors * factor
    n = errors.shape[0]
    phase = rng.uniform(0.0, 2.0 * np.pi, n)
    base_p = np.linalg.norm(base.base_position_mm) * _direction(rng)
    base_r = np.linalg.norm(base.base_rotvec_rad) * _direction(rng)
    tool_r = np.linalg.norm(base.tool_rotvec_rad) * _direction(rng)
    lo, hi = np.log(STIFFNESS_FACTOR)
    stiffness = tuple(float(k * np.exp(rng.uniform(lo, hi))) if np.isfinite(k) else float(k)
                      for k in base.joint_stiffness_Nm_per_rad)
    masses = np.array(base.body_masses_kg, dtype=float) * rng.uniform(*MASS_FACTOR, len(base.body_masses_kg))
    com = np.array(base.body_com_mm, dtype=float).reshape(-1, 3)
    com = com + rng.uniform(-COM_SHIFT_MM, COM_SHIFT_MM, com.shape)
    return base.replace(
        body_masses_kg=tuple(float(v) for v in masses),
        body_com_mm=tuple(tuple(float(v) for v in row) for row in com),
        geometric_errors=tuple(tuple(float(v) for v in row) for row in errors),
        transmission_phase_rad=tuple(float(v) for v in phase),
        base_position_mm=tuple(float(v) for v in base_p),
        base_rotvec_rad=tuple(float(v) for v in base_r),
        tool_rotvec_rad=tuple(float(v) for v in tool_r),
        joint_stiffness_Nm_per_rad=stiffness,
    )
