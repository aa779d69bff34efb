"""The 1 Hz filter chain streamed over time chunks: memory flat in the run length.

`lunanav.scenario.run.run_scenario` with a kinematic ``[filter]`` used to hold every filter
epoch of every user at once (states, visibility, C/N0, tracking, about 0.1 GB per user-day).
Here the satellites are propagated once on the filter grid (small: S satellites), and then,
chunk by chunk of ``chunk_epochs`` filter epochs:

    user tracks -> visibility and C/N0 -> tracking (hysteresis carried) -> EKF covariance
    (the filter state P_f, P_ee, P_ec and "fixed" carried: `lunanav.estimation.ekf.FilterState`)

keeping only the results-grid epochs of the geometry (every ``stride``-th filter epoch) and the
precision series: every filter epoch (``[output] precision_series = "full"``, today's output)
or the results-grid epochs only (``"decimated"``). With an output folder (`run_scenario`'s
``precision_path``) the full series is not kept: each chunk's rows go to precision.nc as the
stream advances (``sink``; `lunanav.results.series_file`), the results grid's rows are kept
for results.nc. The surface users of a chunk share one MOON_ME -> MOON_ICRF rotation
(`build_user_tracks`). Every step is pointwise in time except the
tracking hysteresis and the filter, both carried across chunk boundaries, so the results equal
the unchunked chain's (tests/test_stream.py).

Both cores (issue 15, target 2): on `stream_threads()` > 1 threads, each chunk's users are cut
into that many contiguous blocks and each block's whole chain (geometry, tracking, the
measurement variances and the EKF kernel, nogil, at numba's thread count 1 on that thread)
runs on one pool thread: one hand-off per chunk, numpy and the kernel releasing the GIL;
meanwhile the calling thread builds the next chunk's user tracks, and precision.nc's slices
are built and deflated on one writer thread (`scenario.run._series_sink`). Users are
independent, so the blocks give the one-thread run's numbers bit for bit
(tests/test_stream_threads.py). With one thread everything runs inline, in order.

Used when every user is kinematic (no ``model = "dynamic"`` users), LCNS is a source and no
Monte Carlo runs are asked for; otherwise `run_scenario` keeps the unchunked chain.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from contextlib import nullcontext
from dataclasses import dataclass

import numba as nb
import numpy as np
from tqdm import tqdm

from lunanav.core.constants import GM_MOON_M3S2
from lunanav.core.epochs import Epoch
from lunanav.core.frames import transform_states
from lunanav.estimation.ekf import FilterState
from lunanav.estimation.ekf_kernels import concurrent_launches_safe
from lunanav.estimation.precision import covariance_analysis
from lunanav.geometry.dop import compute_dop
from lunanav.orbits.users import UserTrack
from lunanav.scenario.build import (
    build_payload,
    build_propagator,
    build_receiver,
    build_user_tracks,
    filter_config,
    sise_model,
    tracking_loops,
)
from lunanav.scenario.constellation import build_constellation
from lunanav.scenario.dynamic import dynamic_user_indices
from lunanav.scenario.schema import LoadedScenario
from lunanav.signal.sise import consider_transition
from lunanav.signal.tracking import tracked_mask
from lunanav.signal.visibility import evaluate, pair_arrays

__all__ = ["PRECISION_SERIES", "StreamedRun", "chunk_size", "run_streamed", "streamable",
           "tracked_mask_carry"]

PRECISION_SERIES = ("full", "decimated")
UNSTREAMED_SECTIONS = ("terrain", "sensors")
#: the EKF kernels' launches one at a time where the threading layer is not thread-safe
_EKF_LOCK = threading.Lock()
#: filter epochs x users x satellites per chunk (about 550 bytes each while a chunk is live,
#: its temporaries included: docs/performance.md, "Streamed 1 Hz chain")
CHUNK_ELEMENTS = 500_000


def streamable(loaded: LoadedScenario) -> bool:
    """True where the streamed chain computes exactly what the unchunked one does."""
    f, src = loaded.model.filter, loaded.model.sources
    # sections whose stages the streamed chain does not carry (terrain horizons, sensors):
    # those runs keep the unchunked chain
    if any(getattr(loaded.model, name, None) is not None for name in UNSTREAMED_SECTIONS):
        return False
    return (f is not None and f.monte_carlo_runs == 0 and not dynamic_user_indices(loaded)
            and (src is None or src.lcns))


def precision_series(loaded: LoadedScenario) -> str:
    """[output] precision_series: "full" (every filter epoch, the default) or "decimated"."""
    return loaded.model.output.precision_series


def chunk_size(n_users: int, n_sats: int, elements: int = CHUNK_ELEMENTS) -> int:
    """Filter epochs per chunk: about `elements` epoch x user x satellite values, 64..4096."""
    return int(min(4096, max(64, elements // max(1, n_users * n_sats))))


def tracked_mask_carry(cn0_dbhz, visible, tracking_dbhz, acquisition_dbhz, carry):
    """`tracked_mask` of one chunk (T, ...) continuing a run: `carry` (...) = tracked at the
    previous epoch. tracked_k = above_k and (acquired_k or tracked_{k-1}); a virtual epoch in
    front that is above and acquired exactly where `carry` holds gives that recursion."""
    cn0 = np.concatenate([np.where(carry, np.inf, np.nan)[None], cn0_dbhz], axis=0)
    vis = np.concatenate([np.asarray(carry, dtype=bool)[None], visible], axis=0)
    return tracked_mask(cn0, vis, tracking_dbhz, acquisition_dbhz)[1:]


@dataclass
class StreamedRun:
    """The streamed chain's products: geometry on the results grid, precision series."""

    coarse_epochs: Epoch
    sat_names: list[str]
    elevation_mask_rad: np.ndarray  # (U,)
    sat_pos_m: np.ndarray  # (Tc, S, 3) results grid
    sat_vel_mps: np.ndarray
    users: list[UserTrack]  # results grid
    arrays: dict  # visible, tracked, elevation_deg, range_m, range_rate_mps, cn0_dbhz, dop
    res: dict  # covariance_analysis keys, (Tp, U): every filter epoch or the results grid
    precision_epochs: Epoch


