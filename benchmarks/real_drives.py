"""Real recordings through hidden GNSS windows: the reconstruction against what needs no sensor.

Every real drive given (by default the shared comma2k19 segment, imported as ``swarmnav import
comma2k19`` imports it; ``--drive DIR`` adds drives made with the importers, reconstructed with
``DIR/swarm.json``, else ``DIR/nominal_swarm.json``) is reconstructed as ``swarmnav reconstruct
--method smoother`` does, once per case (a set of windows whose fixes are hidden, ``--case
15:10,40:10``, repeatable). In every window the max and RMS horizontal error is measured
against the held-back fixes (of the antenna) and against the recording's own fused solution
(``reference.csv``, of ``O_B``; on the comma2k19 segment the poses of the camera, which is
``O_B`` there, and the fixes differ from them by ~1.4 m median), and, for the estimators with
sigmas, the RMS normalised horizontal error against the held-back fixes (over the estimate's
sigma, and over it with the fix's stated sigma added: :func:`normalised`), for

* ``smoothed``: the smoother's estimate; ``output``: what ``reconstruct`` writes, down the
  fallback chain (:mod:`mhe.fallback`);
* ``filtered``: the MHE's estimate; ``filtered output``: its chain (``--filtered-out``);
* ``gps spline``: the cubic smoothing spline through the kept fixes
  (:func:`mhe.gps_interpolation.gnss_spline`, the chains' last stage, with the intensity the
  reconstruction calibrated); ``cubic interpolation``: the interpolating cubic spline through
  them (``scipy.interpolate.CubicSpline``); ``constant velocity``: a line through the last 2 s
  of fixes before the window, extrapolated (:func:`mhe.gps_interpolation.constant_velocity`);
* ``reference``: the recording's own fused solution, against the held-back fixes.

With the rows per status of both outputs and the timings. Prints Markdown tables and writes
``benchmarks/results/real_drives.json`` and ``.md``. As ``reconstruct`` does, the swarm is first
aligned against the kept fixes where they reject it (``--align``, :mod:`swarmnav.alignment`);
``--aiding gyro,odometry`` adds the aiding channels (the drive's gyro axes and CAN speed);
repeated (``--aiding none --aiding gyro --aiding gyro,odometry``) every case runs once per set,
so that one run gives them side by side. ``--sweep LEN`` adds one case per window of ``LEN`` s
hidden every ``--sweep-step`` s (default 5) along each drive; a summary table gives, per
aiding set and window length, the mean and median over the windows of the max error vs fixes.

``--calibrate`` measures what the GNSS spline's sigmas cover instead: windows of 10, 20 and 30
s hidden every 2 s, and for each intensity ``q`` of a grid the RMS of the normalised
horizontal errors against the held-back fixes (their own sigma added) and the poses; the
default :data:`mhe.gps_interpolation.GNSS_Q` is the smallest ``q`` with every RMS <= 1.

    python benchmarks/real_drives.py [--drive DIR ...] [--case 15:10,40:10 --case 15:30]
                                     [--aiding gyro,odometry] [--align auto|gnss|none]
                                     [--vehicle-model kinematic|road] [--noise jerk_x=0.8]
                                     [--arrival linearised|second-order]
    python benchmarks/real_drives.py --sweep 10 --sweep 20 --sweep 30 \
                                     --aiding none --aiding gyro --aiding gyro,odometry
    python benchmarks/real_drives.py --calibrate
"""
from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from _machine import RESULTS, machine, save
from mhe.fallback import count_status
from mhe.problem import (VEHICLE_MODEL_CHOICES, NoiseIntensities, ProblemConfig,
                         axis_error_nodes)
from mhe.gps_interpolation import (GNSS_Q, constant_velocity, gnss_spline, gnss_trajectory)
from mhe.reconstruct import gps_used_nodes, outage_mask, reconstruct
from mhe.result import to_trajectory
from single_imu import add_estimator_options
from models import frames
from swarmnav.alignment import ALIGN_MODES, align
from swarmnav.commands.reconstruct import parse_aiding, parse_axis_errors
from swarmnav.commands.simulate import parse_outage
from swarmnav.errors import InputError, UsageError
from swarmnav.io import read_drive, read_swarm

