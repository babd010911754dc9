"""The vehicle window as a C export: the structured window (``map`` over the stage derivative
Functions, not expanded, not compiled) of a problem, its exported Functions and the folder.

The drive sizes the window: the slots per stage (samples of each channel a stage can hold)
come from its sampling, and the defaults baked into ``<prefix>_default_params`` (geodetic
origin, antenna lever arm, GPS error noise, bias bounds) from its files and the swarm. A C user
can replace every baked-in parameter through ``<prefix>_params`` before ``create``.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from models import names
from models.records import Drive
from mhe import aiding_channels as aid
from mhe.ekf import stage_model
from mhe.export.functions import StepFunctions, step_functions
from mhe.export.gauss_newton import GN, GNFunctions, gn_functions
from mhe.export.generate import Defaults, Generated, _c_array, generate
from mhe.filter import FilterConfig, SpecOnly
from mhe.initialise import (BANK_GAIN_PRIOR_M, MAX_CLIMB, SIGMA, InitialisationConfig,
                            aiding_prior, bias_error_loads)
from mhe.problem import VehicleProblem, with_config
from mhe.stages import Bundle
from mhe.window import WindowSolver, build_window

# states the program reads by index (-1 when the model has none)
PROGRAM_STATES = ("e", "n", "u", "yaw", "pitch", "roll", "vx", "vy", "vz", "ax", "wx", "wy",
                  "wz", "road_pitch", "road_roll", "road_yaw", "kappa", "bank_gain")
# the channels the program fills, in the order of the stage data (mhe.problem.VehicleProblem.
# channels): the swarm and GPS always, the others where their slots are not 0
PROGRAM_CHANNELS = ("swarm", "gps", "gyro", "odometry", "wheels", "standstill", "gnss_velocity")

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class VehicleExport:
    """What :func:`export_vehicle` built and wrote."""

    problem: VehicleProblem
    window: WindowSolver | SpecOnly
    functions: StepFunctions | GNFunctions
    generated: Generated
    bundle: Bundle
    seconds: dict


def export_window(problem: VehicleProblem, n_stages: int) -> WindowSolver:
    """The structured, uncompiled window of ``n_stages`` stages (every node reported, so that
    the C step hands out the whole window), built once per call."""
    problem = with_config(problem, compile=False)
    return build_window(problem.spec(n_stages, n_report=n_stages + 1, compile_=False,
                                     expand=False))


def defaults_of(bundle: Bundle) -> Defaults:
    """The parameters of a drive's bundle, to bake in."""
    return Defaults(bundle.cpar, bundle.theta, bundle.sqrt_q, bundle.huber_k, bundle.x_lb,
                    bundle.x_ub, bundle.c_lb, bundle.c_ub)


def level_function(problem: VehicleProblem, name: str) -> ca.Function:
    """``(x, cpar) -> (readings (S,), d readings / d [pitch, roll] (S, 2))``: eq. (7) through the
    swarm channel, for the initial levelling of :func:`mhe.initialise.initialise`."""
    swarm = problem.channels()[0].fn
    model = problem.model
    x = ca.SX.sym("x", model.nx)
    cpar = ca.SX.sym("cpar", swarm.numel_in(1) + 3)        # + the antenna lever arm
    y = swarm(x, cpar[:swarm.numel_in(1)])
    ip, ir = model.index("pitch", "roll")
    jac = ca.jacobian(y, x)
    return ca.Function(name, [x, cpar], [y, ca.densify(ca.horzcat(jac[:, ip], jac[:, ir]))],
                       ["x", "cpar"], ["readings", "jac_pitch_roll"])


def accel_sigma(problem: VehicleProblem, drive: Drive) -> np.ndarray:
    """Per-sample sigma (S,) m/s^2 of each sensor as :meth:`VehicleProblem.bundle` weighs it:
    the noise, floored at the vibration the export drive shows (``noise_floor``)."""
    sig = problem.accel_sigma(drive)
    return np.maximum(sig, problem.noise_floor) if problem.noise_floor.size else sig


def _ids(ids) -> str:
    return "{" + ", ".join('"' + str(i).replace('"', '') + '"' for i in ids) + "}"


