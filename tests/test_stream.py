"""The streamed 1 Hz chain (lunanav.scenario.stream) against the unchunked one (issue 15)."""

from __future__ import annotations

import numba
import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from lunanav.cli.main import app
from lunanav.core.errors import ScenarioError
from lunanav.results import series_file
from lunanav.results.datasets import (
    netcdf_ready,
    precision_summary,
    read_netcdf,
    rows_to_csv,
    write_netcdf,
)
from lunanav.results.series_file import (
    SeriesWriter,
    band_bytes,
    by_user_blocks,
    open_series,
    user_blocks,
)
from lunanav.results.summary_plots import precision_summaries
from lunanav.scenario import run as run_mod
from lunanav.scenario import stream as stream_mod
from lunanav.scenario.load import bundled_scenarios, load_scenario
from lunanav.scenario.stream import chunk_size, streamable, tracked_mask_carry
from lunanav.signal.tracking import tracked_mask

SP = bundled_scenarios()["lcns-south-pole"]


def _loaded(tmp_path, error_model="white", init="initial_sigma", series="full",
            acquisition=33.0):
    """lcns-south-pole for 31 min (a grid of 1861 epochs at 1 Hz, 32 at 60 s) with three
    surface users, acquisition above tracking (hysteresis), and the given filter."""
    head = SP.read_text(encoding="utf-8").split("[[users]]")[0]
    head = head.replace("duration_s = 86400", "duration_s = 1860").replace(
        "acquisition_threshold_dbhz = 30.0", f"acquisition_threshold_dbhz = {acquisition}")
    users = "".join(f'[[users]]\nname = "u{i}"\nkind = "surface"\nlat_deg = {la}\n'
                    f"lon_deg = {lo}\nheight_m = 0.0\n\n"
                    for i, (la, lo) in enumerate([(-89.5, 0.0), (-85.0, 40.0), (-80.0, -120.0)]))
    tail = (f'[filter]\nstep_s = 1.0\nerror_model = "{error_model}"\ninit = "{init}"\n'
            "aod_s = 300.0\ntau_s = 200.0\n\n[sise]\norbit_m = 15.0\norbit_rate_mps = 0.15\n"
            "clock_m = 10.0\nclock_drift_mps = 0.1\n\n"
            f'[output]\nprecision_series = "{series}"\n')
    path = tmp_path / "s.toml"
    text = head + users + tail
    path.write_text(text, encoding="utf-8")
    return load_scenario(path)


def _unchunked(loaded, monkeypatch):
    with monkeypatch.context() as m:
        m.setattr(run_mod, "streamable", lambda _loaded: False)
        return run_mod.run_scenario(loaded)


def _assert_same(a, b, skip_attrs=()):
    assert set(a.data_vars) == set(b.data_vars)
    for key in a.data_vars:
        x, y = a[key].values, b[key].values
        assert x.dtype == y.dtype and x.shape == y.shape, key
        if x.dtype.kind == "f":  # identical to 1e-12 relative (NaN where NaN)
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=0.0, err_msg=key)
        else:
            np.testing.assert_array_equal(x, y, err_msg=key)
        assert a[key].attrs == b[key].attrs, key
    for key in a.coords:
        np.testing.assert_array_equal(a[key].values, b[key].values, err_msg=key)
    drop = set(skip_attrs)
    assert ({k: v for k, v in a.attrs.items() if k not in drop}
            == {k: v for k, v in b.attrs.items() if k not in drop})


@pytest.mark.parametrize(("error_model", "init"), [("white", "initial_sigma"),
                                                   ("bias", "initial_sigma"),
                                                   ("gauss-markov", "wls")])