SEGMENT = Path(__file__).resolve().parents[2] / "shared" / "data" / "comma2k19-rav4-seg40"
CASES = ("15:10,40:10", "15:30")
CALIBRATION_LENGTHS_S = (10.0, 20.0, 30.0)
CALIBRATION_STEP_S = 2.0
CALIBRATION_Q = (0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.4, 2.0, 3.0)
ESTIMATORS = ("output", "smoothed", "filtered output", "filtered", "gps spline",
              "cubic interpolation", "constant velocity", "reference")
SIGMA_ESTIMATORS = ("output", "smoothed", "filtered output", "filtered")   # with sigmas


def load_drives(args) -> list[tuple[str, object, object]]:
    """``(name, Drive, Swarm)`` of every drive asked for."""
    out = []
    for seg in args.comma2k19:
        from swarmnav.importers.comma2k19 import import_segment
        result = import_segment(seg)
        out.append((Path(seg).name, result.drive, result.nominal_swarm))
    for d in args.drive:
        path = Path(d)
        swarm = next((path / f for f in ("swarm.json", "nominal_swarm.json")
                      if (path / f).is_file()), None)
        if swarm is None:
            raise UsageError(f"--drive {d}: no swarm.json or nominal_swarm.json in it")
        out.append((path.name, read_drive(path), read_swarm(swarm)))
    if not out:
        raise UsageError(f"no drive: {SEGMENT} is not there; give --comma2k19 SEGMENT or "
                         "--drive DIR")
    return out


def antenna(p_n, euler, antenna_b) -> np.ndarray:
    """(N, 3) m, the antenna's position of each row of ``O_B`` positions and ``(yaw, pitch,
    roll)`` (NaN where the row is)."""
    lever = np.einsum("nij,j->ni", frames.mat_nb_np(*np.nan_to_num(euler).T),
                      np.asarray(antenna_b, float))
    return p_n + lever


def _horizontal_at(t_ref, t_est, values) -> np.ndarray:
    """(M, 2): the first two columns of ``values`` (N, >=2) interpolated to ``t_ref``."""
    return np.column_stack([np.interp(t_ref, t_est, values[:, i]) for i in range(2)])


def horizontal(t_est, p_est, t_ref, p_ref) -> dict | None:
    """Max and RMS horizontal distance (m) of an estimate, interpolated to the reference's
    times (null where the estimate is not finite; None without reference rows)."""
    if t_ref.size == 0:
        return None
    d = np.hypot(*(_horizontal_at(t_ref, t_est, p_est) - p_ref[:, :2]).T)
    if not np.all(np.isfinite(d)):
        return {"max": None, "rms": None, "non_finite": int(np.sum(~np.isfinite(d)))}
    return {"max": float(d.max()), "rms": float(np.sqrt(np.mean(d ** 2)))}


def normalised(t_est, p_est, sig_est, t_ref, p_ref, sig_ref) -> dict | None:
    """RMS over the held-back fixes and both horizontal axes of the normalised error: ``own``,
    ``(estimate - fix) / sigma_est`` (the fix's error counted as the estimate's: above 1 only
    where the sigmas fail to cover the error and the fix's together), and ``with_fix``, over
    ``sqrt(sigma_est^2 + sigma_fix^2)``. None without fixes; a None value where the estimate or
    its sigma is not finite. ``sig_est`` is ``O_B``'s position sigma, taken for the antenna's
    (the lever arm's share through the attitude's sigma left out)."""
    if t_ref.size == 0:
        return None
    d = _horizontal_at(t_ref, t_est, p_est) - p_ref[:, :2]
    s = _horizontal_at(t_ref, t_est, sig_est)
    out = {}
    for key, sig in (("own", s), ("with_fix", np.sqrt(s ** 2 + sig_ref[:, None] ** 2))):
        z = d / sig
        out[key] = float(np.sqrt(np.mean(z ** 2))) if np.all(np.isfinite(z)) else None
    return out


