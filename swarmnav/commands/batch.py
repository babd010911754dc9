"""``swarmnav batch DRIVE... --swarm swarm.json --out DIR``: a fleet's drives reconstructed on a
Dask cluster, as ``swarmnav reconstruct`` does one.

Each drive goes to ``DIR/<drive name>/trajectory.csv``, and its line (status, timings, rows per
value of the trajectory's ``status`` column, or the message of what failed) is appended to
``DIR/runs.jsonl`` as it ends; ``--resume`` runs only the drives that file lacks. A drive that
fails (bad input, solver failure) is recorded and the others go on.

Exit status: 0 every drive in ``DIR`` reconstructed; 1 a drive failed (its line and the summary
say why), or the cluster could not finish a task (not recorded: ``--resume`` runs it); 2 the
batch cannot start (a bad option, an unreadable swarm.json, two drives of one name, ``DIR``
holding a run of another method or swarm); 130 interrupted (what ended is kept).
"""
from __future__ import annotations

import hashlib
import logging
import sys
import time
import traceback
from pathlib import Path

from mhe.reconstruct import METHODS
from swarmnav import cluster
from swarmnav.errors import InputError, SolverError, UsageError

log = logging.getLogger(__name__)

RUNS_FILE = "runs.jsonl"
SUMMARY_FILE = "summary.md"
TRAJECTORY_FILE = "trajectory.csv"


def add_parser(subparsers):
    p = subparsers.add_parser(
        "batch", help="reconstruct many drives with one swarm.json, on a Dask cluster",
        description="Reconstruct every DRIVE with the calibrated swarm (as 'swarmnav "
                    "reconstruct' does one) into DIR/<drive name>/trajectory.csv, a line per "
                    "drive in DIR/runs.jsonl (status, timings, rows per status) and a summary "
                    "table in DIR/summary.md. A drive that fails is recorded with its message "
                    "and the others go on.",
        epilog="exit status: 0 every drive in DIR reconstructed; 1 a drive failed, or a task "
               "the cluster could not finish (--resume runs it); 2 the batch cannot start (a "
               "bad option or swarm.json, two drives of one name, DIR made with another "
               "method or swarm); 130 interrupted")
    p.add_argument("drives", nargs="+", metavar="DRIVE", help="drive directories (need gps.csv)")
    p.add_argument("--swarm", required=True, help="swarm.json (calibration) of the fleet's rig")
    p.add_argument("--out", required=True, metavar="DIR", help="the output directory")
    p.add_argument("--method", choices=METHODS, default="mhe",
                   help="as in 'swarmnav reconstruct' (default %(default)s)")
    cluster.add_options(p, "drive")
    p.set_defaults(run=run)


def reconstruct_one(drive_path: str, swarm_path: str, out_dir: str, method: str) -> dict:
    """Reconstruct one drive into ``out_dir/<name>/trajectory.csv``; its run-log line (never
    raises).

    Returns
    -------
    dict
        ``{"drive": name, "path", "method", "status": "ok" | "failed", "message", "error":
        "input" | "solver" | exception type (failed only), "trajectory": path in out_dir,
        "rows": {status value: count}, "rows_total", "duration_s": s, "timing": {phase: s,
        "total_s"}}``.
    """
    from swarmnav.commands.reconstruct import default_config, reconstruct_drive, swarm_is_nominal
    from swarmnav.io import read_trajectory
    name = Path(drive_path).name
    out = Path(out_dir) / name / TRAJECTORY_FILE
    row = {"drive": name, "path": drive_path, "method": method}
    tic = time.perf_counter()
    try:
        out.parent.mkdir(exist_ok=True)
        config = default_config(swarm_is_nominal(swarm_path))     # as reconstruct's defaults
        _, rec, aligned = reconstruct_drive(drive_path, swarm_path, out, method, config=config)
        status = [str(s) for s in read_trajectory(out).status]
    except Exception as err:                        # recorded; the other drives go on
        kind = ("input" if isinstance(err, (InputError, UsageError)) else
                "solver" if isinstance(err, SolverError) else type(err).__name__)
        row.update(status="failed", error=kind, message=str(err) or type(err).__name__)
        if kind not in ("input", "solver"):
            row["traceback"] = traceback.format_exc()
        if out.parent.is_dir() and not any(out.parent.iterdir()):
            out.parent.rmdir()
        row["timing"] = {"total_s": time.perf_counter() - tic}
        return row
    counts = {s: status.count(s) for s in sorted(set(status))}
    best = rec.output
    row.update(status="ok", message="", alignment=aligned.decision, trajectory=f"{name}/{TRAJECTORY_FILE}", rows=counts,
               rows_total=len(status), duration_s=float(best.t[-1] - best.t[0]),
               timing={**rec.timing, "total_s": time.perf_counter() - tic})
    return row


