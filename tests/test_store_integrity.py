"""Stored results are verified, never trusted by name (issue 11 section 4): a result edited in
place, another task's result copied under a task's id, a truncated or unparsable file, a
missing record are each reported in one line and recomputed; the store is locked against a
second run, and the lock dies with the process."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from trade_helpers import write_tiny_study
from typer.testing import CliRunner

from lunanav.cli.main import app
from lunanav.results.datasets import read_netcdf
from lunanav.studies.store import TaskStore
from lunanav.studies.sweeps import run_tasks
from lunanav.studies.task import SweepError, make_task
from lunanav.studies.trade.load import load_study
from lunanav.studies.trade.run import run_study
from lunanav.studies.trade.tasks import study_tasks

ROOT = Path(__file__).resolve().parents[1]


def _dataset_task(spec: dict) -> xr.Dataset:
    return xr.Dataset({"range_m": ("i", np.arange(spec["n"], dtype=float) * 1000.0)},
                      attrs={"kind": "test"})


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    """One architecture, one SISE case, two windows (3 tasks); its untouched outputs."""
    d = tmp_path_factory.mktemp("tiny-store")
    path = write_tiny_study(d, orbit_m=(5.0,), architectures=("lcns-5",), lander=False)
    study = load_study(path)
    ref = run_study(study, d / "ref", scheduler="serial", plots=False, report=False)
    return study, d, ref


def _precision_id(out: Path) -> str:
    tasks = json.loads((out / "store" / "manifest.json").read_text())["tasks"]
    return next(t for t, v in tasks.items() if v["label"].endswith("nominal w0"))


def test_the_manifest_and_records_hold_both_hashes(tiny_study):
    study, d, ref = tiny_study
    store = TaskStore(d / "ref" / "store")
    manifest = store.read_manifest()
    assert len(manifest["tasks"]) == 3
    for tid, entry in manifest["tasks"].items():
        path = store.path(tid)
        assert entry["result_sha256"] == _sha256(path) == store.record(tid)["result_sha256"]
        task = next(t for t in study_tasks(study).all() if t.id == tid)
        # sha256 of the canonical {"fn", "spec"} JSON, of which the id is the first 20 digits
        assert entry["inputs_sha256"] == hashlib.sha256(json.dumps(
            {"fn": task.fn_path, "spec": task.spec}, sort_keys=True,
            separators=(",", ":")).encode()).hexdigest()
        assert entry["inputs_sha256"][:20] == tid


def test_a_result_edited_in_place_is_detected_and_recomputed(tiny_study, capsys):
    """Values x0.001 in a stored precision result (id, stamps and attributes kept): the rerun
    says so in one line, recomputes it, and compliance.csv is the untouched run's again."""
    study, d, _ = tiny_study
    out = d / "edited"
    shutil.copytree(d / "ref", out)
    tid = _precision_id(out)
    path = out / "store" / "tasks" / f"{tid}.nc"
    ds = xr.load_dataset(path)
    floats = [v for v in ds.data_vars if ds[v].dtype.kind == "f"]
    assert floats
    for v in floats:
        ds[v] = ds[v] * 0.001
    ds.to_netcdf(path)
    edited = read_netcdf(path)
    assert edited.attrs["lunanav_task_id"] == tid  # the embedded id alone would not tell
    lines: list[str] = []
    run_study(study, out, scheduler="serial", plots=False, report=False, notify=lines.append)
    assert lines == [f"store: tasks/{tid}.nc: result hash mismatch; recomputing"]
    assert (out / "compliance.csv").read_text() == (d / "ref" / "compliance.csv").read_text()
    xr.testing.assert_identical(TaskStore(out / "store").load(tid),
                                TaskStore(d / "ref" / "store").load(tid))
    runs = TaskStore(out / "store").read_manifest()["runs"]
    assert (runs[-1]["computed"], runs[-1]["reused"]) == (1, 2)


def test_a_truncated_result_is_recomputed_and_the_study_completes(tiny_study):
    study, d, _ = tiny_study
    out = d / "truncated"
    shutil.copytree(d / "ref", out)
    tid = _precision_id(out)
    path = out / "store" / "tasks" / f"{tid}.nc"
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    lines: list[str] = []
    run_study(study, out, scheduler="serial", plots=False, report=False, notify=lines.append)
    assert lines == [f"store: tasks/{tid}.nc: result hash mismatch; recomputing"]
    assert (out / "compliance.csv").read_text() == (d / "ref" / "compliance.csv").read_text()


