"""`lunanav coverage --scheduler` and `lunanav run --scheduler` (lunanav.studies.coverage_chunks,
run_chunks): chunks of grid points / users as sweep tasks on a local two-worker Dask cluster
and serially, against the single-process results (every variable, bit for bit); resume and a
corrupted chunk counted through the store's manifest; the chunk plan against hand numbers;
bad options as one line with exit code 2."""

from __future__ import annotations

import filecmp
import math
import os

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from lunanav.api import coverage, run
from lunanav.api import load_scenario as api_load
from lunanav.cli.main import app as APP
from lunanav.results.datasets import read_netcdf
from lunanav.scenario.load import load_scenario
from lunanav.scenario.preflight import B_CELL, B_SAT_TS, BASE
from lunanav.studies.chunked import WORKER_SHARE, ChunkOptionError
from lunanav.studies.cluster import local_cluster
from lunanav.studies.coverage import CHUNK_BYTES
from lunanav.studies.coverage_chunks import coverage_plan
from lunanav.studies.run_chunks import merge_chunks
from lunanav.studies.store import TaskStore
from lunanav.studies.task import SweepError

runner = CliRunner()
REGION = {"grid_deg": 15.0, "lat_max": -30.0}  # 4 x 24 = 96 cells, south of 30 S
CHUNK_ATTRS = ("chunks", "chunk_points", "chunk_users", "chunk_scheduler")

# names of different lengths, the first chunk's shortest (a merge must not cut the others)
NAMES = ["p", "u1", "rover-with-a-long-name", "u3", "lander-9"]
USERS = "\n".join(f"""
[[users]]
name = "{name}"
kind = "surface"
lat_deg = {lat}
lon_deg = {lon}
""" for name, (lat, lon) in zip(NAMES, [(-89.5, 0.0), (-85.0, 40.0), (-80.0, 120.0),
                                         (-75.0, -60.0), (-70.0, 170.0)], strict=True))
MULTI = f"""
[scenario]
name = "multi-user-split"
start = "2026-06-11T15:00:00 UTC"
duration_s = 3600
step_s = 60

[constellation]
preset = "lcns-5"
elements_frame = "MOON_ME_AT_EPOCH"

[receiver]
tracking_threshold_dbhz = 20.0
acquisition_threshold_dbhz = 20.0
{USERS}
[filter]
step_s = 10.0

[sise]
orbit_m = 15.0
clock_m = 10.0
"""


def assert_same(a, b) -> None:
    """Every variable (and coordinate) equal bit for bit, same dtype and attributes; the
    dataset attributes equal but for the chunk provenance."""
    assert set(a.variables) == set(b.variables)
    for k in a.variables:
        x, y = a[k].values, b[k].values
        assert x.dtype == y.dtype, k
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), k
        assert a[k].attrs.keys() == b[k].attrs.keys(), k
    keys = (set(a.attrs) | set(b.attrs)) - set(CHUNK_ATTRS)
    assert {k for k in keys if str(a.attrs.get(k)) != str(b.attrs.get(k))} == set()


@pytest.fixture(scope="module")
def single_folder(tmp_path_factory):
    """`lunanav coverage` in one process, with its maps and summary."""
    out = tmp_path_factory.mktemp("single") / "out"
    return coverage("lcns-south-pole", out, plots=True, **REGION), out


@pytest.fixture(scope="module")
def single_coverage(single_folder):
    return single_folder[0].dataset


def test_coverage_on_two_local_workers_equals_single_process(single_coverage, tmp_path):
    lines = []
    res = coverage("lcns-south-pole", tmp_path / "out", plots=False, scheduler="local",
                   workers=2, chunks=4, notify=lines.append, **REGION)
    assert res.chunks["tasks"] == 4 and res.chunks["computed"] == 4
    assert res.chunks["scheduler"] == "local" and res.chunks["workers"] == 2
    assert lines[0].startswith("plan: 96 grid points in 4 chunk(s) of <= 24")
    assert_same(single_coverage, res.dataset)
    assert_same(single_coverage, read_netcdf(tmp_path / "out" / "coverage.nc"))
    assert res.dataset.attrs["chunks"] == 4
    # the workers' NUMBA_NUM_THREADS does not stay in this process's environment (distributed's
    # nanny writes it into os.environ; numba would refuse the change at its next config reload)
    assert "NUMBA_NUM_THREADS" not in os.environ


