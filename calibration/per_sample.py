"""The per-sample formulation of the known-motion calibration, solved by IPOPT.

The same model and parametrisation as :mod:`calibration.nlp`, but with one residual per sample
and sensor (eq. (7) evaluated ``N S`` times inside the NLP) instead of sufficient statistics.
It exists as the independent reference the statistics are tested against and as the
benchmark's baseline; its cost grows with the sample count, the statistics' does not.
"""
from __future__ import annotations

import functools
import time

import casadi as ca
import numpy as np

from calibration.motion import MotionSamples
from calibration.nlp import NlpSolution
from calibration.parameters import SensorLayout, SensorParameters, axis_from_chart


@functools.lru_cache(maxsize=8)
def _solver(n_samples: int, n_sensors: int, max_iter: int, tol: float):
    lay = SensorLayout(1)
    f = ca.SX.sym("f", 3)
    m = ca.SX.sym("m", 3, 3)
    thetas = [ca.SX.sym(f"theta_{i}", lay.size) for i in range(n_sensors)]
    axes0 = [ca.SX.sym(f"axis0_{i}", 3) for i in range(n_sensors)]
    bases = [ca.SX.sym(f"basis_{i}", 3, 2) for i in range(n_sensors)]
    xi = ca.SX.sym("xi", n_sensors)
    res = []
    for i in range(n_sensors):
        th = thetas[i]
        beta = axis_from_chart(axes0[i], bases[i], th[3:5])
        res.append(xi[i] - (th[5] * ca.dot(beta, f + ca.mtimes(m, th[0:3])) + th[6]))  # eq. (7)
    one = ca.Function("residual", [ca.vertcat(*thetas), ca.vertcat(*axes0),
                                   ca.vertcat(*[ca.vec(b) for b in bases]), f, ca.vec(m), xi],
                      [ca.sumsqr(ca.vertcat(*res))])
    x = ca.MX.sym("x", n_sensors * lay.size)
    pa = ca.MX.sym("axes", 3 * n_sensors)
    pb = ca.MX.sym("bases", 6 * n_sensors)
    pf = ca.MX.sym("f", 3, n_samples)
    pm = ca.MX.sym("m", 9, n_samples)
    px = ca.MX.sym("xi", n_sensors, n_samples)
    w = ca.MX.sym("w")
    total = ca.sum2(one.map(n_samples)(x, pa, pb, pf, pm, px))
    nlp = {"x": x, "f": 0.5 * w * total,
           "p": ca.vertcat(pa, pb, ca.vec(pf), ca.vec(pm), ca.vec(px), w)}
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.max_iter": int(max_iter), "ipopt.tol": float(tol)}
    return ca.nlpsol("cal_per_sample", "ipopt", nlp, opts)


def solve_per_sample(motion: MotionSamples, readings, params: list[SensorParameters], sigmas,
                     max_iter: int = 200, tol: float = 1e-9) -> NlpSolution:
    """Constant-bias calibration of S sensors from per-sample residuals.

    Parameters
    ----------
    motion : MotionSamples (N samples, finite)
    readings : (N, S) m/s^2, finite
    params : S starting parameters (chart centres)
    sigmas : (S,) m/s^2, noise weights (one common weight: their RMS)
    """
    xi = np.asarray(readings, float).reshape(len(motion), -1)
    n, s = xi.shape
    solver = _solver(n, s, max_iter, tol)
    sig = float(np.sqrt(np.mean(np.square(sigmas))))
    p = np.concatenate([np.concatenate([q.axis for q in params]),
                        np.concatenate([q.basis.ravel(order="F") for q in params]),
                        motion.f_o.T.ravel(order="F"),
                        motion.m.transpose(0, 2, 1).reshape(n, 9).T.ravel(order="F"),  # vec(M)
                        xi.T.ravel(order="F"), [1.0 / (sig ** 2 * n * s)]])
    x0 = np.concatenate([q.theta() for q in params])
    lb = np.tile([-50, -50, -50, -1, -1, 0.1, -50], s)
    ub = np.tile([50, 50, 50, 1, 1, 10, 50], s)
    start = time.perf_counter()
    sol = solver(x0=x0, p=p, lbx=lb, ubx=ub)
    wall = time.perf_counter() - start
    st = solver.stats()
    x = np.asarray(sol["x"]).ravel()
    k = SensorLayout(1).size
    new = [q.from_theta(x[i * k:(i + 1) * k]) for i, q in enumerate(params)]
    return NlpSolution(new, 0.0, bool(st.get("success", False)), str(st.get("return_status")),
                       int(st.get("iter_count", -1)), float(sol["f"]), wall)
