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

from mhe.export.functions import StepFunctions, step_functions
from mhe.export.generate import Defaults, Generated, generate
from mhe.problem import VehicleProblem, with_config
from mhe.stages import Bundle
from mhe.window import WindowSolver, build_window

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class VehicleExport:
    """What :func:`export_vehicle` built and wrote."""

    problem: VehicleProblem
    window: WindowSolver
    functions: StepFunctions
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


def export_vehicle(problem: VehicleProblem, bundle: Bundle, out_dir, n_stages: int,
                   shift: int, solver: str = "sqp", prefix: str = "mhe") -> VehicleExport:
    """Generate the C export of the vehicle window into ``out_dir`` (no build).

    Parameters
    ----------
    problem : VehicleProblem;  bundle : Bundle of the drive that sized it
    out_dir : path
    n_stages : int, window stages ``N``;  shift : int, stages per step (``N % shift == 0``)
    solver : {"sqp", "ipopt"}
    prefix : str, C name prefix
    """
    if n_stages < 1 or not 1 <= shift <= n_stages or n_stages % shift:
        raise ValueError(f"need 1 <= shift <= window and window % shift == 0, got window "
                         f"{n_stages}, shift {shift}")
    sec = {}
    tic = time.perf_counter()
    win = export_window(problem, n_stages)
    sec["window_s"] = time.perf_counter() - tic
    tic = time.perf_counter()
    fs = step_functions(win, solver, shift=shift, prefix=prefix)
    sec["functions_s"] = time.perf_counter() - tic
    tic = time.perf_counter()
    gen = generate(win, fs, defaults_of(bundle), out_dir, prefix=prefix)
    sec["generate_s"] = time.perf_counter() - tic
    log.info("vehicle export: %s", sec)
    return VehicleExport(problem, win, fs, gen, bundle, sec)
