"""Start-up of the command line: `lunanav --help`, `lunanav validate` and the fixed cost of the
commands that compute (`run`, `coverage`, `trade`) before their first computation.

    python bench/bench_startup.py [--repeats N] [--write] [SRC ...]

For each source tree SRC (default: this checkout's src/; pass two, say a checkout of the
commit before and this one, to compare them in the same run), each command runs in a fresh
interpreter as the `lunanav` console script does (`from lunanav.cli.main import main; main()`),
the trees interleaved, best of N (default 5). Printed per row: CPU time of the child process
(user + system, `resource.getrusage(RUSAGE_CHILDREN)`: the figure that means something on a
loaded machine), its wall time, and the heavy packages it imported.

*Fixed cost* of `run`, `coverage` and `trade`: the command with `--max-memory-gb 1e-9`, so
that the resource preflight refuses it (exit code 2) after everything a real run does before
its first numeric work: imports of the command and of `lunanav.api`, reading, validating and
checking the scenario (for `trade`, every architecture's), the size estimates. A warm numba
cache is not touched by that path (the first kernel call loads it).

`--write` puts the table, with the machine and load average, into the start-up section of
docs/performance.md (between its `bench_startup` markers; `--marker NAME` writes between the
`NAME` markers instead, e.g. `bench_startup_fixed` for the round-2 table of that section).
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import perfdoc  # noqa: E402

REFUSE = ["--max-memory-gb", "1e-9"]  # the preflight refuses: everything before the work
COMMANDS = {
    "--help": (["--help"], 0),
    "validate": (["validate", "lcns-south-pole"], 0),
    "run (fixed cost)": (["run", "lcns-south-pole", "-o", "{tmp}/run", *REFUSE], 2),
    "coverage (fixed cost)": (["coverage", "lcns-south-pole", "-o", "{tmp}/cov", *REFUSE], 2),
    "trade (fixed cost)": (["trade", "lcns-vs-walker24", "-o", "{tmp}/trade", *REFUSE], 2),
}
HEAVY = ("numba", "xarray", "matplotlib", "scipy", "spiceypy", "dask", "distributed",
         "netCDF4", "numpy", "erfa", "pydantic")
PROBE = ("import sys\nfrom lunanav.cli.main import main\n"
         "try:\n    main(sys.argv[1:])\n"
         "except SystemExit as exc:\n    code = exc.code\n"
         "print('HEAVY=' + ','.join(sorted({m.split('.')[0] for m in sys.modules} & set(%r))),"
         " file=sys.stderr)\nsys.exit(code)" % (HEAVY,))
ENTRY = "from lunanav.cli.main import main; main()"  # the console script's code


def _env(src: Path) -> dict:
    return {**os.environ, "PYTHONPATH": str(src), "MPLBACKEND": "Agg", "COLUMNS": "100"}


def _args(args: list[str], tmp: Path) -> list[str]:
    return [a.format(tmp=tmp) for a in args]


def timed(src: Path, args: list[str], expect: int) -> tuple[float, float]:
    """(CPU s, wall s) of one `lunanav ARGS` in a fresh interpreter."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", ENTRY, *args], env=_env(src),
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, check=False)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != expect:
        raise SystemExit(f"{src}: lunanav {' '.join(args)}: exit {done.returncode}, "
                         f"expected {expect}: {done.stderr.decode()[-500:]}")
    return (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime), wall


def heavy_imported(src: Path, args: list[str]) -> str:
    res = subprocess.run([sys.executable, "-c", PROBE, *args], env=_env(src),
                         capture_output=True, text=True, check=False)
    found = [ln[6:] for ln in res.stderr.splitlines() if ln.startswith("HEAVY=")]
    return (found[-1] if found else "?") or "-"


def measure(trees: list[Path], repeats: int, tmp: Path) -> list[tuple]:
    """Rows (tree, command, best CPU s, best wall s, heavy), the trees interleaved."""
    best = {(t, c): [float("inf"), float("inf")] for t in trees for c in COMMANDS}
    for _ in range(repeats):
        for name, (args, expect) in COMMANDS.items():
            for src in trees:
                cpu, wall = timed(src, _args(args, tmp), expect)
                b = best[(src, name)]
                b[0], b[1] = min(b[0], cpu), min(b[1], wall)
    return [(src, name, *best[(src, name)], heavy_imported(src, _args(args, tmp)))
            for src in trees for name, (args, _) in COMMANDS.items()]


def table(rows: list[tuple]) -> str:
    lines = ["| tree | command | CPU s | wall s | heavy packages imported |",
             "|---|---|---|---|---|"]
    for src, name, cpu, wall, heavy in rows:
        lines.append(f"| `{src}` | `{name}` | {cpu:.3f} | {wall:.3f} | {heavy} |")
    return "\n".join(lines)


def main(argv: list[str]) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("trees", nargs="*", type=Path)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--write", action="store_true", help="update docs/performance.md")
    p.add_argument("--marker", default="bench_startup",
                   help="the docs/performance.md markers to write between")
    a = p.parse_args(argv)
    trees = [t.resolve() for t in a.trees] or [Path(__file__).resolve().parents[1] / "src"]
    tmp = Path(os.environ.get("TMPDIR", "/tmp")) / f"bench_startup_{os.getpid()}"
    load0 = os.getloadavg()[0]
    rows = measure(trees, a.repeats, tmp)
    text = table(rows)
    print(text)
    if a.write:
        header = perfdoc.machine_header("bench_startup.py", argv, load0)
        start, end = f"<!-- {a.marker}:start -->", f"<!-- {a.marker}:end -->"
        perfdoc.write_section(start, end, f"{start}\n{header} Best of {a.repeats}, CPU time "
                                          f"= user + system of the child.\n\n{text}\n{end}")


if __name__ == "__main__":
    main(sys.argv[1:])
