"""Generate the C sources of an MHE step into a folder (generate -> build -> load).

The folder gets ``<prefix>_casadi.c/.h`` (CasADi's code generation of the window solve, the
arrival update and the prediction, :mod:`mhe.export.functions`), ``<prefix>_config.h`` (sizes and
the parameters baked in), the thin API ``<prefix>.h/.c`` (``create``, ``step``, ``destroy``),
optionally a driver program, a Makefile, a CMakeLists.txt and a README. Files are only
rewritten when their content changes, and ``problem.sha256`` holds the content hash of
everything that goes into the build, so :func:`mhe.export.build.build` can skip an unchanged
problem (acados' ``is_code_reuse_possible``).
"""
from __future__ import annotations

import hashlib
import logging
import os
import shutil
import string
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from mhe import kalman_c
from mhe.filter import FilterConfig
from mhe.export.functions import StepFunctions
from mhe.export.gauss_newton import GN, KALMAN_SOURCE
from mhe.window import WindowSolver

log = logging.getLogger(__name__)

TEMPLATES = Path(__file__).with_name("templates")
HASH_FILE = "problem.sha256"
FEAS_TOL = 1e-5          # scaled units, as mhe.filter.FEASIBILITY_TOL
DU_TOL = 1e-3            # stationarity of an accepted solve (NLP units)
# CasADi's generated code leaves some parameters unused; the one warning it gives under -Wextra
PRAGMA = ("/* swarmnav: CasADi's generated code has unused parameters (its only warning under\n"
          " * -Wall -Wextra); silenced here so the folder builds with -Werror. */\n"
          "#if defined(__GNUC__)\n#pragma GCC diagnostic ignored \"-Wunused-parameter\"\n"
          "#endif\n")


@dataclass(frozen=True)
class Defaults:
    """Parameters baked into ``<prefix>_default_params`` (a window's fixed inputs)."""

    cpar: np.ndarray
    theta: np.ndarray
    sqrt_q: np.ndarray
    huber_k: float
    x_lb: np.ndarray
    x_ub: np.ndarray
    c_lb: np.ndarray
    c_ub: np.ndarray


@dataclass(frozen=True)
class Generated:
    """What :func:`generate` wrote: the folder, the C prefix, the hash, the files."""

    out_dir: Path
    prefix: str
    solver: str
    digest: str
    files: tuple = field(default_factory=tuple)
    driver: bool = False


def _c_array(v) -> str:
    v = np.atleast_1d(np.asarray(v, float)).ravel()
    if v.size == 0:
        return "{0.0}"
    def one(x):
        if np.isposinf(x):
            return "INFINITY"
        if np.isneginf(x):
            return "-INFINITY"
        return repr(float(x))
    return "{" + ", ".join(one(x) for x in v) + "}"


def config_header(win: WindowSolver, fs: StepFunctions, defaults: Defaults, prefix: str,
                  extra: str = "") -> str:
    """``<prefix>_config.h``: the sizes of the window and the baked-in parameters."""
    sp = win.spec
    n_report = sp.n_report
    if n_report != sp.n_stages + 1:
        raise ValueError(f"the exported window must report every node's covariance "
                         f"(n_report = {sp.n_stages + 1}), got {n_report}")
    if sp.n_stages % fs.shift:
        raise ValueError(f"the window's {sp.n_stages} stages must be a multiple of the shift "
                         f"{fs.shift} (the C step takes one shift of stages per call)")
    d = {"NX": sp.nx, "NW": sp.nw, "NC": sp.nc, "N": sp.n_stages, "SHIFT": fs.shift,
         "ND": sp.n_data, "NCPAR": sp.n_cpar, "NTHETA": sp.n_theta, "NV": sp.nv,
         "NZ_STAGE": sp.nz_stage, "NZ": sp.nz, "NG": sp.ng, "N_REPORT": n_report}
    lines = [f"/* {prefix}_config.h: sizes and baked-in parameters (generated). */",
             f"#ifndef {prefix.upper()}_CONFIG_H", f"#define {prefix.upper()}_CONFIG_H",
             "#include <math.h>", f'#define MHE_SOLVER "{fs.solver_name}"']
    lines += [f"#define MHE_{k} {v}" for k, v in d.items()]
    lines += [f"#define MHE_{k}_A {max(1, v)}" for k, v in (("NCPAR", sp.n_cpar),
                                                            ("NTHETA", sp.n_theta),
                                                            ("NC", sp.nc))]
    lines += [f"#define MHE_X_SCALE {_c_array(sp.x_scale)}",
              f"#define MHE_DEFAULT_CPAR {_c_array(defaults.cpar)}",
              f"#define MHE_DEFAULT_THETA {_c_array(defaults.theta)}",
              f"#define MHE_DEFAULT_SQRT_Q {_c_array(defaults.sqrt_q)}",
              f"#define MHE_DEFAULT_HUBER_K {float(defaults.huber_k)!r}",
              f"#define MHE_DEFAULT_X_LB {_c_array(defaults.x_lb)}",
              f"#define MHE_DEFAULT_X_UB {_c_array(defaults.x_ub)}",
              f"#define MHE_DEFAULT_C_LB {_c_array(defaults.c_lb)}",
              f"#define MHE_DEFAULT_C_UB {_c_array(defaults.c_ub)}",
              f"#define MHE_WITH_COV {int(bool(sp.with_covariance))}",
             f"#define MHE_FEAS_TOL {FEAS_TOL!r}", f"#define MHE_DU_TOL {DU_TOL!r}",
              extra, "#ifndef MHE_INFLATE  /* a predicted window's next prior, x this */",
              f"#define MHE_INFLATE {float(FilterConfig().inflate)!r}", "#endif", "#endif", ""]
    return "\n".join(lines)


