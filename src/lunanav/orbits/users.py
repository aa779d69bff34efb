"""User models -> `UserTrack`: positions, velocities and local axes in MOON_ICRF on a time grid.

Three kinds of user, each with ``track(epoch, epoch0) -> UserTrack``:

- `SurfaceUser`: fixed at (lat, lon, height) in MOON_ME on the 1737.4 km sphere, rotating
  with the Moon. Local axes: East, North, Up.
- `OrbitUser`: Keplerian elements at `epoch0` in an inertial frame (MOON_ME_AT_EPOCH or
  MOON_ICRF), propagated by any `Propagator` (default `KeplerPropagator`).
- `TrajectoryUser`: time-tagged states from a CSV file in a named frame, interpolated onto
  the grid with a cubic Hermite spline that uses the file's velocities.

Local axes (`UserTrack.axes`, (T, 3, 3), rows are unit vectors in MOON_ICRF): the last row is
always "up" and the first two span the local horizontal, right-handed (row0 x row1 = row2):

- surface users: rows East, North, Up (`lunanav.core.frames.enu_axes` rotated to MOON_ICRF);
- orbit / trajectory users: the local-horizontal triad (along-track horizontal, cross-track,
  radial up) = the RIC triad of `lunanav.core.frames.ric_axes` reordered as (I, C, R), built from
  the MOON_ICRF position and velocity. Where the velocity is (nearly) radial or zero the
  along-track direction is undefined; there the East/North/Up directions of the position
  (about the MOON_ICRF z axis) are used instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lunanav.core.constants import GM_MOON_M3S2, R_MOON_M
from lunanav.core.epochs import Epoch
from lunanav.core.errors import DataFileError
from lunanav.core.frames import enu_axes, latlon_to_xyz, ric_axes, rotation_to_icrf
from lunanav.orbits.kepler import elements_to_state
from lunanav.orbits.oem import read_oem
from lunanav.orbits.propagation import KeplerPropagator, Propagator
from lunanav.orbits.trajectory_csv import read_trajectory_csv

#: frames in which an `OrbitUser`'s elements may be given (inertial ones).
ORBIT_FRAMES = ("MOON_ME_AT_EPOCH", "MOON_ICRF", "MOON_OP")
#: frames in which a trajectory file may give its states.
TRAJECTORY_FRAMES = ("MOON_ICRF", "MOON_ME", "MOON_PA", "MOON_ME_AT_EPOCH")
#: grid epochs may lie this far outside a trajectory's span (float round-off), seconds.
SPAN_SLACK_S = 1e-6


@dataclass
class UserTrack:
    """One user on the time grid, in MOON_ICRF: pos_m, vel_mps (T, 3); axes (T, 3, 3).

    `axes` rows are the local axes (see module docstring): East/North/Up for surface users,
    along-track-horizontal/cross-track/radial-up otherwise; the last row is always up.
    `kind` is "surface", "orbit" or "trajectory".
    """

    name: str
    kind: str
    pos_m: np.ndarray
    vel_mps: np.ndarray
    axes: np.ndarray
    is_surface: bool

    def __len__(self) -> int:
        return self.pos_m.shape[0]


def _rotate(R: np.ndarray, dR: np.ndarray, pos: np.ndarray, vel: np.ndarray):
    """r_icrf = R r, v_icrf = R v + dR r for R, dR (T, 3, 3) and pos, vel (T, 3)."""
    pos_i = np.einsum("tij,tj->ti", R, pos)
    vel_i = np.einsum("tij,tj->ti", R, vel) + np.einsum("tij,tj->ti", dR, pos)
    return pos_i, vel_i


def local_horizontal_axes(pos_m: np.ndarray, vel_mps: np.ndarray) -> np.ndarray:
    """Rows (along-track horizontal, cross-track, radial up), (..., 3, 3), same frame as input.

    = `ric_axes` rows reordered (I, C, R). Where |r x v| < 1e-9 |r||v| (radial or zero
    velocity) falls back to (East, North, Up) of the position about the frame's z axis
    (and, on the z axis itself, to x/y axes).
    """
    pos = np.asarray(pos_m, dtype=float)
    vel = np.asarray(vel_mps, dtype=float)
    h = np.linalg.norm(np.cross(pos, vel), axis=-1)
    scale = np.linalg.norm(pos, axis=-1) * np.linalg.norm(vel, axis=-1)
    ok = h > 1e-9 * scale
    safe_vel = np.where(ok[..., None], vel, np.array([0.0, 0.0, 1.0]))
    with np.errstate(invalid="ignore", divide="ignore"):
        ric = ric_axes(pos, safe_vel)
    axes = ric[..., [1, 2, 0], :]
    if np.all(ok):
        return axes
    # fallback: East, North, Up of the position direction
    lat = np.arctan2(pos[..., 2], np.hypot(pos[..., 0], pos[..., 1]))
    lon = np.arctan2(pos[..., 1], pos[..., 0])
    enu = enu_axes(lat, lon)
    return np.where(ok[..., None, None], axes, enu)


@dataclass(frozen=True)
class SurfaceUser:
    """A site fixed in MOON_ME: latitude, longitude [rad] and height [m] above R_MOON_M."""

    name: str
    lat_rad: float
    lon_rad: float
    height_m: float = 0.0
    radius_m: float = R_MOON_M

    def __post_init__(self) -> None:
        if not -np.pi / 2 <= self.lat_rad <= np.pi / 2:
            raise ValueError(
                f"user {self.name!r}: lat_rad must lie in [-pi/2, pi/2], got {self.lat_rad}"
            )
        if not (np.isfinite(self.lon_rad) and np.isfinite(self.height_m)):
            raise ValueError(f"user {self.name!r}: lon_rad and height_m must be finite")
        if self.radius_m + self.height_m <= 0:
            raise ValueError(f"user {self.name!r}: height_m must be above -radius_m")

    def position_me_m(self) -> np.ndarray:
        """Position in MOON_ME, (3,) m."""
        return latlon_to_xyz(self.lat_rad, self.lon_rad, self.height_m, self.radius_m)

    def track(self, epoch: Epoch, epoch0: Epoch | None = None,
              rotation: tuple[np.ndarray, np.ndarray] | None = None) -> UserTrack:
        """States on `epoch` (T,) in MOON_ICRF: r = R_ME r_me, v = dR_ME r_me (epoch0 unused).
        `rotation`: (R_ME, dR_ME) = `rotation_to_icrf("MOON_ME", epoch)` when the caller has
        it already (the same for every surface site: computed once for many users)."""
        R, dR = rotation_to_icrf("MOON_ME", epoch) if rotation is None else rotation
        T = len(epoch)
        r_me = np.broadcast_to(self.position_me_m(), (T, 3))
        pos, vel = _rotate(R, dR, r_me, np.zeros((T, 3)))
        enu = enu_axes(self.lat_rad, self.lon_rad)  # (3, 3) rows in MOON_ME
        axes = np.einsum("tij,kj->tki", R, enu)  # row k rotated: R @ enu[k]
        return UserTrack(self.name, "surface", pos, vel, axes, True)


@dataclass(frozen=True)
class OrbitUser:
    """An orbiter given by Keplerian elements at `epoch0` in the inertial `frame`.

    SI units and radians. `frame` is MOON_ME_AT_EPOCH (default) or MOON_ICRF; the initial
    state uses the propagator's `mu` (GM_MOON_M3S2 if it has none).
    """

    name: str
    sma_m: float
    ecc: float
    inc_rad: float
    raan_rad: float
    argp_rad: float
    ta_rad: float
    frame: str = "MOON_ME_AT_EPOCH"
    propagator: Propagator = field(default=KeplerPropagator())

    def __post_init__(self) -> None:
        if self.frame not in ORBIT_FRAMES:
            raise ValueError(
                f"user {self.name!r}: orbit elements must be given in an inertial "
                f"frame, one of {ORBIT_FRAMES}, got {self.frame!r}"
            )
        if not (self.sma_m > 0 and 0 <= self.ecc < 1):
            raise ValueError(f"user {self.name!r}: need sma_m > 0 and 0 <= ecc < 1")

    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Position [m] and velocity [m/s] at epoch0 in `frame`, each (3,)."""
        mu = getattr(self.propagator, "mu", GM_MOON_M3S2)
        return elements_to_state(
            self.sma_m, self.ecc, self.inc_rad, self.raan_rad, self.argp_rad, self.ta_rad, mu
        )

    def track(self, epoch: Epoch, epoch0: Epoch | None = None) -> UserTrack:
        """States on `epoch` in MOON_ICRF; the elements hold at `epoch0` (default epoch[0])."""
        epoch0 = epoch[0] if epoch0 is None else epoch0
        pos0, vel0 = self.initial_state()
        pos, vel = self.propagator.propagate(pos0[None], vel0[None], epoch.elapsed_s(epoch0))
        R, dR = rotation_to_icrf(self.frame, epoch, epoch0)
        pos, vel = _rotate(R, dR, pos[:, 0], vel[:, 0])
        return UserTrack(self.name, "orbit", pos, vel, local_horizontal_axes(pos, vel), False)


