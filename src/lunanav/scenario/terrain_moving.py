"""[terrain] for the moving users (orbit and trajectory kinds: a descent, a low orbit): each
visible line of sight is marched over the DEM from the user's position at that epoch
(:func:`lunanav.geometry.terrain_los.los_terrain_blocked`; only the lines of sight that pass
below the DEM's highest point are marched, see its module), and the blocked ones are removed
from ``visible`` before tracking, as for the surface users (lunanav.scenario.terrain).
``[terrain] trajectory_users = false`` keeps them off (surface users only).
"""

from __future__ import annotations

import numpy as np

from lunanav.core.frames import MOON_ME, rotation_to_icrf
from lunanav.geometry.terrain_los import los_terrain_blocked
from lunanav.scenario.build import build_terrain
from lunanav.scenario.schema import LoadedScenario, OrbitUserSpec, TrajectoryUserSpec
from lunanav.scenario.terrain_checks import terrain_on


def moving_users(loaded: LoadedScenario) -> np.ndarray:
    """Indices of the users whose lines of sight are marched (empty when terrain is off)."""
    if not terrain_on(loaded) or not loaded.model.terrain.trajectory_users:
        return np.zeros(0, int)
    return np.array([i for i, u in enumerate(loaded.model.users)
                     if isinstance(u, (OrbitUserSpec, TrajectoryUserSpec))], dtype=int)


def apply_moving_terrain(loaded: LoadedScenario, epochs, terrain: dict, visible: np.ndarray,
                         los_unit: np.ndarray, user_pos_m: np.ndarray) -> dict:
    """``terrain`` (apply_terrain's dict for a time chunk) with the moving users' blocked
    lines of sight added: (T, U, S) visible / terrain_blocked, MOON_ICRF inputs."""
    users = moving_users(loaded)
    if not users.size or "terrain_blocked" not in terrain:
        return terrain
    R, _ = rotation_to_icrf(MOON_ME, epochs)  # (T, 3, 3) ME -> ICRF
    vis = terrain["visible"][:, users]
    t_idx, u_idx, s_idx = np.nonzero(vis)
    if t_idx.size:
        Rt = R[t_idx]
        pos = np.einsum("pji,pj->pi", Rt, user_pos_m[t_idx, users[u_idx]])
        los = np.einsum("pji,pj->pi", Rt, los_unit[t_idx, users[u_idx], s_idx])
        hit = los_terrain_blocked(build_terrain(loaded), pos, los)
        blocked = terrain["terrain_blocked"]
        blocked[t_idx[hit], users[u_idx[hit]], s_idx[hit]] = True
        terrain["visible"] = visible & ~blocked
    return terrain