def run_case(name, drive, swarm, outages, aiding=(), align_mode="auto",
             vehicle_model="auto", axis_error_sigma=None, noise=None,
             arrival=ProblemConfig.arrival) -> dict:
    """One reconstruction of a drive with these windows hidden (the swarm aligned as
    ``reconstruct --align`` does, the aiding channels asked for, the estimator's vehicle
    model and axis-error states, ``noise``: ``NoiseIntensities`` fields changed, ``arrival``:
    the MHE's arrival update), and every estimator scored."""
    noise = dict(noise or {})
    tic = time.perf_counter()
    aligned = align(drive, swarm, outage_mask(drive.gps.t, outages), align_mode,
                    odometer="odometry" in aiding)
    config = axis_error_nodes(ProblemConfig(aiding=aiding, vehicle_model=vehicle_model,
                                            axis_error_sigma=axis_error_sigma,
                                            noise=NoiseIntensities(**noise),
                                            arrival=arrival))
    rec = reconstruct(aligned.drive, aligned.swarm, "smoother", outages, config)
    wall = time.perf_counter() - tic
    t = rec.bundle.t_nodes
    kept = drive.gps.slice(rec.gps_keep)
    used = gps_used_nodes(t, kept.t)
    q = rec.fallback["gnss_q"]
    interp = CubicSpline(kept.t, kept.p_n)(t)
    cv = constant_velocity(kept, t, q=q)
    ref = drive.reference
    trajs = {"output": rec.output, "smoothed": to_trajectory(rec.smoothed, used),
             "filtered output": rec.filtered_output,
             "filtered": to_trajectory(rec.filtered, used),
             "gps spline": gnss_trajectory(gnss_spline(kept, t, q), drive.antenna_b),
             "constant velocity": gnss_trajectory(cv, drive.antenna_b)}
    windows = []
    for start, length in outages:
        held = (drive.gps.t >= start) & (drive.gps.t < start + length)
        tf, pf = drive.gps.t[held], drive.gps.p_n[held]
        row = {"start_s": start, "length_s": length, "held_fixes": int(held.sum())}
        in_ref = (ref.t >= start) & (ref.t < start + length) if ref is not None else None
        for est in ESTIMATORS:
            if est == "reference":
                if ref is None:
                    continue
                row[est] = {"fixes": horizontal(ref.t, antenna(ref.p_n, ref.euler,
                                                               drive.antenna_b), tf, pf)}
                continue
            if est == "cubic interpolation":           # of the antenna; O_B where a = 0
                row[est] = {"fixes": horizontal(t, interp, tf, pf)}
                if ref is not None and not np.any(drive.antenna_b):
                    row[est]["reference"] = horizontal(t, interp, ref.t[in_ref],
                                                       ref.p_n[in_ref])
                continue
            tr = trajs[est]
            p_ant = antenna(tr.p_n, tr.euler, drive.antenna_b)
            row[est] = {"fixes": horizontal(t, p_ant, tf, pf)}
            if est in SIGMA_ESTIMATORS:
                row[est]["nees_fixes"] = normalised(t, p_ant, tr.sigma_p, tf, pf,
                                                    drive.gps.sigma_h[held])
            if ref is not None:
                row[est]["reference"] = horizontal(t, tr.p_n, ref.t[in_ref], ref.p_n[in_ref])
        windows.append(row)
    mean = {}
    for est in ESTIMATORS:
        for against in ("fixes", "reference"):
            vals = [w[est][against]["max"] for w in windows
                    if w.get(est, {}).get(against) is not None]
            if vals:
                mean.setdefault(est, {})[against] = (None if None in vals
                                                     else float(np.mean(vals)))
    return {"drive": name, "outages": [list(o) for o in outages], "windows": windows,
            "aiding": list(aiding), "alignment": aligned.decision,
            "clock": None if aligned.clock is None else aligned.clock.summary(),
            "vehicle_model": rec.problem.config.vehicle_model, "noise": noise,
            "arrival": rec.problem.config.arrival,
            "axis_error_sigma": None if axis_error_sigma is None else list(axis_error_sigma),
            "mean_max": mean, "gnss_q": q,
            "status": {"output": count_status(rec.output.status),
                       "filtered output": count_status(rec.filtered_output.status),
                       "smoothed": count_status(rec.smoothed.status),
                       "filtered": count_status(rec.filtered.status)},
            "mhe_windows_failed": rec.filtered.info.get("failed"),
            "smoother_status": rec.smoothed.info.get("status"),
            "timing_s": {**rec.timing, "wall_s": wall}, "duration_s": float(t[-1] - t[0])}


def _cell(v) -> str:
    """``max / rms``; ``n/a`` where not measured, ``fail`` where the estimate is not finite."""
    if v is None:
        return "n/a"
    return "fail" if v.get("max") is None else f"{v['max']:.2f} / {v['rms']:.2f}"


