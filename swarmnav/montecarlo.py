"""Monte Carlo runs of the seed's Table I protocol: many simulated realisations of one drive
with a GPS outage, each reconstructed by every method, scored by the maximum errors during the
outage, summarised as the mean and standard deviation over realisations.

Realisation ``r`` uses seed ``config.seed + r`` for everything random (road, sensors, noise,
GPS), so any single run can be reproduced with ``swarmnav simulate --seed``. A realisation or a
method that fails is recorded with its message and left out of the statistics, never scored.
:func:`run` sends the realisations to a Dask cluster (:mod:`swarmnav.cluster`) and appends each
finished one as a line of ``DIR/runs.jsonl`` (:mod:`swarmnav.io.runlog`, the protocol first);
the summary is made from those lines, and a resumed run does only the seeds they lack. A
realisation is a pure function of its seed and the protocol, with one BLAS thread: the same
seed gives the same line, bit for bit, whatever the number of workers.
"""
from __future__ import annotations

import logging
import traceback
from dataclasses import asdict, dataclass

import numpy as np

from models.records import Drive, Swarm
from swarmnav import metrics
from swarmnav.io.runlog import RunLog

log = logging.getLogger(__name__)

# method -> the outputs it gives, as (variant name, which estimate)
VARIANTS = {"mhe": (("mhe", "filtered"),),
            "smoother": (("mhe", "filtered"), ("smoother", "smoothed")),
            "ekf": (("ekf", "filtered"), ("ekf_rts", "smoothed"))}
SWARM_SOURCES = ("truth", "calibrated")
RUNS_FILE = "runs.jsonl"    # in the output directory: the protocol, then a line a realisation
FIGURE_POINTS = 2000        # samples kept of the first realisation's error series, for the figure


@dataclass(frozen=True)
class MonteCarloConfig:
    """One Monte Carlo experiment.

    Parameters
    ----------
    scenario : str, a simulator road (``plain``, ``mountain``)
    runs : int, realisations
    duration_s : float, s, length of each drive
    outage_s : float, s, length of the GPS outage
    outage_start_s : float or None, s; None centres the outage in the drive
    sensors : int;  accel : str;  gps : str, simulator presets
    methods : tuple of str, keys of :data:`VARIANTS`
    swarm : {"truth", "calibrated"}: reconstruct with the true sensor parameters, or with a
        calibration from a simulated calibration drive of the same sensors (the whole pipeline)
    calibration_duration_s : float, s, that calibration drive's length
    seed : int, the first realisation's seed
    bound : bool, also compute each realisation's posterior Cramer-Rao bound through the outage
        (:mod:`mhe.bound`; one Kalman pass about the truth, no solve) and report it beside the
        estimates as the ``bound`` row (the expected max error of an efficient estimator)
    bound_samples : int, posterior samples per realisation for the bound's expected maxima
    """

    scenario: str = "plain"
    runs: int = 50
    duration_s: float = 600.0
    outage_s: float = 300.0
    outage_start_s: float | None = None
    sensors: int = 12
    accel: str = "adxl355"
    gps: str = "rtk"
    methods: tuple = ("smoother", "ekf")
    swarm: str = "truth"
    calibration_duration_s: float = 300.0
    seed: int = 1
    bound: bool = False
    bound_samples: int = 200

    def __post_init__(self):
        if self.runs < 1:
            raise ValueError(f"runs must be at least 1, got {self.runs}")
        unknown = [m for m in self.methods if m not in VARIANTS]
        if unknown or not self.methods:
            raise ValueError(f"methods must be among {tuple(VARIANTS)}, got {self.methods}")
        if self.swarm not in SWARM_SOURCES:
            raise ValueError(f"swarm must be one of {SWARM_SOURCES}, got {self.swarm!r}")
        start, length = self.outage
        if length <= 0 or start < 0 or start + length > self.duration_s:
            raise ValueError(f"the outage {start:g}+{length:g} s must lie inside the "
                             f"{self.duration_s:g}-s drive")

    @property
    def outage(self) -> tuple[float, float]:
        """``(start_s, length_s)`` of the outage."""
        start = (self.duration_s - self.outage_s) / 2 if self.outage_start_s is None \
            else self.outage_start_s
        return float(start), float(self.outage_s)

    def seeds(self) -> range:
        """The realisations' seeds, ``seed .. seed + runs - 1``."""
        return range(self.seed, self.seed + self.runs)

    def protocol(self) -> dict:
        """Every setting that changes a realisation's result: all but ``runs`` (a resumed study
        may add realisations)."""
        out = asdict(self)
        del out["runs"]
        return out

    def variants(self) -> list[str]:
        """The scored outputs, in a stable order and without repeats (``bound`` last)."""
        out = []
        for m in self.methods:
            out += [v for v, _ in VARIANTS[m] if v not in out]
        return out + (["bound"] if self.bound else [])