def test_streamed_equals_unchunked(tmp_path, monkeypatch, error_model, init):
    """Chunks of 97 filter epochs (divides neither the 1861-epoch grid nor the stride of 60):
    results.nc and precision.nc variables equal the unchunked chain's."""
    loaded = _loaded(tmp_path, error_model, init)
    assert streamable(loaded)
    ref = _unchunked(loaded, monkeypatch)
    got = run_mod._run_streamed(loaded, False, chunk_epochs=97)
    _assert_same(got.results, ref.results)
    _assert_same(got.precision, ref.precision, skip_attrs=("precision_series",))
    assert got.precision.attrs["precision_series"] == "full"
    # the run exercised the filter: a fix, updates, and NaN before the first fix
    fixed = ref.precision["fixed"].values
    assert fixed.any() and not fixed.all()
    # and run_scenario takes the streamed path by default
    _assert_same(run_mod.run_scenario(loaded).precision, ref.precision,
                 skip_attrs=("precision_series",))


def test_decimated_is_the_full_series_on_the_results_grid(tmp_path, monkeypatch):
    full = run_mod._run_streamed(_loaded(tmp_path, "bias"), False, chunk_epochs=250)
    dec = run_mod._run_streamed(_loaded(tmp_path, "bias", series="decimated"), False,
                                chunk_epochs=250)
    assert dec.precision.sizes["time"] == dec.results.sizes["time"] == 32
    assert full.precision.sizes["time"] == 1861
    _assert_same(dec.precision, full.precision.isel(time=slice(None, None, 60)),
                 skip_attrs=("precision_series", "precision_step_s"))
    assert dec.precision.attrs["precision_step_s"] == 60.0
    assert "precision_step_s" not in full.precision.attrs
    _assert_same(dec.results, full.results, skip_attrs=("scenario_toml",))
    assert dec.precision.attrs["precision_series"] == "decimated"


def test_tracked_mask_carry_equals_one_pass():
    """Hysteresis (acquisition 33 > tracking 30 dB-Hz) carried over uneven chunks equals the
    whole-series mask, on random C/N0 around the thresholds with NaN (not visible) epochs."""
    rng = np.random.default_rng(7)
    cn0 = rng.normal(31.5, 2.5, size=(500, 4, 3))
    vis = rng.random((500, 4, 3)) > 0.05
    cn0[~vis] = np.nan
    ref = tracked_mask(cn0, vis, 30.0, 33.0)
    carry = np.zeros((4, 3), dtype=bool)
    parts = []
    for k0, k1 in [(0, 1), (1, 37), (37, 38), (38, 300), (300, 500)]:
        parts.append(tracked_mask_carry(cn0[k0:k1], vis[k0:k1], 30.0, 33.0, carry))
        carry = parts[-1][-1]
    np.testing.assert_array_equal(np.concatenate(parts), ref)
    assert ref.any() and (ref != (vis & (cn0 >= 30.0))).any()  # hysteresis mattered


def test_chunk_size_bounds():
    assert chunk_size(1, 5) == 4096
    assert chunk_size(100, 5) == 1000
    assert chunk_size(100_000, 24) == 64


def test_output_key_is_checked(tmp_path):
    with pytest.raises(ScenarioError, match="precision_series"):
        _loaded(tmp_path, series="hourly")


def test_cli_run_writes_the_decimated_series(tmp_path):
    """`lunanav run` end to end: precision.nc on the results grid, its attributes saying so."""
    _loaded(tmp_path, "white", series="decimated")
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["run", str(tmp_path / "s.toml"), "-o", str(out),
                                 "--no-progress", "--no-plots"])
    assert r.exit_code == 0, r.output
    with xr.open_dataset(out / "precision.nc") as prec, xr.open_dataset(out / "results.nc") as ds:
        assert prec.sizes["time"] == ds.sizes["time"] == 32
        assert prec.attrs["precision_series"] == "decimated"
        assert prec.attrs["precision_step_s"] == 60.0 and prec.attrs["filter_step_s"] == 1.0
        np.testing.assert_array_equal(prec["pos_h_3sigma_m"].values, ds["pos_h_3sigma_m"].values)


def test_bundled_landing_streamed_equals_unchunked(monkeypatch):
    """The bundled lcns-landing (a trajectory user, read per chunk) through the streamed chain
    in 89-epoch chunks equals its unchunked run."""
    loaded = load_scenario("lcns-landing")
    assert streamable(loaded)
    ref = _unchunked(loaded, monkeypatch)
    got = run_mod._run_streamed(loaded, False, chunk_epochs=89)
    _assert_same(got.results, ref.results)
    _assert_same(got.precision, ref.precision, skip_attrs=("precision_series",))