def test_coverage_resume_recomputes_only_the_missing_and_corrupted_chunks(single_coverage,
                                                                          tmp_path):
    out = tmp_path / "out"
    first = coverage("lcns-south-pole", out, plots=False, scheduler="serial", chunks=6,
                     **REGION)
    assert first.chunks["computed"] == 6
    store = TaskStore(out / "store")
    ids = sorted(store.done_ids())
    assert len(ids) == 6
    store.discard(ids[0])  # as if killed before this chunk was written
    nc = store.path(ids[1])  # a chunk changed on disk: its hash no longer matches its record
    raw = bytearray(nc.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    nc.write_bytes(bytes(raw))
    lines = []
    again = coverage("lcns-south-pole", out, plots=False, scheduler="serial", chunks=6,
                     notify=lines.append, **REGION)
    assert (again.chunks["computed"], again.chunks["reused"]) == (2, 4)
    last = store.read_manifest()["runs"][-1]
    assert (last["computed"], last["reused"], last["finished"]) == (2, 4, True)
    assert any(f"tasks/{ids[1]}.nc: result hash mismatch; recomputing" in x for x in lines)
    assert_same(single_coverage, again.dataset)
    # a third run reuses everything
    third = coverage("lcns-south-pole", out, plots=False, scheduler="serial", chunks=6,
                     **REGION)
    assert (third.chunks["computed"], third.chunks["reused"]) == (0, 6)


def test_coverage_cli_scheduler_writes_the_same_files(single_folder, tmp_path):
    """coverage.nc, the summary and the four maps as the single-process run's (bytes)."""
    single, single_out = single_folder
    out = tmp_path / "out"
    res = runner.invoke(APP, ["coverage", "lcns-south-pole", "-o", str(out), "--grid-deg",
                              "15", "--lat-max", "-30", "--scheduler", "serial",
                              "--chunk-points", "40"])
    assert res.exit_code == 0, res.output
    assert "3 chunks (3 computed, 0 reused) on serial" in res.output
    assert_same(single.dataset, read_netcdf(out / "coverage.nc"))
    names = [p.name for p in single_out.iterdir() if p.suffix in (".json", ".png")
             and p.name != "manifest.json"]
    assert len(names) == 5
    for name in names:
        assert filecmp.cmp(single_out / name, out / name, shallow=False), name
    again = runner.invoke(APP, ["coverage", "lcns-south-pole", "-o", str(out), "--grid-deg",
                                "15", "--lat-max", "-30", "--scheduler", "serial",
                                "--chunk-points", "40", "--no-plots"])
    assert again.exit_code == 0, again.output
    assert "3 chunks (0 computed, 3 reused)" in again.output


@pytest.fixture(scope="module")
def multi(tmp_path_factory):
    d = tmp_path_factory.mktemp("multi")
    path = d / "multi.toml"
    path.write_text(MULTI, encoding="utf-8")
    run(str(path), d / "single", plots="none")
    return path, d / "single"


def test_run_users_on_two_local_workers_equal_single_process(multi, tmp_path):
    path, single = multi
    res = run(str(path), tmp_path / "out", plots="none", scheduler="local", workers=2,
              chunks=3)
    assert (res.chunks["tasks"], res.chunks["computed"], res.chunks["chunk_size"]) == (3, 3, 2)
    for name in ("results.nc", "precision.nc"):
        assert_same(read_netcdf(single / name), read_netcdf(tmp_path / "out" / name))
    for name in ("summary.csv", "precision_summary.csv", "compliance.csv", "scenario.toml"):
        assert filecmp.cmp(single / name, tmp_path / "out" / name, shallow=False), name
    assert list(res.results["user"].values) == NAMES == list(res.precision["user"].values)


def test_run_resume_counts_via_the_manifest(multi, tmp_path):
    path, single = multi
    out = tmp_path / "out"
    run(str(path), out, plots="none", scheduler="serial", chunk_users=1)
    store = TaskStore(out / "store")
    ids = sorted(store.done_ids())
    for tid in ids[:2]:
        store.discard(tid)
    again = run(str(path), out, plots="none", scheduler="serial", chunk_users=1)
    last = store.read_manifest()["runs"][-1]
    assert (last["tasks"], last["computed"], last["reused"]) == (5, 2, 3)
    assert again.chunks["computed"] == 2
    assert_same(read_netcdf(single / "precision.nc"), read_netcdf(out / "precision.nc"))
    # a chunk's id holds its own users only: moving the last user recomputes its chunk alone
    moved = tmp_path / "moved.toml"
    moved.write_text(MULTI.replace("lat_deg = -70.0", "lat_deg = -71.0"), encoding="utf-8")
    first = run(str(moved), tmp_path / "m", plots="none", scheduler="serial", chunk_users=1)
    assert first.chunks["computed"] == 5
    moved.write_text(MULTI, encoding="utf-8")
    back = run(str(moved), tmp_path / "m", plots="none", scheduler="serial", chunk_users=1)
    assert (back.chunks["computed"], back.chunks["reused"]) == (1, 4)


def test_plan_of_a_005_degree_global_grid_fits_a_worker():
    """25.9 M cells: a chunk = BASE + states + the kernel's CHUNK_BYTES + B_CELL per point,
    within WORKER_SHARE of an 8 GB worker; at least 2 chunks per worker."""
    loaded = load_scenario("lcns-south-pole")
    plan = coverage_plan(loaded, 0.05, (-90.0, 90.0, -180.0, 180.0), "local", 2,
                         worker_memory_gb=8.0)
    assert plan.n_items == 3600 * 7200 == 25_920_000
    fixed = 1441 * 5 * B_SAT_TS + CHUNK_BYTES
    most = int((8e9 * WORKER_SHARE - BASE - fixed) // B_CELL)
    assert plan.size == min(most, math.ceil(25_920_000 / 4))
    assert plan.n_chunks == math.ceil(25_920_000 / plan.size)
    assert plan.chunk_bytes == pytest.approx(BASE + fixed + plan.size * B_CELL)
    assert plan.chunk_bytes <= 8e9 * WORKER_SHARE
    assert plan.merge_bytes == pytest.approx(25_920_000 * B_CELL)
    with pytest.raises(ChunkOptionError, match="--chunk-points 25920000: a chunk of"):
        coverage_plan(loaded, 0.05, (-90.0, 90.0, -180.0, 180.0), "local", 2,
                      chunk_points=25_920_000, worker_memory_gb=8.0)


@pytest.mark.parametrize("args, message", [
    (["coverage", "lcns-south-pole", "--chunks", "4"], "--chunks: only with --scheduler"),
    (["coverage", "lcns-south-pole", "--scheduler", "serial", "--chunks", "2",
      "--chunk-points", "10"], "--chunks and --chunk-points: give one of them"),
    (["coverage", "lcns-south-pole", "--scheduler", "serial", "--terrain"],
     "--terrain and --scheduler"),
    (["coverage", "lcns-south-pole", "--scheduler", "tcp://127.0.0.1:1"],
     "plain tcp:// scheduler"),
    (["coverage", "lcns-south-pole", "--scheduler", "serial", "--worker-memory-gb", "-1"],
     "--worker-memory-gb: -1 is out of range"),
    (["coverage", "lcns-south-pole", "--scheduler", "local", "--workers", "0"], "--workers"),
    (["run", "lcns-llo-dynamic", "--scheduler", "serial"], "dynamic filter groups users"),
    (["run", "lcns-landing-fusion", "--scheduler", "serial"], "--scheduler: "),
    (["run", "lcns-llo", "--scheduler", "serial", "--chunks", "2"],
     "--chunks 2: out of range (allowed: 1 to 1"),
    (["run", "lcns-llo", "--scheduler", "serial", "--tdm"], "--tdm"),
])
def test_bad_options_are_one_line_exit_2(args, message, tmp_path):
    res = runner.invoke(APP, [*args, "-o", str(tmp_path / "o")])
    assert res.exit_code == 2, res.output
    lines = [x for x in res.output.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], res.output
    assert not (tmp_path / "o").exists()


def test_run_split_recomputes_the_run_wide_received_power_shares(tmp_path):
    """lsis-afs-south-pole (a received-power window: fractions over all (t, u, s)) with four
    users, one per chunk: the shares are recomputed from the merged masks, equal to the
    single-process run's, as is every variable."""
    users = [{"name": f"u{i}", "kind": "surface", "lat_deg": -89.5 + 3 * i,
              "lon_deg": 30.0 * i} for i in range(4)]
    sc = api_load("lsis-afs-south-pole", {"users": users, "scenario.duration_s": 1800.0,
                                      "filter.monte_carlo_runs": 0})
    run(sc, tmp_path / "a", plots="none")
    b = run(sc, tmp_path / "b", plots="none", scheduler="serial", chunk_users=1)
    assert b.chunks["tasks"] == 4
    a_res = read_netcdf(tmp_path / "a" / "results.nc")
    assert "received_power_fraction_below" in a_res.attrs
    assert_same(a_res, read_netcdf(tmp_path / "b" / "results.nc"))
    assert_same(read_netcdf(tmp_path / "a" / "precision.nc"),
                read_netcdf(tmp_path / "b" / "precision.nc"))


def test_merge_refuses_chunks_that_disagree_outside_the_user_dimension():
    """An attribute, or a variable without a user dimension, that differs between chunks
    means the users were not independent: one line, no merged file."""
    def part(users, attr, sat):
        return xr.Dataset({"pdop": (("time", "user"), np.ones((2, len(users)))),
                           "sat_pos_m": (("time", "satellite"), np.full((2, 1), sat))},
                          coords={"user": users}, attrs={"x": attr})

    loaded = load_scenario("lcns-south-pole")
    ok = merge_chunks(loaded, [part(["a"], 1.0, 0.0), part(["b"], 1.0, 0.0)])
    assert list(ok.results["user"].values) == ["a", "b"] and ok.precision is None
    with pytest.raises(SweepError, match="attribute 'x' differs between user chunks 0 and 1"):
        merge_chunks(loaded, [part(["a"], 1.0, 0.0), part(["b"], 2.0, 0.0)])
    with pytest.raises(SweepError, match="the user chunks do not merge"):
        merge_chunks(loaded, [part(["a"], 1.0, 0.0), part(["b"], 1.0, 1.0)])


def test_coverage_cli_on_an_external_two_worker_tls_cluster(single_coverage, tmp_path):
    """`lunanav coverage --scheduler tls://... --tls-ca-file --tls-cert --tls-key` on an
    existing two-worker cluster (threads here; the results travel back and this process
    writes the store): the single-process dataset."""
    with local_cluster(2, processes=False) as cluster:
        tls = cluster.security.get_tls_config_for_role("client")
        files = {}
        for name, key in (("ca.pem", "ca_file"), ("cert.pem", "cert"), ("key.pem", "key")):
            (tmp_path / name).write_text(tls[key], encoding="ascii")
            files[key] = str(tmp_path / name)
        res = runner.invoke(APP, [
            "coverage", "lcns-south-pole", "-o", str(tmp_path / "out"), "--grid-deg", "15",
            "--lat-max", "-30", "--no-plots", "--scheduler", cluster.scheduler_address,
            "--chunks", "3", "--tls-ca-file", files["ca_file"], "--tls-cert", files["cert"],
            "--tls-key", files["key"]])
    assert res.exit_code == 0, res.output
    assert f"3 chunks (3 computed, 0 reused) on address {cluster.scheduler_address}" in res.output
    assert_same(single_coverage, read_netcdf(tmp_path / "out" / "coverage.nc"))
