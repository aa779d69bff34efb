"""The streamed chain on several threads (issue 15, target 2): per-user blocks of the chain and
precision.nc written on one writer thread give the one-thread run's files bit for bit."""

from __future__ import annotations

import threading

import numba
import numpy as np
import pytest
import xarray as xr
from test_stream import _assert_same, _assert_same_file, _loaded

from lunanav.results import series_file
from lunanav.results.series_file import SeriesWriter, WriterThread
from lunanav.scenario import run as run_mod
from lunanav.scenario import stream as stream_mod

needs_two = pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2,
                               reason="numba has a single thread here")


def _run_on(threads, loaded, path, chunk_epochs=97):
    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        return run_mod._run_streamed(loaded, False, chunk_epochs=chunk_epochs,
                                     precision_path=path)
    finally:
        numba.set_num_threads(before)


@needs_two
@pytest.mark.parametrize("error_model", ["white", "gauss-markov"])
def test_file_on_two_threads_equals_one(tmp_path, error_model):
    """precision.nc and results.nc of the stream on 2 threads (user blocks of the chain, the
    writer thread) and on 1 (everything inline): the same file content, bit for bit."""
    loaded = _loaded(tmp_path, error_model, acquisition=33.0)
    one = _run_on(1, loaded, tmp_path / "a" / "precision.nc")
    two = _run_on(2, loaded, tmp_path / "b" / "precision.nc")
    _assert_same_file(one.precision_file, two.precision_file)
    for key in one.results.data_vars:  # bit for bit, not to a tolerance
        np.testing.assert_array_equal(one.results[key].values, two.results[key].values,
                                      err_msg=key)
    _assert_same(one.results, two.results)


@needs_two
def test_block_chain_uses_both_threads(tmp_path, monkeypatch):
    """With 2 threads every chunk's EKF runs once per block of users, on two threads, each
    with numba's thread count 1; with 1 thread once per chunk on the caller's thread."""
    loaded = _loaded(tmp_path)
    seen = []
    real = stream_mod.covariance_analysis

    def spy(*args, **kwargs):
        seen.append((threading.get_ident(), args[3].shape[1], numba.get_num_threads()))
        return real(*args, **kwargs)

    monkeypatch.setattr(stream_mod, "covariance_analysis", spy)
    _run_on(2, loaded, tmp_path / "b" / "precision.nc", chunk_epochs=1000)
    assert sorted(u for _, u, _ in seen) == [1, 1, 2, 2]  # 3 users: blocks of 1 and 2
    assert {n for _, _, n in seen} == {1}
    seen.clear()
    _run_on(1, loaded, tmp_path / "a" / "precision.nc", chunk_epochs=1000)
    assert [(t, u) for t, u, _ in seen] == [(threading.get_ident(), 3)] * 2


@needs_two
def test_error_in_the_writer_thread_leaves_no_file(tmp_path, monkeypatch):
    """An exception while the writer thread builds the second slice: raised by the run, the
    writer thread stopped, no precision.nc and no temporary file."""
    loaded = _loaded(tmp_path)
    calls = {"n": 0, "threads": set()}
    real = run_mod.precision_dataset

    def failing(*args, **kwargs):
        calls["n"] += 1
        calls["threads"].add(threading.current_thread().name)
        if calls["n"] == 2:
            raise RuntimeError("injected in the writer")
        return real(*args, **kwargs)

    monkeypatch.setattr(run_mod, "precision_dataset", failing)
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="injected in the writer"):
        _run_on(2, loaded, out / "precision.nc", chunk_epochs=200)
    assert calls["threads"] == {"lunanav-series-writer"}
    assert list(out.iterdir()) == []
    assert not [t for t in threading.enumerate() if t.name == "lunanav-series-writer"]


def test_writer_thread_order_errors_and_inline():
    """Jobs run in submission order on one other thread; the first error is re-raised by
    `close` (and by the next `submit`) and the jobs after it are skipped; inline runs each
    job at once on the caller's thread."""
    done, where = [], set()

    def job(i):
        where.add(threading.get_ident())
        if i == 3:
            raise ValueError("job 3")
        done.append(i)

    w = WriterThread(depth=1)
    for i in range(3):
        w.submit(job, i)
    w.close()
    assert done == [0, 1, 2] and threading.get_ident() not in where
    w = WriterThread(depth=2)
    for i in (3, 4):
        w.submit(job, i)
    with pytest.raises(ValueError, match="job 3"):
        w.close()
    assert done == [0, 1, 2]  # job 4 skipped after job 3 failed
    with pytest.raises(ValueError, match="job 3"):
        w.submit(job, 5)
    done.clear()
    where.clear()
    w = WriterThread(inline=True)
    w.submit(job, 7)
    assert done == [7] and where == {threading.get_ident()}  # already run
    w.close()


def test_bands_are_deflated_as_they_fill(tmp_path, monkeypatch):
    """Each full band goes to disk deflated when it fills, not at close (netCDF-C kept a
    new variable's chunks in memory until close in the session that created it): after
    the first of two bands of a (60000, 40) series the file holds about half the data."""
    t = np.arange(60000).astype("datetime64[s]").astype("datetime64[ns]")
    rng = np.random.default_rng(5)
    vals = np.cumsum(rng.normal(size=(60000, 40)), axis=0)
    ds = xr.Dataset({"x_m": (("time", "user"), vals, {"units": "m"})},
                    coords={"time": t, "user": [f"u{i}" for i in range(40)]})
    writer = SeriesWriter(tmp_path / "p.nc", t)
    writer.write(ds.isel(time=slice(0, 10)))
    rows = writer.bands["x_m"].rows
    assert 10 < rows < 60000  # two bands
    size0 = writer.path.stat().st_size
    writer.write(ds.isel(time=slice(10, rows)))  # the first band is full
    size1 = writer.path.stat().st_size
    writer.write(ds.isel(time=slice(rows, 60000)))
    size2 = writer.finish().stat().st_size
    # the deflated first band (cumulative random walk: compresses to well under raw size)
    assert size1 - size0 > 0.3 * (size2 - size0)
    got = xr.load_dataset(writer.path, engine="netcdf4")
    np.testing.assert_array_equal(got["x_m"].values, vals)
    assert series_file.band_bytes(60000, 40, 8) == rows * 40 * 8