def test_the_cli_reports_a_rejected_result_in_one_line(tiny_study):
    study, d, _ = tiny_study
    out = d / "cli"
    shutil.copytree(d / "ref", out)
    tid = _precision_id(out)
    (out / "store" / "tasks" / f"{tid}.nc").write_bytes(b"\x89HDF\r\n")  # a broken file
    res = CliRunner().invoke(app, ["trade", str(d / "tiny.toml"), "-o", str(out),
                                   "--scheduler", "serial", "--no-plots", "--no-progress"])
    assert res.exit_code == 0, res.output
    assert f"store: tasks/{tid}.nc: result hash mismatch; recomputing" in res.output.splitlines()
    assert "3 tasks (1 computed, 2 reused)" in res.output
    assert (out / "compliance.csv").read_text() == (d / "ref" / "compliance.csv").read_text()


def _two_stored(tmp_path):
    a, b = make_task(_dataset_task, {"n": 3}), make_task(_dataset_task, {"n": 4})
    run_tasks([a, b], tmp_path, scheduler="serial")
    return TaskStore(tmp_path), a, b


def _rerun(store: TaskStore, tasks):
    lines: list[str] = []
    rep = run_tasks(tasks, store.root, scheduler="serial", notify=lines.append)
    return rep, lines


def test_another_tasks_file_under_a_tasks_id_is_detected(tmp_path):
    store, a, b = _two_stored(tmp_path)
    fb = f"tasks/{b.id}.nc"
    # the file alone copied: its hash is not b's
    shutil.copyfile(store.path(a.id), store.path(b.id))
    rep, lines = _rerun(store, [a, b])
    assert lines == [f"store: {fb}: result hash mismatch; recomputing"]
    assert rep.computed == [b.id] and rep.reused == [a.id]
    assert rep.result(b)["range_m"].size == 4
    # file and record copied: the record's inputs are a's
    shutil.copyfile(store.path(a.id), store.path(b.id))
    shutil.copyfile(store.records_dir / f"{a.id}.json", store.records_dir / f"{b.id}.json")
    rep, lines = _rerun(store, [a, b])
    assert lines == [f"store: {fb}: inputs hash mismatch; recomputing"]
    assert rep.result(b)["range_m"].size == 4
    # file copied and b's record made to fit it: the id stamped in the file is a's
    shutil.copyfile(store.path(a.id), store.path(b.id))
    rec = store.record(b.id)
    rec["result_sha256"] = _sha256(store.path(b.id))
    (store.records_dir / f"{b.id}.json").write_text(json.dumps(rec))
    rep, lines = _rerun(store, [a, b])
    assert lines == [f"store: {fb}: embedded task id mismatch; recomputing"]
    np.testing.assert_array_equal(rep.result(b)["range_m"].values, [0.0, 1e3, 2e3, 3e3])
    assert store.computation_counts() == {a.id: 1, b.id: 4}


def test_unparsable_files_and_missing_records_are_recomputed(tmp_path):
    store, a, b = _two_stored(tmp_path)
    d = make_task(dict, {"k": 1})
    run_tasks([d], tmp_path, scheduler="serial")
    # a truncated file whose record was made to fit: the hash passes, parsing does not
    p = store.path(b.id)
    p.write_bytes(p.read_bytes()[:100])
    rec = store.record(b.id)
    rec["result_sha256"] = _sha256(p)
    (store.records_dir / f"{b.id}.json").write_text(json.dumps(rec))
    # a result without its record (say, a store from before the records)
    (store.records_dir / f"{a.id}.json").unlink()
    # a JSON result edited in place
    store.path(d.id).write_text(store.path(d.id).read_text().replace('"k":1', '"k":2'))
    rep, lines = _rerun(store, [a, b, d])
    assert sorted(lines) == sorted([
        f"store: tasks/{a.id}.nc: hash record missing; recomputing",
        f"store: tasks/{b.id}.nc: unreadable file (OSError); recomputing",
        f"store: tasks/{d.id}.json: result hash mismatch; recomputing"])
    assert sorted(rep.computed) == sorted([a.id, b.id, d.id])
    assert rep.result(d) == {"k": 1} and rep.result(b)["range_m"].size == 4
    rep, lines = _rerun(store, [a, b, d])  # all verified now
    assert lines == [] and rep.computed == []


_HOLD = ("import sys, time; from lunanav.studies.store import TaskStore; "
         "lock = TaskStore(sys.argv[1]).lock(); lock.__enter__(); "
         "print('locked', flush=True); time.sleep(120)")