def protocol(method: str, swarm_path: Path) -> dict:
    """What makes a drive's result: the method and the swarm.json's content (its SHA-256)."""
    return {"method": method, "swarm_sha256": hashlib.sha256(swarm_path.read_bytes()).hexdigest()}


def markdown(rows: list[dict]) -> str:
    """The summary table of a batch: a line per drive, by name, and the totals."""
    rows = sorted(rows, key=lambda r: r["drive"])
    ok = [r for r in rows if r["status"] == "ok"]
    totals: dict = {}
    for r in ok:
        for s, n in r["rows"].items():
            totals[s] = totals.get(s, 0) + n
    lines = [f"# Batch: {len(rows)} drive(s), {len(ok)} reconstructed, {len(rows) - len(ok)} "
             "failed", "",
             "| drive | status | duration (s) | rows | rows not ok | time (s) | message |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["status"] == "ok":
            not_ok = ", ".join(f"{s} {n}" for s, n in r["rows"].items() if s != "ok") or "0"
            cells = [f"{r['duration_s']:.1f}", str(r["rows_total"]), not_ok]
        else:
            cells = ["", "", ""]
        message = r.get("message", "").replace("|", "\\|").replace("\n", " ")
        lines.append(f"| {r['drive']} | {r['status']} | " + " | ".join(cells)
                     + f" | {r['timing']['total_s']:.1f} | {message} |")
    lines += ["", "Rows per status over the reconstructed drives: "
              + (", ".join(f"{s} {n}" for s, n in sorted(totals.items())) or "none")]
    return "\n".join(lines) + "\n"


def run(args) -> int:
    from swarmnav.io import atomic_output, read_swarm
    from swarmnav.io.runlog import RunLog
    cluster.check_options(args)
    swarm_path = Path(args.swarm).resolve()
    read_swarm(swarm_path)                          # a bad swarm.json stops the batch at once
    drives = {}
    for d in args.drives:
        path = Path(d).resolve()
        if path.name in drives:
            raise UsageError(f"drives {drives[path.name]} and {path} have the same name "
                             f"{path.name!r}; their outputs would collide in --out")
        drives[path.name] = path
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    with RunLog.open(out / RUNS_FILE, protocol(args.method, swarm_path), args.resume) as runlog:
        done = {r["drive"] for r in runlog.rows}
        todo = {name: (str(p), str(swarm_path), str(out), args.method)
                for name, p in drives.items() if name not in done}
        if done:
            log.info("resuming %s: %d drive(s) there, %d to run", runlog.path, len(done),
                     len(todo))
        with cluster.connect(args.scheduler, args.workers) as client:
            lost = cluster.run_logged(client, reconstruct_one, todo, runlog, "batch", "drive")
        rows = runlog.rows
    table = markdown(rows)
    with atomic_output(out / SUMMARY_FILE) as fh:
        fh.write(table)
    print(table)
    for name, message in lost.items():
        print(f"swarmnav batch: {name} not finished ({message}); --resume runs it",
              file=sys.stderr)
    failed = [r["drive"] for r in rows if r["status"] != "ok"]
    if failed:
        print(f"swarmnav batch: {len(failed)} drive(s) failed: {', '.join(sorted(failed))} "
              f"(see {out / RUNS_FILE})", file=sys.stderr)
    return 1 if failed or lost else 0