@dataclass(frozen=True, eq=False)
class TrajectoryUser:
    """Time-tagged states (K samples) in `frame`, interpolated onto the grid in `track`.

    `times_s` (K,), strictly increasing: TDB seconds past J2000 when `relative` is False,
    seconds since epoch0 (TDB elapsed, as `Epoch.elapsed_s`) when True. `pos_m`, `vel_mps`
    (K, 3) in `frame` (one of TRAJECTORY_FRAMES). `source` names the file in error messages.

    Interpolation is done in `frame` at the grid times with `CubicHermiteSpline` (position
    and velocity samples), velocity = derivative of the position spline (equal to the file's
    velocities at the samples); the result is then rotated to MOON_ICRF at each grid epoch.
    """

    name: str
    times_s: np.ndarray
    pos_m: np.ndarray
    vel_mps: np.ndarray
    frame: str = "MOON_ME"
    relative: bool = False
    source: str = "<memory>"

    def __post_init__(self) -> None:
        if self.frame not in TRAJECTORY_FRAMES:
            raise ValueError(
                f"user {self.name!r}: trajectory frame must be one of "
                f"{TRAJECTORY_FRAMES}, got {self.frame!r}"
            )
        t = np.asarray(self.times_s, dtype=float)
        pos = np.asarray(self.pos_m, dtype=float)
        vel = np.asarray(self.vel_mps, dtype=float)
        if t.ndim != 1 or t.size < 2 or pos.shape != (t.size, 3) or vel.shape != pos.shape:
            raise DataFileError(
                self.source,
                None,
                f"need >= 2 samples with times (K,) and "
                f"states (K, 3); got {t.shape}, {pos.shape}, {vel.shape}",
            )
        if np.any(np.diff(t) <= 0):
            k = int(np.argmax(np.diff(t) <= 0)) + 1
            raise DataFileError(
                self.source,
                None,
                f"times must be strictly increasing (sample {k + 1} is not after sample {k})",
            )
        for key, arr in (("times_s", t), ("pos_m", pos), ("vel_mps", vel)):
            arr = arr.copy()
            arr.setflags(write=False)
            object.__setattr__(self, key, arr)

    # ------------------------------------------------------------------------- reading
    @classmethod
    def from_csv(
        cls,
        name: str,
        path: str | Path,
        frame: str = "MOON_ME",
        time_column: str = "time",
    ) -> TrajectoryUser:
        """Read a trajectory CSV (see `read_trajectory_csv` for the format)."""
        times, relative, pos, vel = read_trajectory_csv(path, time_column)
        return cls(name, times, pos, vel, frame=frame, relative=relative, source=str(path))

    @classmethod
    def from_oem(cls, name: str, path: str | Path, frame: str | None = None) -> TrajectoryUser:
        """Read a CCSDS OEM (KVN; GMAT, STK, Orekit): one object, its segments joined in time
        order (a boundary epoch that two segments share is kept once), in the file's
        REF_FRAME (`frame`, if given, must be the same lunanav frame), absolute epochs
        (TDB). DataFileError for several objects, differing frames or overlapping segments."""
        segs = read_oem(path)
        file = str(path)
        objects = sorted({s.name for s in segs})
        if len(objects) != 1:
            raise DataFileError(file, None, f"a trajectory user flies one object, the OEM "
                                f"holds {len(objects)}: {', '.join(objects)}")
        frames = sorted({s.frame for s in segs})
        if len(frames) != 1:
            raise DataFileError(file, None, f"segments in different frames: {', '.join(frames)}")
        if frame is not None and frame != frames[0]:
            raise DataFileError(file, None, f"REF_FRAME is {frames[0]} but the scenario says "
                                f"frame = {frame!r} (leave frame out for an OEM)")
        segs = sorted(segs, key=lambda s: s.epoch.tdb_s[0])
        t, pos, vel = [segs[0].epoch.tdb_s], [segs[0].pos_m], [segs[0].vel_mps]
        for seg in segs[1:]:
            old = seg.epoch.tdb_s <= t[-1][-1] + 1e-6  # at or before the end so far
            if old.sum() > 1 or (old.any() and seg.epoch.tdb_s[0] < t[-1][-1] - 1e-6):
                raise DataFileError(file, None, "segments overlap in time")
            keep = ~old  # a boundary epoch that two segments share is kept once
            t.append(seg.epoch.tdb_s[keep])
            pos.append(seg.pos_m[keep])
            vel.append(seg.vel_mps[keep])
        return cls(name, np.concatenate(t), np.concatenate(pos), np.concatenate(vel),
                   frame=frames[0], relative=False, source=file)

    # ------------------------------------------------------------------------- track
    def _grid_times(self, epoch: Epoch, epoch0: Epoch | None) -> np.ndarray:
        if self.relative:
            if epoch0 is None:
                raise ValueError(
                    f"user {self.name!r}: the trajectory times are seconds since "
                    "epoch0, so track() needs epoch0"
                )
            return np.asarray(epoch.elapsed_s(epoch0), dtype=float)
        return np.asarray(epoch.tdb_s, dtype=float)

    def _span_text(self, t: np.ndarray) -> str:
        if self.relative:
            return f"{t[0]:.6f} .. {t[-1]:.6f} s since epoch0"
        iso = Epoch.from_tdb_s([t[0], t[-1]]).utc_iso(3)
        return f"{iso[0]} .. {iso[1]}"

    def track(self, epoch: Epoch, epoch0: Epoch | None = None) -> UserTrack:
        """States on `epoch` in MOON_ICRF (DataFileError if the grid leaves the file's span)."""
        if self.frame == "MOON_ME_AT_EPOCH" and epoch0 is None:
            raise ValueError(f"user {self.name!r}: frame MOON_ME_AT_EPOCH needs epoch0")
        t = self._grid_times(epoch, epoch0)
        t_file = self.times_s
        lo, hi = t_file[0], t_file[-1]
        if t.size and (t.min() < lo - SPAN_SLACK_S or t.max() > hi + SPAN_SLACK_S):
            raise DataFileError(
                self.source,
                None,
                f"requested epochs {self._span_text(np.array([t.min(), t.max()]))} are "
                f"outside the trajectory's span {self._span_text(t_file)}",
            )
        x = np.clip(t, lo, hi) - lo  # seconds from the first sample (small numbers)
        # scipy is heavy (~0.5 s): `lunanav validate` reads trajectory files without it
        from scipy.interpolate import CubicHermiteSpline

        spline = CubicHermiteSpline(t_file - lo, self.pos_m, self.vel_mps, axis=0)
        pos_f = spline(x)
        vel_f = spline.derivative()(x)
        R, dR = rotation_to_icrf(self.frame, epoch, epoch0)
        pos, vel = _rotate(R, dR, pos_f, vel_f)
        return UserTrack(self.name, "trajectory", pos, vel, local_horizontal_axes(pos, vel), False)


def trajectory_user_from_file(name: str, path: str | Path, frame: str | None = None
                              ) -> TrajectoryUser:
    """A trajectory user from a file: CCSDS OEM (suffix .oem, frame from its REF_FRAME) or
    the trajectory CSV (`frame` default MOON_ME)."""
    if Path(path).suffix.lower() == ".oem":
        return TrajectoryUser.from_oem(name, path, frame)
    return TrajectoryUser.from_csv(name, path, frame or "MOON_ME")