def test_a_second_run_is_refused_while_the_first_holds_the_store(tmp_path):
    """A process holding the store's lock (as a running `lunanav trade` does): the CLI into
    the same folder exits 2 with one line, and run_tasks raises; once the holder is killed
    (SIGKILL: no clean-up runs) the lock is gone and a run proceeds."""
    path = write_tiny_study(tmp_path, orbit_m=(5.0,), architectures=("lcns-5",), lander=False)
    out = tmp_path / "out"
    (out / "store").mkdir(parents=True)
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(out / "store")], cwd=ROOT,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        res = CliRunner().invoke(app, ["trade", str(path), "-o", str(out), "--scheduler",
                                       "serial", "--no-plots", "--no-progress"])
        assert res.exit_code == 2, res.output
        lines = res.output.strip().splitlines()
        assert len(lines) == 1, res.output
        assert lines[0] == (f"error: {out / 'store'}: another lunanav run (pid {holder.pid}) "
                            "is using this store; wait for it to finish or use another "
                            "output folder")
        assert not (out / "store" / "manifest.json").exists()
        with pytest.raises(SweepError, match="another lunanav run"):
            run_tasks([make_task(dict, {"k": 1})], out / "store", scheduler="serial")
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait(timeout=30)
        holder.stdout.close()
    assert holder.returncode == -signal.SIGKILL
    assert (out / "store" / "lock").stat().st_mode & 0o777 == 0o600  # no other account's
    # the file stays; the lock does not
    rep = run_tasks([make_task(dict, {"k": 1})], out / "store", scheduler="serial")
    assert len(rep.computed) == 1


def test_the_lock_is_reentrant_in_a_process_and_released_after(tmp_path):
    store = TaskStore(tmp_path)
    with store.lock():
        with TaskStore(tmp_path).lock():  # run_study holds it around run_tasks
            pass
        check = subprocess.run([sys.executable, "-c", _HOLD.replace("time.sleep(120)", ""),
                                str(tmp_path)], cwd=ROOT, capture_output=True, text=True)
        assert check.returncode == 1 and "another lunanav run" in check.stderr
    check = subprocess.run([sys.executable, "-c", _HOLD.replace("time.sleep(120)", ""),
                            str(tmp_path)], cwd=ROOT, capture_output=True, text=True)
    assert check.returncode == 0 and check.stdout.strip() == "locked", check.stderr


def test_run_study_holds_the_lock_through_the_outputs(tmp_path, monkeypatch):
    """The lock covers the whole trade run, outputs included: a second process trying to
    lock the store while the datasets are being assembled is refused."""
    import lunanav.studies.trade.run as trade

    path = write_tiny_study(tmp_path, orbit_m=(5.0,), architectures=("lcns-5",), lander=False)
    out = tmp_path / "out"
    seen: list[subprocess.CompletedProcess] = []
    real = trade.assemble

    def assemble_and_probe(*args, **kwargs):
        seen.append(subprocess.run([sys.executable, "-c", _HOLD.replace("time.sleep(120)", ""),
                                    str(out / "store")], cwd=ROOT, capture_output=True,
                                   text=True))
        return real(*args, **kwargs)

    monkeypatch.setattr(trade, "assemble", assemble_and_probe)
    run_study(load_study(path), out, scheduler="serial", plots=False, report=False)
    assert len(seen) == 1 and seen[0].returncode == 1
    assert f"another lunanav run (pid {os.getpid()})" in seen[0].stderr


def test_results_of_other_code_are_recomputed(tmp_path):
    """A record naming another build (another version or other sources), or none (a store
    from before records named the code), is not reused."""
    from lunanav.core.version import code_identity, code_sha256

    store, a, b = _two_stored(tmp_path)
    assert store.record(a.id)["code"] == code_identity()
    assert len(code_sha256()) == 64 and f"(code {code_sha256()[:12]})" in code_identity()
    rec = store.record(a.id)
    rec["code"] = "lunanav 0.0.9 (code 0123456789ab)"
    (store.records_dir / f"{a.id}.json").write_text(json.dumps(rec))
    rec = store.record(b.id)
    del rec["code"]
    (store.records_dir / f"{b.id}.json").write_text(json.dumps(rec))
    rep, lines = _rerun(store, [a, b])
    assert sorted(lines) == sorted([
        f"store: tasks/{a.id}.nc: computed by lunanav 0.0.9 (code 0123456789ab), "
        f"not {code_identity()}; recomputing",
        f"store: tasks/{b.id}.nc: computed by an unnamed build, not {code_identity()}; "
        "recomputing"])
    assert sorted(rep.computed) == sorted([a.id, b.id])
    rep, lines = _rerun(store, [a, b])  # recorded with this code now
    assert lines == [] and rep.computed == []


def test_code_sha256_changes_with_the_sources(tmp_path, monkeypatch):
    """The hash covers every source file's path and bytes (a copy of the package with one
    byte changed hashes differently; an identical copy the same)."""
    import shutil

    from lunanav.core import version

    src = version._PACKAGE_DIR
    copy = tmp_path / "lunanav"
    shutil.copytree(src, copy, ignore=shutil.ignore_patterns("__pycache__", "bundled"))
    version.code_sha256.cache_clear()
    try:
        monkeypatch.setattr(version, "_PACKAGE_DIR", copy)
        same = version.code_sha256()
        version.code_sha256.cache_clear()
        f = copy / "core" / "constants.py"
        f.write_bytes(f.read_bytes() + b"\n")
        changed = version.code_sha256()
    finally:
        version.code_sha256.cache_clear()
    monkeypatch.undo()
    assert same == version.code_sha256()
    assert changed != same