def _satellites(loaded: LoadedScenario, epochs: Epoch, epoch0: Epoch):
    """Satellite states on the whole filter grid, as `run.compute_states` computes them."""
    const = build_constellation(loaded)
    pos0, vel0 = const.initial_states(GM_MOON_M3S2)
    c = loaded.model.constellation
    el_epoch = Epoch.from_string(c.epoch) if c.epoch else epoch0
    propagator = build_propagator(c.propagator, c.force_model, el_epoch, const.frame)
    pos, vel = propagator.propagate(pos0, vel0, epochs.elapsed_s(el_epoch))
    pos, vel = transform_states(pos, vel, const.frame, "MOON_ICRF", epochs, el_epoch)
    return list(const.names), pos, vel


def _signal(sat_pos, sat_vel, tracks, masks, payload, receiver) -> dict:
    """`run._signal_chunk` for a block of users (the same arithmetic, one chunk)."""
    ax = np.stack([u.axes for u in tracks], axis=1)
    vis = evaluate(sat_pos, sat_vel, np.stack([u.pos_m for u in tracks], axis=1),
                   np.stack([u.vel_mps for u in tracks], axis=1), ax, masks, payload, receiver)
    return pair_arrays(vis, ax)


def stream_threads() -> int:
    """Threads of the streamed chain: numba's thread count (NUMBA_NUM_THREADS), which sets
    the EKF's prange, the geometry's blocks of users and whether precision.nc is written on
    a thread of its own (more than one) or inline (one: an honest 1-core run)."""
    return nb.get_num_threads()


@dataclass
class _ChunkJob:
    """What every user block of one chunk shares (the chunk's epochs k0:k1)."""

    sat_pos: np.ndarray
    sat_vel: np.ndarray
    t_s: np.ndarray
    phi: np.ndarray | None
    tracks: list
    masks: np.ndarray
    carry: np.ndarray  # (U, S) tracked at the epoch before the chunk
    state: FilterState  # whole-run filter state (U users), updated in place by the blocks


def _block_chain(job: _ChunkJob, sl: slice, ctx: tuple, one_thread: bool) -> tuple:
    """User tracks' stacks, geometry, tracking and the EKF of the users `sl` of one chunk
    (the whole per-user chain: users are independent). With `one_thread` the EKF kernel's
    prange runs on this thread only (numba's thread count is per thread), so that each
    block thread is one core's work: one hand-off per chunk instead of one per stage."""
    payload, receiver, cfg, sise, loops = ctx
    if one_thread:
        nb.set_num_threads(1)
    tracks = job.tracks[sl]
    a = _signal(job.sat_pos, job.sat_vel, tracks, job.masks[sl], payload, receiver)
    a["tracked"] = tracked_mask_carry(a["cn0_dbhz"], a["visible"],
                                      receiver.tracking_threshold_dbhz,
                                      receiver.acquisition_threshold_dbhz, job.carry[sl])
    up, uv, ax = (np.stack([getattr(u, k) for u in tracks], axis=1)
                  for k in ("pos_m", "vel_mps", "axes"))
    st = job.state
    with _EKF_LOCK if one_thread and not concurrent_launches_safe() else nullcontext():
        res = covariance_analysis(job.t_s, job.sat_pos, job.sat_vel, up, uv, ax, a["tracked"],
                                  a["cn0_dbhz"], cfg, sise, loops, phi=job.phi,
                                  state=FilterState(st.Pf[sl], st.Pee[sl], st.Pec[sl],
                                                    st.fixed[sl]))
    return a, {"user_pos_m": up, "user_vel_mps": uv, "user_axes": ax}, res