def _cpar_offsets(problem: VehicleProblem) -> dict:
    """Where each channel's constants start in ``cpar`` (the channels' ``nc`` in order)."""
    out, at = {}, 0
    for ch in problem.channels():
        out[ch.name] = at
        at += ch.nc
    return out


def aiding_config(problem: VehicleProblem, drive: Drive) -> list[str]:
    """The ``MHE_RUN_*`` constants of the aiding channels (slots 0 for a channel the problem
    does not have; the arrays then hold one placeholder): what
    :meth:`VehicleProblem.bundle` and :mod:`mhe.aiding_channels` take from the swarm and the
    rig (the gyros' ids, sigmas and bias priors, the odometer's delay, sigma and resolution,
    the track width, the standstill detector's settings)."""
    cfg, model = problem.config, problem.model
    names_ = [ch.name for ch in problem.channels()]
    unknown = [n for n in names_ if n not in PROGRAM_CHANNELS]
    if unknown or names_ != [n for n in PROGRAM_CHANNELS if n in names_]:
        raise ValueError(f"the program cannot fill the channels {names_}")
    slots = {ch.name: ch.slots for ch in problem.channels()}
    gy, od, st = problem.gyro, problem.odometer, problem.standstill
    if st is not None and st.source != "can":
        raise ValueError("the exported program detects standstills from the CAN speed only; "
                         "standstill aiding needs the drive's odometry.csv")
    offsets = _cpar_offsets(problem)
    resolution = drive.odometry.resolution_ms if drive.odometry is not None else None
    aid_idx, aid_cal, aid_sigma = aiding_prior(problem)
    g = 0 if gy is None else len(gy.ids)
    lines = [f"#define MHE_RUN_{k}_SLOTS {slots.get(n, 0)}" for k, n in (
        ("GYRO", "gyro"), ("ODO", "odometry"), ("WHEEL", "wheels"), ("STILL", "standstill"),
        ("VEL", "gnss_velocity"))]
    lines += [f"#define MHE_RUN_ANTENNA_CPAR {offsets['gps'] + len(cfg.parameters.vector())}",
              f"#define MHE_RUN_GYRO_NG {g}",
              f"#define MHE_RUN_GYRO_IDS {_ids(gy.ids if gy else [''])}",
              f"#define MHE_RUN_GYRO_SIGMA {_c_array(gy.sigma if gy else [1.0])}",
              f"#define MHE_RUN_GYRO_ORIGIN_CPAR {offsets.get('gyro', -1)}",
              "#define MHE_RUN_GYRO_BIAS_IDX {" + ", ".join(
                  str(i) for i in (model.index(*names.gyro_bias_names(g)) if g else [-1])) + "}",
              f"#define MHE_RUN_GYRO_BIAS_CAL {_c_array(gy.bias_cal if gy else [0.0])}",
              f"#define MHE_RUN_GYRO_BIAS_SIGMA {_c_array(gy.bias_sigma if gy else [0.0])}",
              f"#define MHE_RUN_GYRO_WALK {float(cfg.noise.gyro_walk)!r}",
              f"#define MHE_RUN_ODO_DELAY {float(od.delay_s if od else 0.0)!r}",
              f"#define MHE_RUN_ODO_SIGMA {float(od.sigma if od else 1.0)!r}",
              f"#define MHE_RUN_ODO_RESOLUTION {float(resolution or 0.0)!r}",
              f"#define MHE_RUN_DEAD_BAND {float(aid.ODOMETRY_DEAD_BAND_MS)!r}",
              f"#define MHE_RUN_ZERO_EDGE {float(aid.ODOMETRY_ZERO_EDGE_S)!r}",
              f"#define MHE_RUN_WHEEL_TRACK "
              f"{float(problem.wheels.track_m if problem.wheels else 1.0)!r}",
              f"#define MHE_RUN_WHEEL_SIGMA "
              f"{float(problem.wheels.sigma if problem.wheels else 1.0)!r}",
              f"#define MHE_RUN_STILL_SIGMA {_c_array(st.sigma if st else np.ones(6))}",
              f"#define MHE_RUN_STILL_RATE {float(aid.STANDSTILL_RATE_HZ)!r}",
              f"#define MHE_RUN_STILL_EDGE {float(cfg.standstill.edge_s)!r}",
              f"#define MHE_RUN_STILL_MIN_S {float(cfg.standstill.min_duration_s)!r}",
              f"#define MHE_RUN_VEL_SIGMA {float(cfg.gnss_velocity_sigma_ms)!r}",
              f"#define MHE_RUN_N_AID {len(aid_idx)}",
              "#define MHE_RUN_AID_IDX {" + ", ".join(str(i) for i in aid_idx or [-1]) + "}",
              f"#define MHE_RUN_AID_CAL {_c_array(aid_cal if len(aid_idx) else [0.0])}",
              f"#define MHE_RUN_AID_SIGMA {_c_array(aid_sigma if len(aid_idx) else [0.0])}"]
    return lines


