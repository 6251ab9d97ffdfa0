"""The paper's two test paths: the spiral trajectory (Fig. 6) and the wrist-singular path (Figs. 7-9)."""

from __future__ import annotations

import numpy as np

from ..model.puma560 import CONFIGS, puma560_ik_branches, puma560_ik_nearest

#: Control cycle of the trajectory (s) and its duration (s).
CYCLE_S = 0.025
DURATION_S = 5.0


def spiral_poses(cycle_s=CYCLE_S, duration_s=DURATION_S):
    """The spiral of section 4.2: a pose every ``cycle_s`` for ``0 <= t < duration_s``.

    ``φ = (π/4) t``; ``n = (-sin φ, cos φ, 0)``,
    ``a = (cos(π/4) cos φ, cos(π/4) sin φ, sin(π/4))``, ``s = a × n``,
    ``p = (-45 + 20 sin φ, 4.5 + 20 cos φ, -26 + 5 t)`` cm (the paper's OCR
    reads 45 for 4.5; with 45 part of the path is out of reach).

    Returns
    -------
    t : ndarray, shape (N,)
        Time (s).
    T : ndarray, shape (N, 4, 4)
        Flange poses in the base frame (mm).
    """
    t = np.arange(int(round(duration_s / cycle_s))) * cycle_s
    phi = np.pi / 4 * t
    n = np.stack([-np.sin(phi), np.cos(phi), np.zeros_like(phi)], axis=1)
    a = np.stack([np.cos(np.pi / 4) * np.cos(phi), np.cos(np.pi / 4) * np.sin(phi),
                  np.full_like(phi, np.sin(np.pi / 4))], axis=1)
    p = 10.0 * np.stack([-45 + 20 * np.sin(phi), 4.5 + 20 * np.cos(phi), -26 + 5 * t], axis=1)
    T = np.zeros((t.size, 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3] = n, np.cross(a, n), a, p
    T[:, 3, 3] = 1.0
    return t, T


def continuous_joints(T, config="RIGHT-ABOVE-UP"):
    """Nominal joint values along a path: ``config`` at the first pose, then continuity.

    Joint limits are ignored, as in the paper's model study: the spiral needs
    joint 5 between 107° and 156°, beyond the Puma's ±100°.

    Returns
    -------
    ndarray, shape (N, 6)
    """
    q_all, reach = puma560_ik_branches(np.asarray(T[:1], dtype=float))
    k = CONFIGS.index(config)
    if not reach[0, k]:
        raise ValueError(f"the first pose is out of reach in {config}")
    q = [q_all[0, k]]
    for pose in T[1:]:
        nxt, ok, _ = puma560_ik_nearest(pose, q[-1], limits=False)
        if not ok:
            raise ValueError("the path leaves the reachable workspace")
        q.append(nxt)
    return np.array(q)


def singular_path(count=201):
    """Figs. 7-9: ``q = (π/2, -π/2, π/4, π/4, θ5, 0)``, ``θ5`` from ``-π/4`` to ``π/4`` (0 included for odd counts)."""
    q = np.tile([np.pi / 2, -np.pi / 2, np.pi / 4, np.pi / 4, 0.0, 0.0], (count, 1))
    t5 = np.linspace(-np.pi / 4, np.pi / 4, count)
    t5[np.abs(t5) < 1e-12] = 0.0  # the singular configuration itself, exactly
    q[:, 4] = t5
    return q