def _render(name: str, **subs) -> str:
    return string.Template((TEMPLATES / name).read_text()).substitute(**subs)


def casadi_sources(fs: StepFunctions, prefix: str, work: Path,
                   extra: tuple = ()) -> tuple[str, str]:
    """CasADi's code generation of the exported Functions (and ``extra`` ones):
    ``(c_source, header)``."""
    work.mkdir(parents=True, exist_ok=True)
    cwd = os.getcwd()
    try:
        os.chdir(work)      # CodeGenerator writes into the working folder
        cg = ca.CodeGenerator(f"{prefix}_casadi.c", {"with_header": True})
        for f in (*fs.functions(), *extra):
            cg.add(f)
        cg.generate()
        c_src = Path(f"{prefix}_casadi.c").read_text()
        h_src = Path(f"{prefix}_casadi.h").read_text()
    finally:
        os.chdir(cwd)
    return PRAGMA + c_src, h_src


def _write_if_changed(path: Path, text: str) -> None:
    """Write ``text`` unless the file holds it already (through a temporary name and a rename,
    so that a reader never sees half a file)."""
    if not path.exists() or path.read_text() != text:
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(text)
        os.replace(tmp, path)


def generate(win: WindowSolver, fs: StepFunctions, defaults: Defaults, out_dir,
             prefix: str = "mhe", driver: dict | None = None) -> Generated:
    """Write the C sources, build files and README of an export into ``out_dir``.

    Parameters
    ----------
    win : WindowSolver (or :class:`mhe.filter.SpecOnly` for Gauss-Newton)
    fs : StepFunctions, or :class:`mhe.export.gauss_newton.GNFunctions`, of the same window
        (names ``<prefix>_*``)
    defaults : Defaults
    out_dir : path
    prefix : str, the C prefix
    driver : dict or None
        The driver program (vehicle exports; None: no program): ``config`` (C text appended to
        ``<prefix>_config.h``), ``functions`` (extra CasADi Functions it calls) and the
        substitutions of its template ``mhe_run.c``.
    """
    from mhe.export import build as _build        # the build files belong to build.py
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    first = fs.functions()[0].name()
    if not first.startswith(f"{prefix}_"):
        raise ValueError(f"the functions were built with another prefix ({first})")
    gn = fs.solver_name == GN
    driver = dict(driver) if driver is not None else None
    extra = driver.pop("config", "") if driver else ""
    work = Path(tempfile.mkdtemp(prefix=".casadi.", dir=out))   # one per process
    try:
        c_src, h_src = casadi_sources(fs, prefix, work,
                                      driver.pop("functions", ()) if driver else ())
    finally:
        shutil.rmtree(work, ignore_errors=True)
    files = {f"{prefix}_casadi.c": c_src, f"{prefix}_casadi.h": h_src,
             f"{prefix}_config.h": config_header(win, fs, defaults, prefix,
                                                 fs.config_text() + extra if gn else extra)}
    if gn:          # the Kalman pass of mhe.kalman_c, compiled with the folder
        files[f"{prefix}_{KALMAN_SOURCE}"] = kalman_c.SOURCE.lstrip()
    body = {}
    subs = dict(prefix=prefix, solver=fs.solver_name, guard=f"{prefix.upper()}_H",
                hash="@HASH@")
    body[f"{prefix}.h"] = _render("mhe.h", **subs)
    body[f"{prefix}.c"] = _render("mhe_gn.c" if gn else "mhe.c", **subs,
                                  default_params=_render("mhe_params.c", **subs))
    if driver is not None:
        body[f"{prefix}_run.c"] = _render("mhe_run.c", **subs, **driver)
    files.update(body)
    digest = hashlib.sha256()
    for name in sorted(files):
        digest.update(name.encode() + b"\0" + files[name].encode() + b"\0")
    digest.update(ca.__version__.encode())
    hx = digest.hexdigest()
    files = {k: v.replace("@HASH@", hx[:16]) for k, v in files.items()}
    files[HASH_FILE] = hx + "\n"
    files["Makefile"] = _build.makefile(prefix, fs.solver_name, driver is not None)
    files["CMakeLists.txt"] = _build.cmakelists(prefix, fs.solver_name, driver is not None)
    files["README.md"] = _render("README.md", **subs, n=win.spec.n_stages, shift=fs.shift,
                                 nx=win.spec.nx, nd=win.spec.n_data).replace("@HASH@", hx[:16])
    for name, text in files.items():
        _write_if_changed(out / name, text)
    log.info("generated %s (%s, hash %s)", out, fs.solver_name, hx[:16])
    return Generated(out, prefix, fs.solver_name, hx, tuple(sorted(files)), driver is not None)
