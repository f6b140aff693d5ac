"""SIGKILL a fit with 2 workers at random points; and two identical multiruns started
together into one sweep directory (issue 15).

Each kill starts ``orientflow`` on a CMA fit with ``fit.num_workers=2`` in a fresh
directory, waits until both worker processes exist, waits a random further time, sends
SIGKILL to the main process only (as the OOM killer or ``kill -9`` would), and then checks:

* orphans: worker processes still alive ``ORPHAN_WAIT_S`` after the kill (they must end on
  their own: the parent cannot stop them);
* complete-looking: the run directory holds a ``result.h5`` (a killed run must leave none;
  ``orientflow-compare`` then lists it as ``incomplete``);
* ``orientflow-compare`` over the directory exits 0.

The sweep check starts two identical ``orientflow -m`` sweeps with the same
``hydra.sweep.dir`` at the same moment and counts the results each one reported against
what is on disk: one must be refused before it writes anything (its directory is claimed),
the other keeps all of its results.

    nice .venv/bin/python benchmarks/kill_fit.py --kills 10 --seed 0    # ~2-4 min
    nice .venv/bin/python benchmarks/kill_fit.py --quick    # 1 kill (delay <= 1 s), 1 sweep pair
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = Path(sys.executable).parent
ORPHAN_WAIT_S = 2.0
# inlet.fraction=keep: the scene's own inlet, so the workers fit from the start (the inlet
# estimate before the fit is not what is killed; it cost the tests' quick run ~5 s of CPU).
FIT = ["scene=rice_10mm", "law=linear_zeta", "optimizer=cma", "optimizer.budget=100000",
       "fit.num_workers=2", "inlet.fraction=keep", "output=minimal"]


def _state_and_parent(pid: int | str) -> tuple[str, int] | None:
    """``(state letter, parent pid)`` of a process from Linux ``/proc``; None if gone."""
    try:
        with open(f"/proc/{pid}/stat") as handle:
            fields = handle.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return fields[0], int(fields[1])


def children(pid: int) -> list[int]:
    """Live (non-zombie) processes whose parent is ``pid``."""
    return [int(entry) for entry in os.listdir("/proc") if entry.isdigit()
            and (status := _state_and_parent(entry)) is not None
            and status[1] == pid and status[0] != "Z"]


def alive(pid: int) -> bool:
    """Whether ``pid`` runs (exists and is not a zombie)."""
    status = _state_and_parent(pid)
    return status is not None and status[0] != "Z"


def kill_once(workdir: Path, extra_delay_s: float, startup_timeout_s: float = 120.0
              ) -> dict[str, object]:
    """One fit, SIGKILLed ``extra_delay_s`` after its 2 workers appeared; what was left."""
    run_dir = workdir / "run"
    process = subprocess.Popen([str(BIN / "orientflow"), *FIT, f"hydra.run.dir={run_dir}"],
                               cwd=workdir, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + startup_timeout_s
    workers: list[int] = []
    while time.time() < deadline and process.poll() is None:
        workers = children(process.pid)
        if len(workers) >= 2:
            break
        time.sleep(0.05)
    time.sleep(extra_delay_s)
    workers = sorted(set(workers) | set(children(process.pid)))
    process.send_signal(signal.SIGKILL)
    process.wait()
    time.sleep(ORPHAN_WAIT_S)
    orphans = [pid for pid in workers if alive(pid)]
    for pid in orphans:  # leave no process behind, whatever the outcome
        os.kill(pid, signal.SIGKILL)
    compare = subprocess.run([str(BIN / "orientflow-compare"), str(run_dir), "--format", "csv"],
                             capture_output=True, text=True, timeout=120)
    return {"delay_s": extra_delay_s, "workers": len(workers), "orphans": len(orphans),
            "result_h5": (run_dir / "result.h5").exists(),
            "compare_exit": compare.returncode,
            "compare_status": [row["status"] for row in csv.DictReader(
                io.StringIO(compare.stdout))]}


def concurrent_sweeps(workdir: Path) -> dict[str, object]:
    """Two identical multiruns into one sweep directory, started together."""
    sweep = workdir / "sweep"
    command = [str(BIN / "orientflow"), "-m", "+experiment=quick", "scene.generator.B=2,3",
               "law=nadler,linear_zeta", f"hydra.sweep.dir={sweep}"]
    processes = [subprocess.Popen(command, cwd=workdir, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outcomes = [(p.wait(timeout=600), p.stderr.read()) for p in processes]
    results = sorted(sweep.rglob("result.h5"))
    completed_jobs = 4 * sum(1 for status, _ in outcomes if status == 0)
    return {"exit_codes": [status for status, _ in outcomes],
            "refusals": [err.strip().splitlines()[-1] for status, err in outcomes if status],
            "results_on_disk": len(results), "results_expected": completed_jobs,
            "lost": completed_jobs - len(results)}


def main() -> None:
    # Imported here, not at the top: the tests import this module by its path.
    from _common import quick_argument

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--kills", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-delay", type=float, default=6.0,
                        help="largest random delay after the workers appear, s")
    quick_argument(parser)  # 1 kill and 1 sweep pair
    args = parser.parse_args()
    rng = random.Random(args.seed)
    kills = 1 if args.quick else args.kills
    max_delay = min(args.max_delay, 1.0) if args.quick else args.max_delay
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        for k in range(kills):
            workdir = Path(scratch) / f"kill{k}"
            workdir.mkdir()
            row = kill_once(workdir, rng.uniform(0.0, max_delay))
            rows.append(row)
            print(f"kill {k}: {row}", flush=True)
        sweeps = concurrent_sweeps(Path(scratch))
    text, bad = summarise(rows, sweeps)
    print(text)
    raise SystemExit(1 if bad else 0)


def summarise(rows: list[dict[str, object]], sweeps: dict[str, object]) -> tuple[str, bool]:
    """The report of ``kill_once`` rows and a ``concurrent_sweeps`` outcome, and whether
    anything went wrong (an orphan, a result that looks complete, a failed compare, a lost
    result).  tests/test_reliability_cli.py calls it on the quick run's own rows."""
    orphans = sum(r["orphans"] for r in rows)
    complete_looking = sum(bool(r["result_h5"]) for r in rows)
    compare_failures = sum(r["compare_exit"] != 0 for r in rows)
    text = (f"\n{len(rows)} SIGKILLs of a fit with 2 workers: {orphans} orphaned processes, "
            f"{complete_looking} results that look complete, orientflow-compare exit != 0 "
            f"{compare_failures} times\n"
            f"two identical multiruns into one sweep directory: exit codes "
            f"{sweeps['exit_codes']}, {sweeps['results_on_disk']} results on disk for "
            f"{sweeps['results_expected']} reported, {sweeps['lost']} lost; refusal: "
            f"{sweeps['refusals']}")
    return text, bool(orphans or complete_looking or compare_failures or sweeps["lost"])


if __name__ == "__main__":
    main()
