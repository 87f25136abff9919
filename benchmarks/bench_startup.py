"""Start-up: what a user waits for on a typo or a finished table, as a new `selfd-sweep` process.

`--help` and a config error (an unknown table, a bad value) answer before torch or MLflow load;
a rerun of a finished smoke table (Table 1, 8 cells) loads them to see every cell FINISHED.
Each is the median wall of REPEATS fresh processes, beside a bare `python -c pass` for scale.
"""
from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.harness import Result

REPEATS = 3
SWEEP = [sys.executable, "-m", "selfd.sweep"]
TABLE = ["+table=architecture", "profile=smoke", "runtime.prepare_workers=1", "runtime.threads=1"]
# the checkout this benchmark is in, not whichever selfd pip installed (a worktree's, another clone's)
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(Path(__file__).parents[1]),
                                                                os.environ.get("PYTHONPATH")])))


def _median_wall(argv: list[str], cwd: Path, code: int) -> float:
    walls = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        done = subprocess.run(argv, cwd=cwd, env=ENV, capture_output=True, text=True, check=False)
        walls.append(time.perf_counter() - start)
        if done.returncode != code:
            raise RuntimeError(f"{' '.join(argv[2:])}: exit {done.returncode}, expected {code}: {done.stderr[-500:]}")
    return statistics.median(walls)


def run() -> list[Result]:
    with tempfile.TemporaryDirectory() as tmp:
        cwd = Path(tmp)
        python = _median_wall([sys.executable, "-c", "pass"], cwd, 0)
        note = f"median of {REPEATS} processes; python -c pass: {python:.2f} s"
        results = [
            Result("--help", _median_wall([*SWEEP, "--help"], cwd, 0), "s", "<= 1", note),
            Result("unknown table", _median_wall([*SWEEP, "+table=no_such"], cwd, 2), "s", "<= 1", note),
            Result("bad value (data.seed=abc)", _median_wall([*SWEEP, *TABLE, "data.seed=abc"], cwd, 2), "s",
                   "<= 1", note)]
        subprocess.run([*SWEEP, *TABLE], cwd=cwd, env=ENV, capture_output=True, check=True)  # the table, finished
        results.append(Result("rerun of a finished smoke table", _median_wall([*SWEEP, *TABLE], cwd, 0), "s",
                              "<= 4", note + "; Table 1, 8 cells, all FINISHED"))
    return results