def rms_nees(values, key: str) -> float | None:
    """RMS over windows of their ``key`` normalised errors (:func:`normalised`; None if any
    is None)."""
    v = [x[key] for x in values]
    return None if any(x is None for x in v) else float(np.sqrt(np.mean(np.square(v))))


def _nees_cell(values) -> str:
    """``own / with the fix's sigma``, RMS over the windows."""
    if not values or any(not isinstance(v, dict) for v in values):
        return "n/a"
    return " / ".join("fail" if (v := rms_nees(values, k)) is None else f"{v:.2f}"
                      for k in ("own", "with_fix"))


def markdown(cases: list[dict]) -> str:
    lines = ["# Real drives: horizontal error in hidden GNSS windows", "",
             "Max / RMS horizontal error (m) in each window against the held-back fixes and "
             "against the recording's own fused solution (poses); `fail`: the estimate is not "
             "finite there.", ""]
    for c in cases:
        wins = c["windows"]
        head = ["estimator"]
        for w in wins:
            head += [f"{w['start_s']:g}+{w['length_s']:g} s vs fixes", "vs poses"]
        head += ["mean max vs fixes", "vs poses", "normalised error vs fixes (own / fix added)"]
        aid = ", aided by " + " and ".join(c["aiding"]) if c.get("aiding") else ""
        lines += [f"## {c['drive']}, windows " + ", ".join(f"{a:g}:{b:g}" for a, b in
                                                          c["outages"]) + aid, "",
                  c.get("alignment", "") + ("; axis-error states, prior %.3g and %.3g rad"
                                            % tuple(c["axis_error_sigma"])
                                            if c.get("axis_error_sigma") else "")
                  + (f"; {c['vehicle_model']} vehicle model" if c.get("vehicle_model") else "")
                  + "".join(f"; {k} {v:g}" for k, v in sorted(c.get("noise", {}).items()))
                  + ("; second-order arrival" if c.get("arrival") == "second-order" else ""),
                  "",
                  "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for est in ESTIMATORS:
            if not any(est in w for w in wins):
                continue
            cells = [est]
            for w in wins:
                cells += [_cell(w[est].get("fixes")), _cell(w[est].get("reference"))]
            mm = c["mean_max"].get(est, {})
            cells += ["n/a" if "fixes" not in mm else ("fail" if mm["fixes"] is None
                                                       else f"{mm['fixes']:.2f}"),
                      "n/a" if "reference" not in mm else ("fail" if mm["reference"] is None
                                                           else f"{mm['reference']:.2f}"),
                      _nees_cell([w[est].get("nees_fixes", "n/a") for w in wins])]
            lines.append("| " + " | ".join(cells) + " |")
        st = c["status"]
        lines += ["", "rows per status: output " + _counts(st["output"]) + "; filtered output "
                  + _counts(st["filtered output"]) + f"; MHE windows failed "
                  f"{c['mhe_windows_failed']}; smoother: {c['smoother_status']}; GNSS spline "
                  f"q {c['gnss_q']:g} m^2/s^3",
                  "timings (s): " + ", ".join(f"{k} {v:.1f}" for k, v in c["timing_s"].items())
                  + f" for {c['duration_s']:.1f} s of drive", ""]
    return "\n".join(lines)


SWEEP_MARGIN_S = 5.0                # fixes kept before the first and after the last window
SWEEP_ESTIMATORS = ("smoothed", "filtered", "gps spline", "cubic interpolation",
                    "constant velocity")


def sweep_cases(t0: float, t1: float, lengths, step: float) -> list[list[tuple]]:
    """One single-window case per ``length`` s window starting every ``step`` s, with
    :data:`SWEEP_MARGIN_S` of fixes kept at either end of the drive."""
    out = []
    for length in lengths:
        start = t0 + SWEEP_MARGIN_S
        while start + length <= t1 - SWEEP_MARGIN_S:
            out.append([(round(start, 3), float(length))])
            start += step
    return out


def sweep_markdown(cases: list[dict]) -> str:
    """Per drive, aiding set and window length (single-window cases only): the mean and median
    over the windows of each estimator's max horizontal error vs the held-back fixes."""
    groups: dict = {}
    for c in cases:
        if len(c["windows"]) == 1:
            w = c["windows"][0]
            key = (c["drive"], "+".join(c.get("aiding") or ()) or "none", w["length_s"])
            groups.setdefault(key, []).append(w)
    if not groups:
        return ""
    lines = ["## Windows hidden one at a time: max error vs fixes over the windows", "",
             "mean / median (m) over the windows; `fail`: some estimate not finite", "",
             "| drive | aiding | window s | windows | " + " | ".join(SWEEP_ESTIMATORS)
             + " | normalised error (own / fix added) smoothed | filtered |",
             "|" + "---|" * (6 + len(SWEEP_ESTIMATORS))]
    for (drive, aid, length), wins in sorted(groups.items()):
        cells = [drive, aid, f"{length:g}", str(len(wins))]
        for est in SWEEP_ESTIMATORS:
            v = [w[est]["fixes"]["max"] if w.get(est, {}).get("fixes") else None for w in wins]
            cells.append("fail" if any(x is None for x in v) else
                         f"{np.mean(v):.2f} / {np.median(v):.2f}")
        cells += [_nees_cell([w.get(e, {}).get("nees_fixes", "n/a") for w in wins])
                  for e in ("smoothed", "filtered")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _counts(c: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in c.items())


def calibrate(name, drive) -> dict:
    """RMS normalised horizontal errors of the GNSS spline in hidden windows, per q and length.
    The poses are compared on the fixes' clock: the spline at ``t + lag`` against the pose at
    ``t``, the lag of the fixes' stamps behind the poses measured as the importer measures it
    (:func:`swarmnav.importers.comma2k19.best_lag`; 83 ms on the shared segment, 1.5 m along
    the track at its speed, which the fixes' sigmas do not carry)."""
    from swarmnav.importers.comma2k19 import best_lag
    g, ref = drive.gps, drive.reference
    lag = best_lag(ref.t, ref.p_n[:, :2], g.t, g.p_n[:, :2])[0] if ref is not None else 0.0
    out = {"drive": name, "fix_lag_s": float(lag), "rows": []}
    for q in CALIBRATION_Q:
        row = {"q": q}
        for length in CALIBRATION_LENGTHS_S:
            zf, zr = [], []
            for s in np.arange(g.t[0] + 3.0, g.t[-1] - length - 3.0, CALIBRATION_STEP_S):
                hid = (g.t >= s) & (g.t < s + length)
                kept = g.slice(~hid)
                tr = gnss_spline(kept, g.t[hid], q)
                sig = np.sqrt(tr.sigma_p[:, :2] ** 2 + g.sigma_h[hid, None] ** 2)
                zf.append(((g.p_n[hid, :2] - tr.p[:, :2]) / sig).ravel())
                if ref is not None:
                    m = (ref.t >= s) & (ref.t < s + length)
                    o_b = gnss_trajectory(gnss_spline(kept, ref.t[m] + lag, q),
                                          drive.antenna_b)
                    zr.append(((ref.p_n[m, :2] - o_b.p_n[:, :2]) / o_b.sigma_p[:, :2]).ravel())
            rms = lambda z: float(np.sqrt(np.mean(np.concatenate(z) ** 2))) if z else None  # noqa
            row[f"{length:g}s"] = {"fixes": rms(zf), "reference": rms(zr), "windows": len(zf)}
        out["rows"].append(row)
    ok = [r["q"] for r in out["rows"]
          if all(v[k] is None or v[k] <= 1.0 for key, v in r.items() if key != "q"
                 for k in ("fixes", "reference"))]
    out["smallest_covering_q"] = min(ok) if ok else None
    return out


def calibration_markdown(results: list[dict]) -> str:
    lines = ["# GNSS spline: RMS of the normalised horizontal errors in hidden windows", "",
             f"(default GNSS_Q = {GNSS_Q:g} m^2/s^3; against the held-back fixes / the poses)",
             ""]
    for r in results:
        lens = [f"{x:g}s" for x in CALIBRATION_LENGTHS_S]
        lines += [f"## {r['drive']}", "", "| q (m^2/s^3) | " + " | ".join(lens) + " |",
                  "|---|" + "---|" * len(lens)]
        for row in r["rows"]:
            cells = [f"{row[k]['fixes']:.2f} / " + ("n/a" if row[k]["reference"] is None
                                                   else f"{row[k]['reference']:.2f}")
                     for k in lens]
            lines.append(f"| {row['q']:g} | " + " | ".join(cells) + " |")
        lines += ["", f"smallest q with every RMS <= 1: {r['smallest_covering_q']}", ""]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--comma2k19", action="append", default=None, metavar="SEGMENT",
                    help=f"a comma2k19 segment directory (default {SEGMENT} if present)")
    ap.add_argument("--drive", action="append", default=[], metavar="DIR",
                    help="a drive directory made with the importers (repeatable)")
    ap.add_argument("--case", action="append", default=None, metavar="START:LEN,...",
                    help=f"windows hidden in one reconstruction (repeatable; default "
                         f"{' and '.join(CASES)})")
    ap.add_argument("--calibrate", action="store_true",
                    help="measure the GNSS spline's sigma coverage instead (module notes)")
    ap.add_argument("--sweep", action="append", type=float, default=[], metavar="LEN",
                    help="one case per LEN-s window hidden every --sweep-step s (repeatable)")
    ap.add_argument("--sweep-step", type=float, default=5.0, metavar="S",
                    help="spacing of the swept windows' starts (default %(default)g s)")
    ap.add_argument("--aiding", action="append", default=None, metavar="SENSORS",
                    help="aiding channels, as reconstruct --aiding (gyro, odometry; none: "
                         "without); repeatable: every case once per set")
    ap.add_argument("--align", choices=ALIGN_MODES, default="auto",
                    help="the swarm's GNSS alignment, as reconstruct --align (default "
                         "%(default)s)")
    ap.add_argument("--vehicle-model", choices=VEHICLE_MODEL_CHOICES, default="auto",
                    help="the estimator's vehicle model, as reconstruct --vehicle-model")
    ap.add_argument("--axis-errors", default="auto", metavar="CLASS|SCALE,DEG|auto|none",
                    help="the accelerometers' scale errors and misalignments as states, as "
                         "reconstruct --axis-errors (default auto: on for a nominal "
                         "placement without aiding sensors)")
    add_estimator_options(ap)
    ap.add_argument("--out", default="real_drives", help="results name (default %(default)s)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    if args.comma2k19 is None:
        args.comma2k19 = [str(SEGMENT)] if SEGMENT.is_dir() else []
    try:
        cases = [[parse_outage(w) for w in c.split(",")]
                 for c in (args.case or ([] if args.sweep else CASES))]
        aiding_sets = [parse_aiding("" if a == "none" else a) for a in (args.aiding or [""])]
        parse_axis_errors(args.axis_errors)                 # a bad class is refused here
        drives = load_drives(args)
    except (UsageError, InputError) as err:
        ap.error(str(err))
    if any(n <= 0 for n in args.sweep) or args.sweep_step <= 0:
        ap.error("--sweep and --sweep-step need positive lengths")
    print(f"machine: {machine()}", flush=True)
    if args.calibrate:
        results = [calibrate(name, drive) for name, drive, _ in drives]
        table = calibration_markdown(results)
        print(table)
        save(f"{args.out}_calibration", {"calibration": results})
        (RESULTS / f"{args.out}_calibration.md").write_text(table)
        return
    results = []
    for name, drive, swarm in drives:
        t0, t1 = float(drive.accel_t[0]), float(drive.accel_t[-1])
        for aiding in aiding_sets:
            for case in cases + sweep_cases(t0, t1, args.sweep, args.sweep_step):
                if any(s < t0 or s + n > t1 for s, n in case):
                    print(f"{name}: windows {case} are not inside the drive ({t0:.1f} .. "
                          f"{t1:.1f} s); skipped", flush=True)
                    continue
                print(f"{name}: windows {case}" + (f", {'+'.join(aiding)}" if aiding else "")
                      + " ...", flush=True)
                results.append(run_case(name, drive, swarm, case, aiding, args.align,
                                        args.vehicle_model,
                                        parse_axis_errors(args.axis_errors, swarm.nominal,
                                                          bool(aiding)), dict(args.noise),
                                        args.arrival))
    table = markdown(results) + "\n" + sweep_markdown(results)
    print(table)
    save(args.out, {"cases": json.loads(json.dumps(results, default=float).replace("NaN",
                                                                               "null"))})
    (RESULTS / f"{args.out}.md").write_text(table)


if __name__ == "__main__":
    main()