def test_one_thread_equals_two(tmp_path):
    """The parallel EKF (prange over users) and the threaded geometry give the same bits on
    one thread as on two."""
    loaded = _loaded(tmp_path, "gauss-markov")
    two = run_mod._run_streamed(loaded, False, chunk_epochs=500)
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        one = run_mod._run_streamed(loaded, False, chunk_epochs=500)
    finally:
        numba.set_num_threads(before)
    for a, b in ((one.results, two.results), (one.precision, two.precision)):
        for key in a.data_vars:
            np.testing.assert_array_equal(a[key].values, b[key].values, err_msg=key)


# ---------------------------------------------------------------------------------------------
# the full series written to precision.nc as the stream advances (lunanav.results.series_file)


def _nc_content(path):
    """Everything a NetCDF file holds but its byte layout: per variable dtype, dims, shape,
    attributes, filters (zlib, level, shuffle), chunk shape and raw values; global attrs."""
    import netCDF4

    with netCDF4.Dataset(path) as nc:
        nc.set_auto_maskandscale(False)
        out = {"attrs": {k: nc.getncattr(k) for k in nc.ncattrs()},
               "dims": {k: len(d) for k, d in nc.dimensions.items()}}
        for name, v in nc.variables.items():
            out[name] = {"dtype": str(v.dtype), "dims": v.dimensions, "shape": v.shape,
                         "attrs": {k: v.getncattr(k) for k in v.ncattrs()},
                         "filters": v.filters(), "chunking": v.chunking(), "values": v[:]}
    return out


def _assert_same_file(a, b):
    x, y = _nc_content(a), _nc_content(b)
    assert x.keys() == y.keys()
    assert x["dims"] == y["dims"]
    assert x["attrs"].keys() == y["attrs"].keys()
    for k in x["attrs"]:
        np.testing.assert_array_equal(x["attrs"][k], y["attrs"][k], err_msg=k)
    for name in set(x) - {"attrs", "dims"}:
        vx, vy = x[name], y[name]
        for key in ("dtype", "dims", "shape", "filters", "chunking"):
            assert vx[key] == vy[key], (name, key)
        assert vx["attrs"].keys() == vy["attrs"].keys(), name
        for k in vx["attrs"]:
            np.testing.assert_array_equal(vx["attrs"][k], vy["attrs"][k], err_msg=(name, k))
        np.testing.assert_array_equal(vx["values"], vy["values"], err_msg=name)  # NaN == NaN


@pytest.mark.parametrize("error_model", ["white", "gauss-markov"])
def test_incremental_file_equals_the_whole_write(tmp_path, monkeypatch, error_model):
    """precision.nc written chunk by chunk (97-epoch chunks) is the file `write_netcdf` writes
    of the whole in-memory series: same variables, dtypes, attributes, compression, chunk
    shapes and values (bit for bit); and its values equal the unchunked chain's (1e-12)."""
    loaded = _loaded(tmp_path, error_model)
    mem = run_mod._run_streamed(loaded, False, chunk_epochs=97)
    write_netcdf(mem.precision, tmp_path / "whole.nc")
    got = run_mod._run_streamed(loaded, False, chunk_epochs=97,
                                precision_path=tmp_path / "out" / "precision.nc")
    assert got.precision_file is not None and got.precision_file.parent == tmp_path / "out"
    assert not (tmp_path / "out" / "precision.nc").exists()  # not under the final name yet
    _assert_same_file(got.precision_file, tmp_path / "whole.nc")
    _assert_same(got.results, mem.results)  # results.nc too (its precision columns)
    ref = _unchunked(loaded, monkeypatch)
    _assert_same(read_netcdf(got.precision_file), ref.precision,
                 skip_attrs=("precision_series", "time_scale"))
    lazy = got.precision  # opened lazily, flags restored as read_netcdf restores them
    assert lazy["pos_3d_3sigma_m"].chunks is not None and lazy["fixed"].dtype == bool
    _assert_same(lazy.load(), read_netcdf(got.precision_file))