def _bias_loads(problem: VehicleProblem) -> list[str]:
    """The prior's bias-axis-error transform ``T`` off its unit diagonal
    (:func:`mhe.initialise.bias_error_loads`): ``MHE_RUN_N_LOAD`` entries at
    ``(MHE_RUN_LOAD_ROW, MHE_RUN_LOAD_COL)`` with values ``MHE_RUN_LOAD_VAL``."""
    rows, cols, vals = bias_error_loads(problem)
    return [f"#define MHE_RUN_N_LOAD {len(rows)}",
            "#define MHE_RUN_LOAD_ROW {" + ", ".join(str(r) for r in rows or [0]) + "}",
            "#define MHE_RUN_LOAD_COL {" + ", ".join(str(c) for c in cols or [0]) + "}",
            f"#define MHE_RUN_LOAD_VAL {_c_array(vals or [0.0])}"]


def program_config(problem: VehicleProblem, drive: Drive,
                   init: InitialisationConfig = InitialisationConfig()) -> str:
    """The ``MHE_RUN_*`` constants of the driver program: what :meth:`VehicleProblem.bundle` and
    :func:`mhe.initialise.initialise` take from the swarm, the problem and the rig (sensor ids,
    slots per stage, the accelerometer samples per node (block means), their sigma, origin,
    the GPS error model, bias bounds, the initial sigmas, the aiding channels of
    :func:`aiding_config`); the drive-dependent parts (node grid, bias bounds over the
    record's span, the GPS error sigma from the fixes' median sigmas, the odometer's dead-band
    sigmas, the standstills) the program computes from the CSVs."""
    model, cfg = problem.model, problem.config
    sn = model.state_names
    idx = {k: (sn.index(k) if k in sn else -1) for k in PROGRAM_STATES}
    b_idx = model.index(*names.bias_names(problem.vehicle.n_sensors))
    gps_state = sn.index("gps_e") if "gps_e" in sn else -1
    lines = ["/* the driver program's constants (generated) */",
             f"#define MHE_RUN_NS {len(problem.sensor_ids)}",
             f"#define MHE_RUN_SENSOR_IDS {_ids(problem.sensor_ids)}",
             f"#define MHE_RUN_ACCEL_SLOTS {problem.accel_slots}",
             f"#define MHE_RUN_GPS_SLOTS {problem.gps_slots}",
             f"#define MHE_RUN_ACCEL_BLOCK {int(problem.accel_block)}",
             f"#define MHE_RUN_ACCEL_SIGMA {_c_array(accel_sigma(problem, drive))}",
             f"#define MHE_RUN_ORIGIN_DEG {_c_array(drive.origin_deg)}",
             f"#define MHE_RUN_GPS_FRACTION {float(cfg.gps_error.correlated_fraction)!r}",
             f"#define MHE_RUN_GPS_TAU {float(problem.gps_tau_s or 0.0)!r}",
             f"#define MHE_RUN_GPS_STATE {gps_state}",
             f"#define MHE_RUN_BIAS_IDX {{{', '.join(str(i) for i in b_idx)}}}",
             f"#define MHE_RUN_BIAS_CAL {_c_array(problem.bias_cal)}",
             f"#define MHE_RUN_BIAS_SIGMA {_c_array(problem.bias_sigma)}",
             f"#define MHE_RUN_BIAS_BOUND_SIGMA {_c_array(problem.bias_prior_sigma())}",
             f"#define MHE_RUN_BIAS_K {float(cfg.bias_k)!r}",
             f"#define MHE_RUN_BIAS_WALK {float(cfg.noise.accel_walk)!r}",
             f"#define MHE_RUN_SIGMA0 {_c_array([SIGMA.get(k, 0.0) for k in sn])}",
             f"#define MHE_RUN_FIT_S {float(init.fit_s)!r}",
             f"#define MHE_RUN_LEVEL_S {float(init.level_s)!r}",
             f"#define MHE_RUN_MOVING_MS {float(init.moving_ms)!r}",
             f"#define MHE_RUN_DEPART_M {float(init.depart_m)!r}",
             f"#define MHE_RUN_MAX_CLIMB {float(MAX_CLIMB)!r}",
             f"#define MHE_RUN_BANK_GAIN_PRIOR {float(BANK_GAIN_PRIOR_M)!r}"]
    lines += aiding_config(problem, drive) + _bias_loads(problem)
    lines += [f"#define MHE_RUN_I_{k.upper()} {v}" for k, v in idx.items()]
    lines += ["#define MHE_RUN_STATE_NAMES {" + ", ".join(f'"{k}"' for k in sn) + "}"]
    return "\n".join(lines) + "\n"