def _chunk_chain(job: _ChunkJob, ctx: tuple, pool: ThreadPoolExecutor | None,
                 meanwhile=None) -> tuple:
    """`_block_chain` over `stream_threads()` contiguous blocks of users (on `pool`), joined
    along the user axis: ((geometry arrays, user states, EKF outputs) of the whole chunk,
    meanwhile()), `meanwhile` (the next chunk's user tracks) run on this thread while the
    blocks run: the serial work of the next chunk overlaps the parallel work of this one."""
    edges = np.linspace(0, len(job.tracks), stream_threads() + 1).round().astype(int)
    blocks = [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]
    if pool is None or len(blocks) == 1:
        out = _block_chain(job, slice(0, len(job.tracks)), ctx, False)
        return out, meanwhile() if meanwhile else None
    futures = [pool.submit(_block_chain, job, sl, ctx, True) for sl in blocks]
    extra = meanwhile() if meanwhile else None
    parts = [f.result() for f in futures]
    return tuple({k: np.concatenate([p[i][k] for p in parts], axis=1) for k in parts[0][i]}
                 for i in range(3)), extra


class _Collector:
    """Preallocated outputs, filled chunk by chunk at their global indices."""

    def __init__(self):
        self.data: dict[str, np.ndarray] = {}

    def put(self, key, rows, val, n_rows):
        if key not in self.data:
            self.data[key] = np.empty((n_rows,) + val.shape[1:], dtype=val.dtype)
        self.data[key][rows] = val


def run_streamed(loaded: LoadedScenario, progress: bool = False,
                 chunk_epochs: int | None = None, sink=None) -> StreamedRun:
    """The kinematic filter chain of `run_scenario`, chunked over time (see module doc).
    `sink(epochs, tracks, res)`: with the full series, each chunk's precision rows go there
    in time order (precision.nc written as the run advances, `scenario.run._series_sink`)
    instead of being kept; `res` then holds them on the results grid only."""
    sc, f = loaded.model.scenario, loaded.model.filter
    epoch0 = Epoch.from_string(sc.start)
    epochs = Epoch.grid(epoch0, sc.duration_s, f.step_s)
    T, stride = len(epochs), round(sc.step_s / f.step_s)
    names, sat_pos, sat_vel = _satellites(loaded, epochs, epoch0)
    payload, receiver = build_payload(loaded), build_receiver(loaded)
    cfg, sise, loops = filter_config(loaded), sise_model(loaded), tracking_loops(loaded)
    t_s = epochs.elapsed_s(epoch0)
    phi = (None if cfg.error_model == "white"
           else consider_transition(t_s, cfg.error_model, cfg.aod_s, cfg.tau_s))
    U, S = len(loaded.model.users), len(names)
    n = chunk_epochs or chunk_size(U, S)
    state = FilterState.fresh(U, S, phi is not None)
    carry = np.zeros((U, S), dtype=bool)
    full = precision_series(loaded) == "full"
    Tc = len(range(0, T, stride))
    geo, prec, users = _Collector(), _Collector(), None
    chunks = bounds = [(k0, min(k0 + n, T)) for k0 in range(0, T, n)]
    following = dict(zip(bounds[:-1], bounds[1:]))  # each chunk's next one
    if progress and len(chunks) > 1:
        chunks = tqdm(chunks, desc="geometry + filter", unit="chunk")
    ctx = (payload, receiver, cfg, sise, loops)
    pool = ThreadPoolExecutor(stream_threads()) if stream_threads() > 1 else None

    def tracks_of(k0k1):
        return None if k0k1 is None else build_user_tracks(loaded, epochs[slice(*k0k1)], epoch0)

    upcoming = tracks_of(bounds[0])
    try:
        for k0, k1 in chunks:
            ep = epochs[k0:k1]
            tracks, masks = upcoming
            job = _ChunkJob(sat_pos[k0:k1], sat_vel[k0:k1], t_s[k0:k1],
                            None if phi is None else phi[k0:k1], tracks, masks, carry, state)
            (a, ust, res), upcoming = _chunk_chain(
                job, ctx, pool, lambda k=(k0, k1): tracks_of(following.get(k)))
            carry = a["tracked"][-1]
            first = (-k0) % stride  # local index of the first results-grid epoch in the chunk
            sub = {k: v[first::stride] for k, v in a.items()}
            rows = slice((k0 + first) // stride, (k0 + first) // stride + len(sub["visible"]))
            for key, val in sub.items():
                geo.put(key, rows, val, Tc)
            for key, val in ust.items():
                geo.put(key, rows, val[first::stride], Tc)
            for key, val in res.items():
                if full and sink is None:
                    prec.put(key, slice(k0, k1), val, T)
                else:
                    prec.put(key, rows, val[first::stride], Tc)
            if full and sink is not None:
                sink(ep, tracks, res)
            users = users or tracks
    finally:
        if pool is not None:
            pool.shutdown()
    g = geo.data
    coarse = [UserTrack(u.name, u.kind, g["user_pos_m"][:, j], g["user_vel_mps"][:, j],
                        g["user_axes"][:, j], u.is_surface) for j, u in enumerate(users)]
    arrays = {k: g[k] for k in ("visible", "tracked", "elevation_deg", "range_m",
                                "range_rate_mps", "cn0_dbhz")}
    arrays["dop"] = compute_dop(g["los_local"], g["tracked"])
    coarse_epochs = epochs[::stride]
    return StreamedRun(coarse_epochs, names, masks, sat_pos[::stride], sat_vel[::stride],
                       coarse, arrays, prec.data,
                       epochs if full and sink is None else coarse_epochs)