def _sim_config(config: MonteCarloConfig, seed: int):
    from models.sim import SimConfig
    return SimConfig(scenario=config.scenario, duration_s=config.duration_s,
                     n_sensors=config.sensors, accel=config.accel, gps=config.gps, seed=seed)


def _bound(config: MonteCarloConfig, drive: Drive, swarm: Swarm, seed: int) -> dict:
    """The bound's Table I figures of one realisation: ``{"status", "outage": {quantity:
    {"max": expected max, "max_sigma", "std_max"}}}``."""
    from mhe.bound import drive_bound
    from mhe.problem import vehicle_problem
    from mhe.reconstruct import outage_mask
    problem = vehicle_problem(drive, swarm, keep=outage_mask(drive.gps.t, [config.outage]))
    _, info = drive_bound(problem, drive, [config.outage], sim=_sim_config(config, seed),
                          n_samples=config.bound_samples, seed=seed)
    fig = info["outages"][0]
    return {"status": "ok", "source": info["source"],
            "outage": {q: {"max": fig[q]["expected_max"], "max_sigma": fig[q]["max_sigma"],
                           "std_max": fig[q]["std_max"]} for q in metrics.QUANTITIES}}


def _drive(config: MonteCarloConfig, seed: int) -> tuple[Drive, Swarm]:
    from models.sim import SimConfig, simulate
    drive = simulate(_sim_config(config, seed))
    if config.swarm == "truth":
        return drive, drive.swarm_truth
    import calibration
    cal_drive = simulate(SimConfig(scenario="calibration", duration_s=config.calibration_duration_s,
                                   accel=config.accel, seed=seed + 500_000,
                                   placement=drive.swarm_truth, same_sensors=True))
    result = calibration.calibrate(cal_drive, calibration.CalibrationConfig())
    if not result.success:
        raise RuntimeError(f"calibration failed: {result.status}: {result.message}")
    return drive, result.to_swarm()