def export_vehicle(problem: VehicleProblem, bundle: Bundle, out_dir, n_stages: int,
                   shift: int, solver: str = "sqp", prefix: str = "mhe",
                   drive: Drive | None = None,
                   filter_config: FilterConfig = FilterConfig()) -> VehicleExport:
    """Generate the C export of the vehicle window into ``out_dir`` (no build).

    Parameters
    ----------
    problem : VehicleProblem;  bundle : Bundle of the drive that sized it
    out_dir : path
    n_stages : int, window stages ``N``;  shift : int, stages per step (``N % shift == 0``)
    solver : {"sqp", "ipopt", "gn"}
        The window NLP by sqpmethod + qrqp or IPOPT, or ``"gn"``: the Gauss-Newton window of
        :class:`mhe.filter.SlidingWindow` (:mod:`mhe.export.gauss_newton`)
    prefix : str, C name prefix
    drive : Drive or None
        The drive of ``bundle``: with it the folder also gets the program ``<prefix>_run``
        (reads a drive's ``accel.csv`` and ``gps.csv`` of the same rig, and the ``gyro.csv``
        and ``odometry.csv`` of the problem's aiding channels, writes ``trajectory.csv``), its
        rig constants taken from this drive (ValueError for a channel the program cannot
        fill: the standstills of the accelerometers' variance).
    filter_config : FilterConfig
        The Gauss-Newton options (``gn_*``, ``retry``, ``inflate``) of ``solver="gn"``.
    """
    if n_stages < 1 or not 1 <= shift <= n_stages or n_stages % shift:
        raise ValueError(f"need 1 <= shift <= window and window % shift == 0, got window "
                         f"{n_stages}, shift {shift}")
    sec = {}
    tic = time.perf_counter()
    if solver == GN:
        win = SpecOnly(problem.spec(n_stages, n_report=n_stages + 1, compile_=False))
    else:
        win = export_window(problem, n_stages)
    sec["window_s"] = time.perf_counter() - tic
    tic = time.perf_counter()
    if solver == GN:
        fs = gn_functions(win.spec, stage_model(problem, compile_=False), shift, prefix,
                          filter_config)
    else:
        fs = step_functions(win, solver, shift=shift, prefix=prefix)
    sec["functions_s"] = time.perf_counter() - tic
    tic = time.perf_counter()
    driver = None
    if drive is not None:
        driver = {"config": program_config(problem, drive),
                  "functions": (level_function(problem, f"{prefix}_level"),)}
    gen = generate(win, fs, defaults_of(bundle), out_dir, prefix=prefix, driver=driver)
    sec["generate_s"] = time.perf_counter() - tic
    log.info("vehicle export: %s", sec)
    return VehicleExport(problem, win, fs, gen, bundle, sec)