def test_interrupted_stream_leaves_no_file(tmp_path, monkeypatch):
    """An exception in the third chunk's filter: no precision.nc and no temporary file."""
    loaded = _loaded(tmp_path)
    calls = {"n": 0}
    real = stream_mod.covariance_analysis

    def failing(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise RuntimeError("injected mid-stream")
        return real(*args, **kwargs)

    monkeypatch.setattr(stream_mod, "covariance_analysis", failing)
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="injected"):
        run_mod._run_streamed(loaded, False, chunk_epochs=200, precision_path=out / "precision.nc")
    # the EKF runs per block of users (one call per block and chunk): the third call is in
    # the second chunk with one block, or in the second chunk's blocks running side by side
    assert calls["n"] >= 3
    assert list(out.iterdir()) == []


def test_cli_run_full_series_from_the_file(tmp_path, monkeypatch):
    """`lunanav run` with the full series: precision.nc (written during the run, moved into
    place) is the whole in-memory write, and the tables equal the in-memory run's."""
    loaded = _loaded(tmp_path, "bias")
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["run", str(tmp_path / "s.toml"), "-o", str(out),
                                 "--no-progress", "--no-plots"])
    assert r.exit_code == 0, r.output
    assert not [p for p in out.iterdir() if p.name.startswith(".precision")]
    # a plain file's permissions (not mkstemp's 0600), as every file lunanav writes
    mode = {name: (out / name).stat().st_mode & 0o777 for name in ("precision.nc", "results.nc")}
    assert mode["precision.nc"] == mode["results.nc"]
    mem = run_mod.run_scenario(loaded)
    write_netcdf(mem.precision, tmp_path / "whole.nc")
    _assert_same_file(out / "precision.nc", tmp_path / "whole.nc")
    want = rows_to_csv(precision_summary(mem.precision, 1860))
    assert (out / "precision_summary.csv").read_text(encoding="utf-8") == want


def test_summary_by_user_blocks_equals_whole(tmp_path, monkeypatch):
    """The precision summary read from a file one chunk of users at a time (chunks of one
    user) equals the in-memory summary exactly."""
    prec = run_mod._run_streamed(_loaded(tmp_path, "bias"), False, chunk_epochs=300).precision
    out, enc = netcdf_ready(prec)
    for name in out.data_vars:
        enc.setdefault(name, {})["chunksizes"] = (500, 1)
    out.to_netcdf(tmp_path / "p.nc", engine="netcdf4", encoding=enc)
    lazy = open_series(tmp_path / "p.nc")
    assert [sl.stop - sl.start for sl in user_blocks(lazy)] == [1, 1, 1]
    got = by_user_blocks(lazy, lambda b: precision_summary(b, 1000))
    assert rows_to_csv(got) == rows_to_csv(precision_summary(prec, 1000))
    # a block-size cap cuts one chunk's users into pieces: still exact
    write_netcdf(prec, tmp_path / "one_chunk.nc")
    one = open_series(tmp_path / "one_chunk.nc")
    monkeypatch.setattr(series_file, "BLOCK_BYTES", 1)
    assert [sl.stop - sl.start for sl in user_blocks(one)] == [1, 1, 1]
    assert rows_to_csv(by_user_blocks(one, lambda b: precision_summary(b, 1000))) == rows_to_csv(
        precision_summary(prec, 1000))
    # the summary figures' statistics, read by blocks of users too (max_points: reduced)
    for a, b in zip(precision_summaries(lazy, max_points=100),
                    precision_summaries(prec, max_points=100), strict=True):
        assert a.title == b.title and a.users == b.users and a.extra == b.extra
        np.testing.assert_array_equal(a.bands, b.bands)
        np.testing.assert_array_equal(a.heat, b.heat)
        assert a.named.keys() == b.named.keys()
        for key in a.named:
            np.testing.assert_array_equal(a.named[key], b.named[key])


@pytest.mark.parametrize(("n_time", "n_user"), [(86401, 100), (86401, 300), (86401, 1000),
                                                (7201, 100), (1861, 3)])
