"""Monte Carlo on Dask: the same lines whatever the worker count, a worker lost mid-task, a
run killed (SIGKILL, SIGINT) and resumed, a directory of another protocol refused."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
from distributed import Client, LocalCluster

from swarmnav import montecarlo
from swarmnav.cli import main
from swarmnav.io.runlog import RunLog

ROOT = Path(__file__).resolve().parents[1]
RUNS = 12                       # enough that a kill after the first line lands mid-run
CONFIG = montecarlo.MonteCarloConfig(runs=RUNS, duration_s=20.0, outage_s=8.0, sensors=4,
                                     methods=("ekf",))
ARGS = ["--runs", str(RUNS), "--duration", "20", "--outage", "8", "--sensors", "4",
        "--methods", "ekf"]
FIRST_LINE_TIMEOUT_S = 120.0    # s for a fresh CLI to start its cluster and finish one run
EXIT_TIMEOUT_S = 60.0           # s for a killed run (and its workers) to be gone
EXIT_INTERRUPTED = 130


def results(line):
    """A line without its wall-clock timings (the only part that may differ between runs)."""
    if isinstance(line, dict):
        return {k: results(v) for k, v in line.items() if k != "timing"}
    if isinstance(line, list):
        return [results(v) for v in line]
    return line


def by_seed(rows):
    out = {}
    for r in rows:
        assert r["seed"] not in out, f"seed {r['seed']} twice"
        out[r["seed"]] = results(r)
    return out


@pytest.fixture(scope="module")
def client2():
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        yield client


@pytest.fixture(scope="module")
def client1():
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        yield client


@pytest.fixture(scope="module")
def reference(client1, tmp_path_factory):
    """An uninterrupted run on one worker: seed -> line."""
    out = tmp_path_factory.mktemp("mc_reference")
    with RunLog.open(out / montecarlo.RUNS_FILE, CONFIG.protocol(), False) as log:
        result = montecarlo.run(CONFIG, log, client1)
    assert not result["lost"]
    lines = by_seed(result["runs"])
    assert sorted(lines) == list(CONFIG.seeds())
    assert all(r["status"] == "ok" for r in lines.values())
    return lines


def test_two_workers_give_the_lines_of_one(client2, reference, tmp_path):
    with RunLog.open(tmp_path / montecarlo.RUNS_FILE, CONFIG.protocol(), False) as log:
        result = montecarlo.run(CONFIG, log, client2)
    assert by_seed(result["runs"]) == reference
    # the summary is made from the file's lines, each seed once, in completion order there
    assert by_seed(RunLog.resume(tmp_path / montecarlo.RUNS_FILE, CONFIG.protocol()).rows) \
        == reference


def test_a_worker_killed_mid_task_has_its_task_run_again(client2, reference, tmp_path):
    killed = {}

    def kill_a_busy_worker(seed, line):
        if killed:
            return
        busy = [w for w, keys in client2.processing().items() if keys]
        if busy:
            killed["worker"], killed["at"] = busy[0], time.time()
            client2.run(os._exit, 1, workers=busy[:1], on_error="return")

    with RunLog.open(tmp_path / montecarlo.RUNS_FILE, CONFIG.protocol(), False) as log:
        result = montecarlo.run(CONFIG, log, client2, on_row=kill_a_busy_worker)
    assert killed and killed["worker"] not in client2.nthreads()
    assert not result["lost"], result["lost"]

    def retried(dask_scheduler):     # tasks taken back from a removed worker while processing
        return sorted({t.key for t in dask_scheduler.transition_log
                       if t.timestamp >= killed["at"]
                       and t.start == "processing" and t.finish == "released"
                       and t.stimulus_id.startswith("handle-worker-cleanup")
                       and str(t.key).startswith("montecarlo-")})

    assert client2.run_on_scheduler(retried), "no task was running on the killed worker"
    assert by_seed(result["runs"]) == reference


def _lines(path):
    return [json.loads(x) for x in path.read_text().splitlines()[1:]] if path.exists() else []


def _cli(out, *extra):
    return [sys.executable, "-m", "swarmnav", "montecarlo", *ARGS, "--out", str(out), *extra]


def _interruptible():
    """In the child: Ctrl-C's default, as in a terminal (a shell's background job, the suite
    run with ``&``, starts with SIGINT ignored, and Python keeps an ignored SIGINT ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _env():
    return {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])}


@pytest.mark.parametrize("sig,own_cluster", [(signal.SIGKILL, True), (signal.SIGINT, False)],
                         ids=["SIGKILL-local-cluster", "SIGINT-scheduler"])
def test_a_killed_run_resumed_loses_nothing_and_repeats_nothing(client1, client2, reference,
                                                                 tmp_path, sig, own_cluster):
    """Killed after its first line (on its own local cluster of 2 workers, or a client of a
    running 1-worker cluster), then resumed on a running 2-worker cluster: each seed once, as
    uninterrupted."""
    runs = tmp_path / montecarlo.RUNS_FILE
    scheduler = ["--scheduler", client2.scheduler.address]
    first = ["--workers", "2"] if own_cluster else ["--scheduler", client1.scheduler.address]
    proc = subprocess.Popen(_cli(tmp_path, *first),
                            env=_env(), cwd=tmp_path, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, start_new_session=True,
                            preexec_fn=_interruptible)
    children = []
    try:
        deadline = time.monotonic() + FIRST_LINE_TIMEOUT_S
        while len(_lines(runs)) < 1:
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            assert time.monotonic() < deadline, "no realisation finished in time"
            time.sleep(0.01)
        children = psutil.Process(proc.pid).children(recursive=True)
        proc.send_signal(sig)
        code = proc.wait(EXIT_TIMEOUT_S)
        _, alive = psutil.wait_procs(children, timeout=EXIT_TIMEOUT_S)
        assert not alive, "worker processes outlived the killed run"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        for child in children:
            if child.is_running():
                child.kill()
        proc.stderr.close()
    assert code == (-signal.SIGKILL if sig == signal.SIGKILL else EXIT_INTERRUPTED)
    before = _lines(runs)
    assert 1 <= len(before) < RUNS, "the run was not stopped half-way"
    assert not (tmp_path / "table1.md").exists()
    with open(runs, "ab") as fh:                # and a line torn by a write cut short
        fh.write(b'{"run":11,"seed":12,"stat')
    done = subprocess.run(_cli(tmp_path, "--resume", *scheduler), env=_env(), cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "cut off by a stopped run" in done.stderr
    after = _lines(runs)
    assert after[:len(before)] == before        # nothing rewritten
    assert by_seed(after) == reference          # every seed once, as the uninterrupted run
    assert f"| ekf_rts | {RUNS}/{RUNS} |" in (tmp_path / "table1.md").read_text()


def test_resume_refuses_another_protocol_and_a_fresh_run_an_existing_log(tmp_path, capsys):
    with RunLog.open(tmp_path / montecarlo.RUNS_FILE, CONFIG.protocol(), False):
        pass
    before = (tmp_path / montecarlo.RUNS_FILE).read_bytes()
    other = [a if a != "4" else "5" for a in ARGS]           # --sensors 5
    assert main(["montecarlo", *other, "--out", str(tmp_path), "--resume"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "sensors 4 against 5" in err
    assert main(["montecarlo", *ARGS, "--out", str(tmp_path)]) == 2
    assert "--resume" in capsys.readouterr().err
    assert (tmp_path / montecarlo.RUNS_FILE).read_bytes() == before
    assert not (tmp_path / "montecarlo.json").exists()