def run_realisation(config: MonteCarloConfig, index: int, keep_series: bool = False) -> dict:
    """Simulate, reconstruct and score realisation ``index``; never raises.

    Returns
    -------
    dict
        ``{"run", "seed", "status", "message", "variants": {name: {"status", "outage": summary,
        "timing"}}}`` and, with ``keep_series``, ``"series"``: per variant ``t`` (s) and the
        planimetric error (m), at most :data:`FIGURE_POINTS` samples, for the outage figure.
    """
    from mhe.fallback import finite_rows
    from mhe.reconstruct import reconstruct
    from mhe.result import to_trajectory
    seed = config.seed + index
    out = {"run": index, "seed": seed, "status": "ok", "message": "", "variants": {}}
    series = {}
    try:
        drive, swarm = _drive(config, seed)
    except Exception as err:                      # recorded, never scored
        out.update(status="failed", message=f"{type(err).__name__}: {err}")
        log.debug("run %d: %s", index, traceback.format_exc())
        return out
    done = set()
    for method in config.methods:
        names = [v for v, _ in VARIANTS[method] if v not in done]
        if not names:
            continue
        try:
            rec = reconstruct(drive, swarm, method=method, outages=[config.outage])
        except Exception as err:                  # a failed method is data, not an estimate
            for v in names:
                out["variants"][v] = {"status": "failed", "message": f"{type(err).__name__}: {err}"}
            continue
        for variant, which in VARIANTS[method]:
            if variant in done:
                continue
            estimate = getattr(rec, which)
            if estimate is None:
                out["variants"][variant] = {"status": "failed", "message": f"no {which} output"}
                continue
            traj = to_trajectory(estimate)
            finite = finite_rows(traj)
            if not finite.all():                  # a NaN estimate is a failure, never a score
                out["variants"][variant] = {
                    "status": "failed", "message": f"{int((~finite).sum())} of {finite.size} "
                    f"rows not finite ({estimate.status[~finite][0]})"}
                done.add(variant)
                continue
            scored = metrics.evaluate(traj, drive.truth, outages=[config.outage])
            bad = int(np.sum(np.asarray(traj.status) != "ok"))
            out["variants"][variant] = {"status": "ok", "outage": scored["all_outages"],
                                        "windows_not_ok": bad, "timing": dict(rec.timing)}
            if keep_series:
                err = metrics.errors(traj, drive.truth)
                step = -(-err["t"].size // FIGURE_POINTS)
                series[variant] = {"t": err["t"][::step],
                                   "planimetric_m": err["planimetric_m"][::step]}
            done.add(variant)
    if config.bound:
        try:
            out["variants"]["bound"] = _bound(config, drive, swarm, seed)
        except Exception as err:                  # recorded, never scored
            out["variants"]["bound"] = {"status": "failed",
                                        "message": f"{type(err).__name__}: {err}"}
    if keep_series:
        out["series"] = series
    return out


def realisation(config: MonteCarloConfig, seed: int) -> dict:
    """The line of realisation ``seed`` (:func:`run_realisation`; the first seed keeps its
    error series): a pure function of the seed and ``config.protocol()``, the cluster's task."""
    return run_realisation(config, seed - config.seed, keep_series=seed == config.seed)


def run(config: MonteCarloConfig, runlog: RunLog, client, on_row=None) -> dict:
    """Every realisation of ``config.seeds()`` not yet in ``runlog``, on the cluster, each
    appended to the log as it ends; then the Table I summary of the log's lines.

    Parameters
    ----------
    runlog : RunLog, opened with ``config.protocol()`` (``RunLog.open(DIR / RUNS_FILE, ...)``)
    client : distributed.Client (:func:`swarmnav.cluster.connect`)
    on_row : callable(seed, line) or None, called after each append

    Returns
    -------
    dict
        ``{"format", "config", "outage", "runs": [...] (by seed), "table": summary(...),
        "lost": {seed: message}}``; ``lost`` are the tasks the cluster could not finish (not in
        the log, run again by a resumed run). The first realisation, when there, keeps its error
        series (``runs[0]["series"]``) for :func:`swarmnav.plots.outage.outage_figure`.
    """
    from swarmnav.cluster import run_logged
    done = {r["seed"] for r in runlog.rows}
    todo = [s for s in config.seeds() if s not in done]
    if done:
        log.info("resuming %s: %d realisation(s) there, %d to run", runlog.path, len(done),
                 len(todo))
    lost = run_logged(client, realisation, {s: (config, s) for s in todo}, runlog,
                      "montecarlo", "run", on_row)
    return result(config, runlog.rows, lost)


def result(config: MonteCarloConfig, rows: list[dict], lost: dict | None = None) -> dict:
    """The study of ``config`` from run-log lines: those of ``config.seeds()``, by seed, and
    their Table I summary."""
    wanted = set(config.seeds())
    runs = sorted((r for r in rows if r["seed"] in wanted), key=lambda r: r["seed"])
    return {"format": "swarmnav.montecarlo/1", "config": asdict(config),
            "outage": list(config.outage), "runs": runs,
            "table": summary(runs, config.variants()), "lost": dict(lost or {})}


def summary(results: list[dict], variants: list[str]) -> dict:
    """Table I: per variant and quantity, mean and standard deviation over the successful runs
    of the maximum error during the outage, and the RMS of the normalised errors there."""
    table = {}
    for v in variants:
        ok = [r["variants"][v] for r in results
              if r["status"] == "ok" and r["variants"].get(v, {}).get("status") == "ok"]
        row = {"runs_ok": len(ok), "runs_failed": len(results) - len(ok)}
        for q in metrics.QUANTITIES:
            values = np.array([s["outage"][q]["max"] for s in ok if s["outage"][q]["max"] is not None])
            row[q] = ({"mean": float(values.mean()), "std": float(values.std(ddof=1)) if values.size > 1
                       else 0.0} if values.size else {"mean": None, "std": None})
        nees = [s["outage"].get("nees_rms", {}) for s in ok]
        keys = sorted({k for n in nees for k in n})
        row["nees_rms"] = {k: float(np.sqrt(np.mean([n[k] ** 2 for n in nees if k in n])))
                           for k in keys}
        table[v] = row
    if "bound" in table and table["bound"]["runs_ok"]:
        for v, row in table.items():                 # estimator mean / bound mean
            if v != "bound":
                row["ratio_to_bound"] = {
                    q: (row[q]["mean"] / table["bound"][q]["mean"]
                        if row[q]["mean"] is not None and table["bound"][q]["mean"] else None)
                    for q in metrics.QUANTITIES}
    return table


def markdown(result: dict) -> str:
    """Table I as Markdown: mean +- std over realisations of the max errors in the outage."""
    cfg = result["config"]
    start, length = result["outage"]
    lines = [f"# Monte Carlo: {cfg['scenario']} road, {cfg['runs']} runs, {cfg['sensors']} x "
             f"{cfg['accel']}, GPS {cfg['gps']}, outage {start:g}+{length:g} s, swarm {cfg['swarm']}",
             "",
             "Mean +- standard deviation over realisations of the maximum error during the outage.",
             "",
             "| output | runs ok | planimetric (m) | altimetric (m) | roll (deg) | pitch (deg) "
             "| yaw (deg) | NEES RMS e/n/u |",
             "|---|---|---|---|---|---|---|---|"]
    for variant, row in result["table"].items():
        cells = []
        for q in metrics.QUANTITIES:
            c = row[q]
            cells.append("n/a" if c["mean"] is None else f"{c['mean']:.4g} +- {c['std']:.2g}")
        nees = row["nees_rms"]
        enu = "/".join(f"{nees[k]:.2g}" for k in ("e", "n", "u") if k in nees) or "n/a"
        lines.append(f"| {variant} | {row['runs_ok']}/{row['runs_ok'] + row['runs_failed']} | "
                     + " | ".join(cells) + f" | {enu} |")
    ratios = [(v, row["ratio_to_bound"]) for v, row in result["table"].items()
              if "ratio_to_bound" in row]
    if ratios:
        lines += ["", "``bound``: the posterior Cramer-Rao bound of the same realisations (expected "
                  "max error of an efficient estimator). Ratio estimator / bound:", "",
                  "| output | " + " | ".join(metrics.QUANTITIES) + " |",
                  "|---|" + "---|" * len(metrics.QUANTITIES)]
        for v, r in ratios:
            lines.append(f"| {v} | " + " | ".join("n/a" if r[q] is None else f"{r[q]:.2f}"
                                                 for q in metrics.QUANTITIES) + " |")
    failed = [r for r in result["runs"] if r["status"] != "ok"]
    failed += [dict(run=r["run"], message=f"{v}: {s['message']}") for r in result["runs"]
               for v, s in r.get("variants", {}).items() if s.get("status") != "ok"]
    if failed:
        lines += ["", "Failures (left out of the statistics):", ""]
        lines += [f"- run {f['run']}: {f['message']}" for f in failed]
    return "\n".join(lines) + "\n"
