"""The structured path of the C export: the sliding-window Gauss-Newton MHE of
:class:`mhe.filter.SlidingWindow` (``solver="gauss-newton"``) instead of a general NLP solver.

Each window iteration is one forward Kalman and one RTS pass about the iterate (the C source of
:mod:`mhe.kalman_c`, written into the folder as ``<prefix>_kalman_pass.c`` and compiled with
it, calling the BLAS and LAPACK the build links), each stage linearised by CasADi's code
generation of the packed stage function of :class:`mhe.kalman.StageModel`. Two Functions are
generated:

``<prefix>_stage``
    ``(x, ws, dt, d, [theta; sqrt_q; cpar; huber_k]) -> packed``: every stage Jacobian in one
    dense vector (:attr:`mhe.kalman.StageModel.offsets`).
``<prefix>_predict``
    ``(x, dt, theta) -> x_next``: one stage with zero noise (the warm start's new tail).

The options of :class:`mhe.filter.FilterConfig` (tolerance, iterations, the acceptable level,
retry, inflation) and the structural nonzeros of the transition Jacobians (what the pass's
sparse products run over) are baked into ``<prefix>_config.h``. Not in C: the re-initialisation
from GPS of :func:`mhe.reconstruct.gps_reinitialiser` (a failed window is retried cold, then
predicted with an inflated prior), and the numpy recursion :func:`mhe.kalman.forward_backward`
falls back on where a stage's measurements depend on the held noise or a covariance is not
numerically positive definite (the C window then fails, as a failed solve).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from mhe.filter import FilterConfig
from mhe.kalman import BOUND_MARGIN, MIN_DAMPING, StageModel
from mhe.window import WindowSpec

GN = "gn"
KALMAN_SOURCE = "kalman_pass.c"      # the folder's copy of mhe.kalman_c.SOURCE: <prefix>_...


@dataclass(frozen=True)
class GNFunctions:
    """The Functions and constants of a Gauss-Newton export (module docstring)."""

    solver_name: str
    shift: int
    stage: ca.Function
    predict: ca.Function
    model: StageModel
    config: FilterConfig

    def functions(self) -> tuple:
        return (self.stage, self.predict)

    def config_text(self) -> str:
        """The ``MHE_GN_*`` constants of ``<prefix>_config.h``."""
        return gn_config(self.model, self.config)


def _ints(v) -> str:
    v = [int(i) for i in np.atleast_1d(v)]
    return "{" + ", ".join(map(str, v or [0])) + "}"


def gn_config(model: StageModel, config: FilterConfig) -> str:
    """Sizes and offsets of the packed stage vector, the transition Jacobians' nonzero
    patterns (CSR) and the iteration's options."""
    o = model.offsets
    (f_ptr, f_idx), (g_ptr, g_idx) = model.patterns
    acceptable = -1.0 if config.gn_acceptable is None else float(config.gn_acceptable)
    lines = ["/* the Gauss-Newton window (generated) */",
             "#define MHE_GAUSS_NEWTON 1",
             f"#define MHE_GN_NE {model.ne}", f"#define MHE_GN_NPACK {int(o[-1])}",
             f"#define MHE_GN_NCONST {model.n_const}"]
    lines += [f"#define MHE_GN_O_{k} {int(v)}"
              for k, v in zip(("E", "JX", "JW", "EW", "XN", "FX", "FW"), o[:-1])]
    lines += [f"#define MHE_GN_F_PTR {_ints(f_ptr)}", f"#define MHE_GN_F_IDX {_ints(f_idx)}",
              f"#define MHE_GN_G_PTR {_ints(g_ptr)}", f"#define MHE_GN_G_IDX {_ints(g_idx)}",
              f"#define MHE_GN_TOL {float(config.gn_tol)!r}",
              f"#define MHE_GN_MAX_ITER {int(config.gn_max_iter)}",
              f"#define MHE_GN_ACCEPTABLE {acceptable!r}   /* < 0: none */",
              f"#define MHE_GN_RETRY {int(bool(config.retry))}",
              f"#define MHE_INFLATE {float(config.inflate)!r}",
              f"#define MHE_GN_MIN_DAMPING {float(MIN_DAMPING)!r}",
              f"#define MHE_GN_BOUND_MARGIN {float(BOUND_MARGIN)!r}"]
    return "\n".join(lines) + "\n"


def gn_functions(spec: WindowSpec, model: StageModel, shift: int, prefix: str = "mhe",
                 config: FilterConfig = FilterConfig(solver="gauss-newton")) -> GNFunctions:
    """The Functions of a Gauss-Newton export of the window ``spec``.

    Parameters
    ----------
    spec : WindowSpec of the window (its step, sizes and state scale)
    model : StageModel, not compiled (``compile_=False``: its ``fn`` is generated)
    shift : int, stages per step (1..N)
    prefix : str, C name prefix
    config : FilterConfig, the iteration's options (its ``shift`` is replaced by ``shift``)
    """
    if model.library is not None:
        raise ValueError("the stage model is compiled (an external .so Function cannot be "
                         "code-generated): build it with compile_=False")
    if not 1 <= shift <= spec.n_stages:
        raise ValueError(f"shift must be in 1..{spec.n_stages}, got {shift}")
    fn = model.fn
    ins = fn.sx_in()
    stage = ca.Function(f"{prefix}_stage", ins, fn.call(ins), ["x", "ws", "dt", "d", "const"],
                        ["packed"])
    x, dt, theta = ca.SX.sym("x", spec.nx), ca.SX.sym("dt"), ca.SX.sym("theta", spec.n_theta)
    predict = ca.Function(f"{prefix}_predict", [x, dt, theta],
                          [ca.densify(spec.step(x, ca.DM.zeros(spec.nw), dt, theta))],
                          ["x", "dt", "theta"], ["x_next"])
    cfg = FilterConfig(shift=shift, retry=config.retry, inflate=config.inflate,
                       solver="gauss-newton", gn_max_iter=config.gn_max_iter,
                       gn_tol=config.gn_tol, gn_acceptable=config.gn_acceptable)
    return GNFunctions(GN, shift, stage, predict, model, cfg)