def test_band_bytes_is_netcdf_default_chunking(tmp_path, n_time, n_user):
    """`band_bytes` (the preflight's writer buffer) against the chunks netCDF-C gives."""
    import netCDF4

    with netCDF4.Dataset(tmp_path / "c.nc", "w") as nc:
        nc.createDimension("time", n_time)
        nc.createDimension("user", n_user)
        for dtype in ("f8", "i1"):
            v = nc.createVariable(f"v{dtype}", dtype, ("time", "user"), zlib=True)
            rows = v.chunking()[0]
            assert band_bytes(n_time, n_user, v.dtype.itemsize) == rows * n_user * v.dtype.itemsize


def test_series_writer_over_several_bands(tmp_path):
    """A (60000, 40) series (netCDF-C cuts time into 2 chunk bands) written in 777-row slices
    through SeriesWriter is the file write_netcdf writes of the whole dataset, bit for bit."""
    rng = np.random.default_rng(3)
    n_time, n_user = 60000, 40
    t = np.datetime64("2026-06-11T15:00:00", "ns") + np.arange(n_time) * np.timedelta64(1, "s")
    sigma = np.cumsum(rng.random((n_time, n_user)), axis=0)
    sigma[:50] = np.nan
    whole = xr.Dataset(
        {"pos_3d_3sigma_m": (("time", "user"), sigma, {"units": "m"}),
         "fixed": (("time", "user"), np.isfinite(sigma), {"long_name": "fix"}),
         "n_tracked": (("time", "user"), rng.integers(0, 6, (n_time, n_user)))},
        coords={"time": ("time", t, {"long_name": "UTC"}),
                "user": ("user", [f"u{j}" for j in range(n_user)]),
                "user_phase": ("user", ["surface"] * n_user)},
        attrs={"title": "test", "settle_s": 0.0})
    write_netcdf(whole, tmp_path / "whole.nc")
    writer = SeriesWriter(tmp_path / "out" / "p.nc", t)
    for k0 in range(0, n_time, 777):
        writer.write(whole.isel(time=slice(k0, k0 + 777)))
    assert writer.bands["pos_3d_3sigma_m"].rows == 30000  # two bands
    _assert_same_file(writer.finish(), tmp_path / "whole.nc")


def test_preflight_full_series_not_in_memory():
    """The preflight estimate of a full-series run with an output folder counts the writer's
    bands (series_file.band_bytes), not the whole 1 Hz series; without one, the series."""
    import sys
    import tomllib
    from pathlib import Path

    from lunanav.scenario import preflight
    from lunanav.scenario.schema import Scenario

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    from bench_scale import scenario_text

    m = Scenario.model_validate(tomllib.loads(scenario_text(1000)))
    n_f = 86401
    for s in set(preflight.SERIES_ITEMSIZES):
        assert preflight.series_band_bytes(n_f, 1000, s) == band_bytes(n_f, 1000, s)
    to_file = preflight.total_bytes(preflight.scenario_items(m))
    in_memory = preflight.total_bytes(preflight.scenario_items(m, series_to_file=False))
    series = n_f * 1000 * preflight.B_STREAM_SERIES_TU
    assert in_memory - to_file == pytest.approx(
        series - 1441 * 1000 * preflight.B_STREAM_SERIES_TU
        - preflight.series_writer_bytes(n_f, 1000))
    assert to_file < in_memory / 3  # the series (17 GB for 1,000 users) is not counted


def test_bundled_landing_file_equals_the_whole_write(tmp_path):
    """The bundled lcns-landing (a trajectory user) through the file-backed stream in
    89-epoch chunks: precision.nc as the in-memory stream's whole write, bit for bit."""
    loaded = load_scenario("lcns-landing")
    mem = run_mod._run_streamed(loaded, False, chunk_epochs=89)
    write_netcdf(mem.precision, tmp_path / "whole.nc")
    got = run_mod._run_streamed(loaded, False, chunk_epochs=89,
                                precision_path=tmp_path / "precision.nc")
    _assert_same_file(got.precision_file, tmp_path / "whole.nc")
    _assert_same(got.results, mem.results)
