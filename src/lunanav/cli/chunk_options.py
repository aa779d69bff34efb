"""The options of `lunanav coverage` and `lunanav run` that split a job into chunks on a Dask
cluster (`--scheduler`, as `lunanav trade`; lunanav.studies.coverage_chunks / run_chunks).

Without `--scheduler` none of them applies and the command runs in one process, as before.
Light on purpose (typer only): `lunanav --help` imports it.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import typer

from lunanav.core.errors import LunanavError


def scheduler_option():
    return typer.Option(
        None, "--scheduler", help="split into chunks on Dask: local (in-process cluster), "
        "serial, or a scheduler address tls://host:port (tcp://host:port with --insecure); "
        "the chunks are kept in DIR/store, so a rerun resumes")


def workers_option():
    return typer.Option(2, "--workers", min=1, max=256,
                        help="--scheduler local: worker processes (1 .. 256)")


def chunks_option():
    return typer.Option(None, "--chunks", min=1, help="--scheduler: number of chunks "
                        "(default: sized to a worker's memory, >= 2 per worker)")


def worker_memory_option():
    return typer.Option(None, "--worker-memory-gb", help="--scheduler: a worker's memory "
                        "limit for the chunk plan (default: local, this machine's / workers; "
                        "an address, 4 GB)")


def resume_option():
    return typer.Option(True, "--resume/--no-resume",
                        help="--scheduler: reuse the verified chunks in DIR/store")


def tls_ca_option():
    return typer.Option(None, "--tls-ca-file", help="CA certificate of an external tls:// "
                        "cluster")


def tls_cert_option():
    return typer.Option(None, "--tls-cert", help="this client's certificate (tls:// cluster)")


def tls_key_option():
    return typer.Option(None, "--tls-key", help="this client's private key (unless in "
                        "--tls-cert)")


def insecure_option():
    return typer.Option(False, "--insecure", help="accept a plain tcp:// scheduler (no "
                        "encryption or authentication)")


@dataclass(frozen=True)
class Split:
    """The parsed options, handed to the API function."""

    scheduler: str | None
    workers: int
    chunks: int | None
    chunk_size: int | None
    worker_memory_gb: float | None
    resume: bool
    tls_ca_file: Path | None
    tls_cert: Path | None
    tls_key: Path | None
    insecure: bool

    def check(self, size_option: str) -> Split:
        """LunanavError when a chunk or cluster option is given without --scheduler."""
        if self.scheduler is None:
            given = [o for o, v in (("--chunks", self.chunks), (size_option, self.chunk_size),
                                    ("--worker-memory-gb", self.worker_memory_gb),
                                    ("--tls-ca-file", self.tls_ca_file),
                                    ("--tls-cert", self.tls_cert), ("--tls-key", self.tls_key))
                     if v is not None]
            given += ["--insecure"] if self.insecure else []
            given += ["--no-resume"] if not self.resume else []
            given += ["--workers"] if self.workers != 2 else []
            if given:
                raise LunanavError(f"{given[0]}: only with --scheduler (allowed: --scheduler "
                                   "local|serial|tls://HOST:PORT)")
        return self

    def keywords(self) -> dict:
        """The API keywords (lunanav.api.coverage / run); the cluster built on first use."""
        from lunanav.studies.sweeps import ClusterOptions  # the library on first use

        return {"scheduler": self.scheduler, "workers": self.workers, "chunks": self.chunks,
                "worker_memory_gb": self.worker_memory_gb, "resume": self.resume,
                "cluster": ClusterOptions(tls_ca_file=self.tls_ca_file, tls_cert=self.tls_cert,
                                          tls_key=self.tls_key, insecure=self.insecure)}


def print_counts(console, counts: dict | None) -> None:
    """One line: the chunks computed and reused, where."""
    if counts:
        console.print(f"{counts['tasks']} chunks ({counts['computed']} computed, "
                      f"{counts['reused']} reused) on {counts['scheduler']} with "
                      f"{counts['workers']} worker(s): {counts['wall_s']:.1f} s wall, "
                      f"{counts['compute_s']:.1f} s in the tasks", highlight=False)


@contextmanager
def interrupted(console, out: Path, scheduler: str | None):
    """Ctrl-C during a --scheduler run: one line (the chunks kept), exit code 130; without
    --scheduler nothing changes."""
    try:
        yield
    except KeyboardInterrupt:
        if scheduler is None:
            raise
        tasks = out / "store" / "tasks"
        kept = len(list(tasks.glob("*"))) if tasks.is_dir() else 0
        console.print(f"interrupted: {kept} finished chunk(s) kept in {out / 'store'}; rerun "
                      "the same command to resume", highlight=False)
        raise typer.Exit(130) from None
