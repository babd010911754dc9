"""Joint (errors-in-variables) calibration: the reference GPS/INS is itself a noisy measurement of
the motion, and one full-horizon NLP refines the motion together with every sensor's parameters
and the common time offset.

The known-motion formulation (:mod:`calibration.known_motion`) takes the reference's body rate,
and its smoothed derivative as the angular acceleration, as exact. A tactical gyro's white noise
(and the smoothing's lag of the road's fast roll and pitch) then enter every reading through the
lever-arm terms ``alpha x p`` and ``omega x (omega x p)``, and bias and widen the positions.
Here the body rate ``omega(t)`` and the specific force ``f_O(t)`` are B-splines on a knot grid
of about the sample spacing (:mod:`calibration.joint_spline`; the road's roll and pitch carry
content up to ~20 Hz, so coarser knots leave a model error larger than an ADXL355's noise),
with ``alpha = omega'`` exactly; the reference enters through its own residuals weighted by its
noise, every accelerometer sample through eq. (7) at its own time (:mod:`calibration.joint_nlp`,
eq. (J1)). The swarm, a dozen accelerometers spread over metres, measures ``alpha`` far better
than the derivative of a gyro, which is where the gain comes from.
The drive's own gyro axes and odometer, where present, keep their known-motion estimates (they
are fitted against the reference's rate and velocity, which the joint does not refine).

Steps:

1. the known-motion calibration: input checks, faulty-sensor rejection, the starting point
   (parameters and time offset) and its result for the rejected sensors;
2. the spline fit to the reference over the identification window (the motion's start);
3. the NLP (J1) over the usable sensors; the time-offset step is first order, and the
   problem is rebuilt around the new offset while the step exceeds ``OFFSET_TOL_SIGMAS`` of the
   offset's known-motion Cramer-Rao bound (a rebuild changes only the numbers handed to the
   compiled per-sample functions, and the motion's warm start; ``stats["offset_solves"]``
   has each linearisation's build and solve time, iterations and offset step);
4. uncertainty: the Gauss-Newton information ``J^T J`` of the stacked weighted residuals, with
   the motion coefficients eliminated (Schur complement, a sparse factorisation of the
   banded motion block)::

       I_theta = H_tt - H_tm H_mm^-1 H_mt,     H = J^T J                               (JU1)

   with each sensor's rows weighted by the noise the known-motion bound assumes for it (its
   class's, or its own where clearly noisier: the Cramer-Rao bound of the joint problem);
   the reported std scales it by the reduced chi-square of the whole fit::

       cov_std = I_theta^-1 * sum r^2 / (n_r - n_x)                                   (JU2)

   (per-sensor residual RMS are not noise estimates here: the refined motion absorbs part of
   each sensor's noise, unevenly between sensors). Without a class noise the weights are the
   known-motion residual RMS, which the reference's noise inflates: the swarm is then
   under-weighted and the joint estimate stays closer to the known-motion one;
5. validation against the reference (the validation window has no refined motion), and the
   identifiability report of :mod:`calibration.uncertainty`.

Status: the time offset is refined by the structured solve (step 3; held at the known-motion
estimate with IPOPT or under constraints) and the solve is the structured Gauss-Newton of
:mod:`calibration.joint_solver` (backtracking and extrapolating line search, a convergence test
on the decrement in sigma units corrected by the observed rate; IPOPT optional, or as a
polish). The reference's noise comes from :class:`JointConfig`, else from the calibration
config's reference error model (``config.motion.reference_noise``, the one the known-motion
formulation uses; :func:`reference_noise`). On drives whose
identification window leaves positions unidentified (a known-motion start metres off, sigmas of
metres) the solve creeps along the flat directions and may still stop at ``max_iter``
(reported as ``success`` false).
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace

import numpy as np
from threadpoolctl import threadpool_limits

from calibration import outliers
from calibration.config import CalibrationConfig
from calibration.constraints_layer import ConstraintLayer
from calibration.joint_nlp import JointData, JointProblem, JointSolution
from calibration.joint_solver import ConstrainedProblem, solve_structured_constrained
from calibration.joint_spline import UniformSpline
from calibration.known_motion import (calibrate_known_motion, class_noise, split_windows,
                                      validation_rms)
from calibration.motion import REFERENCE_GRADES, ReferenceMotion, ReferenceNoise
from calibration.parameters import SensorParameters
from calibration.result import CalibrationResult, SensorEstimate
from calibration.uncertainty import (constrained_covariance, covariance,
                                     identifiability_flags, sigma_dict)
from models import frames
from models.records import Drive, Swarm

log = logging.getLogger(__name__)

START_SMOOTHING = 100.0      # the start's spline fit to the reference: smoothed, since a spline
                             # through its noisy rate has a derivative far noisier than the
                             # swarm allows (far fewer Gauss-Newton steps; the optimum is the same)
OFFSET_TOL_SIGMAS = 0.5     # stop re-linearising the offset when its step is below this many
                             # of its known-motion Cramer-Rao bound: the step is applied, and
                             # the error it leaves is a fraction of it (0.14 on the seeded
                             # 0.125-s test drive), so below ~0.1 bound
DOMAIN_MARGIN_S = 0.05       # spline domain beyond the first and last sample's reference time


@dataclass(frozen=True)
class JointConfig:
    """Settings of the joint formulation beyond :class:`CalibrationConfig`.

    Attributes
    ----------
    knot_spacing_s : float or None, s, spline knot spacing (None: the reference's sample
        spacing)
    gyro_density_rads_rthz : float or None, rad/s/sqrt(Hz), the reference's angular-rate white
        noise; None: the calibration config's reference error model's
    accel_density_ms2_rthz : float or None, m/s^2/sqrt(Hz), its specific-force white noise;
        None: as the gyro's
    solver : {"structured", "ipopt"}, the reduced Gauss-Newton of
        :mod:`calibration.joint_solver` (the default) or IPOPT on the same NLP (a check)
    max_iter : int, Gauss-Newton iterations
    polish : bool, after the structured solve, IPOPT on the same NLP from its solution (a check
        that it is the NLP's optimum: ``stats["polish"]`` has IPOPT's status, objective and the
        largest parameter change)
    ipopt_max_iter : int;  ipopt_tol : float
    threads : int, threads evaluating the per-sample functions (compiled, they are a small part
        of an iteration; on a shared machine a second thread only contends: 2 took twice as
        long as 1 at a load of 9 on 2 cores)
    compile : bool, evaluate C-compiled copies of the per-sample residual functions (a one-off
        build of a few seconds per sensor count and bias-segment count, cached by content hash
        (:mod:`models.compiled`); several times faster than CasADi's virtual machine, which is
        used when no C compiler works)
    """

    knot_spacing_s: float | None = None
    gyro_density_rads_rthz: float | None = None
    accel_density_ms2_rthz: float | None = None
    solver: str = "structured"
    max_iter: int = 60
    polish: bool = False
    ipopt_max_iter: int = 100
    ipopt_tol: float = 1e-8
    threads: int = 1
    compile: bool = True

    def __post_init__(self):
        if self.knot_spacing_s is not None and not self.knot_spacing_s > 0:
            raise ValueError(f"knot_spacing_s must be positive, got {self.knot_spacing_s}")
        if self.solver not in ("structured", "ipopt"):
            raise ValueError(f"solver must be 'structured' or 'ipopt', got {self.solver!r}")
        for name in ("gyro_density_rads_rthz", "accel_density_ms2_rthz"):
            if getattr(self, name) is not None and not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")


def reference_noise(joint: "JointConfig", motion: ReferenceNoise | None
                    ) -> tuple[float, float, str]:
    """The reference's white-noise densities ``(gyro rad/s/sqrt(Hz), accel m/s^2/sqrt(Hz),
    source)``: the :class:`JointConfig`'s where set, else the calibration config's reference
    error model ``motion`` (``config.motion.reference_noise``), else, for a reference taken as
    exact, the tactical grade's (the joint formulation weighs the reference as a measurement;
    use the known-motion formulation for an exact one). ``source`` is "config", "motion" or
    "tactical default", joined by "+" when mixed."""
    base, base_source = motion, "motion"
    if base is None:
        base, base_source = REFERENCE_GRADES["tactical"], "tactical default"
    out, sources = [], []
    for name in ("gyro_density_rads_rthz", "accel_density_ms2_rthz"):
        value, source = getattr(joint, name), "config"
        if value is None:
            value, source = getattr(base, name), base_source
        if not value > 0:
            raise ValueError(f"the joint formulation needs a positive reference {name}, got "
                             f"{value!r}")
        out.append(float(value))
        sources.append(source)
    return out[0], out[1], "+".join(dict.fromkeys(sources))


@dataclass
class JointMotion:
    """The refined motion over the identification window (reference clock).

    Attributes
    ----------
    spline : UniformSpline;  coef_omega, coef_f : (K, 3) coefficients of ``omega`` (rad/s,
    body rate relative to ENU) and ``f_O`` (m/s^2)
    """

    spline: UniformSpline
    coef_omega: np.ndarray
    coef_f: np.ndarray
    information: np.ndarray | None = None    # (S n_theta, S n_theta) eq. (JU1), motion out

    def omega(self, t) -> np.ndarray:
        """(N, 3) rad/s at reference times ``t``."""
        return self.spline.evaluate(self.coef_omega, t)

    def alpha(self, t) -> np.ndarray:
        """(N, 3) rad/s^2, the rate's exact derivative."""
        return self.spline.evaluate(self.coef_omega, t, 1)

    def f_o(self, t) -> np.ndarray:
        """(N, 3) m/s^2."""
        return self.spline.evaluate(self.coef_f, t)


@dataclass
class _Window:
    t: np.ndarray                # (N,) accelerometer stamps
    xi: np.ndarray               # (N, S) readings of the active sensors
    mask: np.ndarray             # (N, S) usable samples
    segment: np.ndarray
    sigma: np.ndarray            # (S,) weights' noise levels
    ref_t: np.ndarray
    ref_omega: np.ndarray
    ref_f: np.ndarray
    ref_euler: np.ndarray        # unwrapped
    earth_n: np.ndarray
    sigma_g: float
    sigma_f: float
    h: float
    rw_weight: np.ndarray | None = None
    extra: dict = field(default_factory=dict)


def _earth_body(win: _Window, t_ref) -> np.ndarray:
    """``mat_bn Omega_n`` (N, 3) at reference times (attitude linearly interpolated)."""
    eul = np.column_stack([np.interp(t_ref, win.ref_t, win.ref_euler[:, j]) for j in range(3)])
    mat_nb = frames.mat_nb_np(eul[:, 0], eul[:, 1], eul[:, 2])
    return np.einsum("nji,j->ni", mat_nb, win.earth_n)


def _problem_data(win: _Window, dt0: float, spline: UniformSpline | None = None):
    """The spline grid and :class:`JointData` with the samples at reference times ``t + dt0``;
    ``spline``: the grid to keep if it still holds every sample (a re-linearisation then starts
    from the previous solution itself)."""
    t_ref = win.t + dt0
    if spline is None or not spline.t0 <= t_ref[0] <= t_ref[-1] <= spline.t_end:
        # knots on the reference's own sample times where possible, so the first and last
        # coefficients have reference samples at the domain's ends
        i0 = max(int(np.searchsorted(win.ref_t, t_ref[0] - DOMAIN_MARGIN_S)) - 1, 0)
        spline = UniformSpline.covering(float(win.ref_t[i0]), t_ref[-1] + DOMAIN_MARGIN_S,
                                        win.h)
    k_acc, b_acc = spline.basis(t_ref)
    inside = (win.ref_t >= spline.t0) & (win.ref_t <= spline.t_end)
    k_ref, b_ref = spline.basis(win.ref_t[inside])
    weight = np.where(win.mask, 1.0 / win.sigma[None, :], 0.0)
    data = JointData(spline.n_coef, k_acc, b_acc.reshape(len(k_acc), 12), _earth_body(win, t_ref),
                     np.where(win.mask, win.xi, 0.0), weight, win.segment, k_ref, b_ref[:, 0],
                     win.ref_omega[inside], win.ref_f[inside], 1.0 / win.sigma_g,
                     1.0 / win.sigma_f, win.rw_weight)
    return spline, data, inside


def _solve_constrained(problem: JointProblem, layer: ConstraintLayer, poses, x0, a0, bs,
                       max_iter: int, progress) -> tuple[JointSolution, np.ndarray]:
    """Eq. (J1) under the layer's constraints (:func:`solve_structured_constrained`), the time
    offset held; returns the solution and the board variables ``z``."""
    pz = layer.pose_parameters(poses)
    lby, uby = layer.bounds(None)
    cp = ConstrainedProblem(lambda theta, z: layer.evaluate_at(theta, a0, bs, z, pz),
                            layer.lbg, layer.ubg, lby, uby, layer.pose_start(poses))
    res, z = solve_structured_constrained(problem.residual_jacobian, x0, problem.n_motion,
                                          problem.data.n_coef, problem.prox_w,
                                          problem.anchor(x0), problem.n_x - problem.n_motion - 1,
                                          cp, max_iter, progress=progress,
                                          residual=problem.residuals)
    cw, cf, params, delta = problem.unpack(res.x)
    return JointSolution(res.x, cw, cf, params, delta, res.success, res.status, res.iterations,
                         res.objective, res.wall_s), z


def _solve_stats(build_s: float, sol: JointSolution) -> dict:
    """One linearisation's figures: its build and solve times (s), iterations, offset step (s)."""
    return {"build_s": build_s, "solve_s": sol.wall_s, "iterations": sol.iterations,
            "offset_step_s": sol.delta}


def _fail(known: CalibrationResult, status: str, message: str, t0: float) -> CalibrationResult:
    return CalibrationResult(False, status, message, "joint",
                             [SensorEstimate(s.id, status="rejected", reason=message)
                              for s in known.sensors],
                             solve_time_s=time.perf_counter() - t0,
                             stats={"known_motion": known.stats})


def calibrate_joint_detailed(drive: Drive, config: CalibrationConfig = CalibrationConfig(),
                             guess: Swarm | None = None, progress=None,
                             joint: JointConfig = JointConfig(),
                             known: CalibrationResult | None = None
                             ) -> tuple[CalibrationResult, JointMotion | None]:
    """:func:`calibrate_joint` that also returns the refined motion (None on failure).
    ``known``: the known-motion calibration of the same drive and config when already done
    (step 1 is then skipped)."""
    t_start = time.perf_counter()
    report = progress or (lambda fraction, message: None)

    def sub(fraction, message):
        report(0.3 * fraction, f"known motion: {message}")

    if known is None:
        known = calibrate_known_motion(drive, config, guess, sub)  # step 1 (raises bad input)
    t_known = known.solve_time_s
    if not known.success:
        known.formulation = "joint"
        known.message = f"known-motion start failed: {known.message}"
        return known, None
    report(0.3, "joint problem")
    ref = ReferenceMotion(drive.reference, drive.origin_deg, config.motion)
    windows = split_windows(drive, ref, config)
    ids = list(drive.sensor_ids)
    active = [i for i, s in enumerate(known.sensors) if s.ok and s.kind == "accel"]
    x_all = np.asarray(drive.accel, float)[windows.ident][:, active]
    mask = np.isfinite(x_all)
    for k in range(len(active)):
        mask[:, k] &= ~outliers.clipped_mask(x_all[:, k], drive.range_ms2)
    sigma_class = class_noise(drive, config)
    sig = np.array([known.sensors[i].crb_noise_ms2 or sigma_class
                    or known.sensors[i].residual_rms_ms2 for i in active], float)
    rt = np.asarray(drive.reference.t, float)
    ref_rate = 1.0 / float(np.median(np.diff(rt)))
    lat0 = np.radians(drive.origin_deg[0])
    earth_n = (frames.EARTH_RATE * np.array([0.0, np.cos(lat0), np.sin(lat0)])
               if config.motion.earth_rotation else np.zeros(3))
    gyro_density, accel_density, noise_source = reference_noise(joint,
                                                                config.motion.reference_noise)
    rw_weight = None
    if windows.n_bias > 1:
        seg = float(windows.bias_times[1] - windows.bias_times[0])
        rw_weight = np.full(len(active), 1.0 / (2.0 / 3.0 * config.bias_random_walk ** 2 * seg))
    win = _Window(np.asarray(drive.accel_t, float)[windows.ident], x_all, mask, windows.segment,
                  sig, rt, np.asarray(drive.reference.omega_b, float),
                  np.asarray(drive.reference.f_b, float),
                  np.column_stack([np.unwrap(drive.reference.euler[:, 0]),
                                   drive.reference.euler[:, 1:]]), earth_n,
                  gyro_density * np.sqrt(ref_rate), accel_density * np.sqrt(ref_rate),
                  joint.knot_spacing_s or 1.0 / ref_rate, rw_weight)

    params = [SensorParameters(known.sensors[i].position, known.sensors[i].axis,
                               known.sensors[i].scale, known.sensors[i].bias) for i in active]
    layer = poses = None
    if config.constraints:
        # the known-motion start already satisfies them; re-centred on the constrained start
        act_ids = [ids[i] for i in active]
        layer = ConstraintLayer(config.constraints.resolved(act_ids), act_ids, windows.n_bias)
        params, poses = layer.start(params)
    dt = float(known.time_offset_s)
    timing = {"known_motion_s": t_known}
    tic = time.perf_counter()
    spline, data, inside = _problem_data(win, dt)                              # step 2
    coef_w = spline.fit(win.ref_t[inside], win.ref_omega[inside], START_SMOOTHING)
    coef_f = spline.fit(win.ref_t[inside], win.ref_f[inside], START_SMOOTHING)
    problem = JointProblem(data, params, windows.n_bias, joint.ipopt_max_iter, joint.ipopt_tol,
                           joint.threads, with_ipopt=joint.solver == "ipopt" or joint.polish,
                           compile_c=joint.compile)
    x0 = problem.pack(coef_w, coef_f, params)
    timing["build_s"] = time.perf_counter() - tic
    report(0.4, "joint solve")

    def gn_progress(it, obj):
        report(min(0.4 + 0.05 * it, 0.75), f"joint Gauss-Newton {it}: objective {obj:.6g}")

    a0 = np.concatenate([c.axis for c in problem.centres])
    bs = np.concatenate([c.basis.ravel(order="F") for c in problem.centres])
    z_board = np.zeros(0)
    offset_steps, solves = [], []
    build_s = timing["build_s"]
    if layer is None:
        free = config.estimate_time_offset and joint.solver == "structured"
        sol = problem.solve(x0, solver=joint.solver, max_iter=joint.max_iter,
                            progress=gn_progress, free_offset=free)            # step 3
        solves.append(_solve_stats(build_s, sol))
        # the offset's tolerance in its own units: a fraction of its known-motion bound (or
        # the config's absolute tolerance, the larger)
        off_tol = max(config.offset_tolerance_s, OFFSET_TOL_SIGMAS * float(
            known.time_offset_crb_s or 0.0))
        for _ in range(config.max_outer if free else 0):
            # the offset re-linearised: the problem rebuilt at the new offset on the same knot
            # grid, warm from the solution (the motion refitted if the grid had to move)
            offset_steps.append(sol.delta)
            if not sol.success or abs(sol.delta) < off_tol:
                break
            dt += sol.delta
            if abs(dt - config.time_offset_s) > config.max_time_offset_s + 1e-9:
                return _fail(known, "offset_out_of_bounds", "the time offset left its bound "
                             f"(+-{config.max_time_offset_s} s)", t_start), None
            old = JointMotion(spline, sol.coef_omega, sol.coef_f)
            tic = time.perf_counter()
            spline, data, inside = _problem_data(win, dt, old.spline)
            if spline == old.spline:
                coef_w, coef_f = sol.coef_omega, sol.coef_f
            else:
                tk = spline.t0 + spline.h * np.arange(spline.n_coef - 2)
                tk = np.clip(tk, old.spline.t0, old.spline.t_end)
                t_fit = np.union1d(tk, np.clip(win.ref_t[inside], old.spline.t0,
                                               old.spline.t_end))
                coef_w = spline.fit(t_fit, old.omega(t_fit))
                coef_f = spline.fit(t_fit, old.f_o(t_fit))
            params = sol.params
            problem = JointProblem(data, params, windows.n_bias, joint.ipopt_max_iter,
                                   joint.ipopt_tol, joint.threads, with_ipopt=joint.polish,
                                   compile_c=joint.compile)
            x0 = problem.pack(coef_w, coef_f, params)
            build_s = time.perf_counter() - tic
            sol = problem.solve(x0, max_iter=joint.max_iter, progress=gn_progress,
                                free_offset=True)
            solves.append(_solve_stats(build_s, sol))
        if free and sol.success:
            dt += sol.delta
    else:
        sol, z_board = _solve_constrained(problem, layer, poses, x0, a0, bs, joint.max_iter,
                                          gn_progress)
    timing["offset_steps_s"] = offset_steps
    timing["offset_solves"] = solves        # per linearisation: build, solve time, iterations
    timing.update({"solve_s": sol.wall_s, "iterations": sol.iterations,
                   "objective": sol.objective, "solver": joint.solver})
    log.info("joint solve (%s): %s, %d iterations, %.2f s", joint.solver, sol.status,
             sol.iterations, sol.wall_s)
    if not sol.success:
        msg = f"the joint solve failed ({sol.status})"
        if layer is not None:
            bad = layer.violated(sol.params, layer.update_poses(poses, z_board))
            msg += "; constraints left violated: " + (", ".join(map(repr, bad)) or "none")
        return _fail(known, sol.status, msg, t_start), None
    if joint.polish and joint.solver == "structured":
        pol = problem.solve(sol.x, solver="ipopt", anchor=problem.anchor(x0),
                            offset_centre=sol.delta)
        timing["polish"] = {"status": pol.status, "success": pol.success,
                            "iterations": pol.iterations, "objective": pol.objective,
                            "theta_change": np.abs(pol.x - sol.x)[problem.n_motion:-1]}
    params = sol.params
    report(0.8, "uncertainty")

    # step 4: Gauss-Newton information with the motion eliminated (JU1)
    tic = time.perf_counter()
    with threadpool_limits(1):
        ne = problem.normal_equations(sol.x)
        info = problem.reduced_information(ne)
    resid = ne.r
    n_acc = data.xi.size
    r_acc = resid[:n_acc].reshape(len(win.t), len(active))        # row-major: sample, sensor
    lay = problem.layout
    count = mask.sum(axis=0)
    rms = np.sqrt((r_acc ** 2).sum(axis=0) / np.maximum(count, 1)) * sig     # m/s^2
    # the residuals' degrees of freedom: the motion absorbs much of each sensor's noise (its
    # residual RMS is well below its noise), so a per-sensor RMS says little about its noise;
    # the whole fit's reduced chi-square does (JU2)
    n_rows = int(count.sum()) + (len(resid) - n_acc)
    n_free = problem.n_x - 1
    chi2_red = float(resid @ resid) / max(n_rows - n_free, 1)
    if layer is None:
        cov_crb = covariance(info)
    else:
        # eq. (U2) on the manifold of the active constraints, the board variables (no
        # information of their own) appended
        n_t = info.shape[0]
        full = np.zeros((n_t + layer.n_extra, n_t + layer.n_extra))
        full[:n_t, :n_t] = info
        a_act = layer.active_jacobian_at(sol.x[problem.n_motion:-1], a0, bs, z_board,
                                         layer.pose_parameters(poses))
        cov_crb = constrained_covariance(full, a_act)[:n_t, :n_t]
        poses = layer.update_poses(poses, z_board)
        timing["constraints"] = config.constraints.name
        timing["violated_constraints"] = layer.violated(params, poses)
        timing["board_poses"] = [{"position_m": p.position.tolist(),
                                  "rotation": p.rotation.tolist()} for p in poses]
    cov_std = cov_crb * max(chi2_red, 1e-12)
    timing["reduced_chi2"] = chi2_red
    timing["uncertainty_s"] = time.perf_counter() - tic
    report(0.9, "validation")

    # step 5: validation and the report
    val_rms = validation_rms(drive, ref, windows.valid, dict(zip(active, params)), dt)
    sensors, flags = [], []
    n_theta = lay.size
    for i, s in enumerate(known.sensors):
        if i not in active:
            sensors.append(replace(s))
            continue
        k = active.index(i)
        pa = params[k]
        sl = slice(k * n_theta, (k + 1) * n_theta)
        crb = sigma_dict(cov_crb[sl, sl], lay)
        flags += identifiability_flags(ids[i], crb, config.thresholds)
        sensors.append(SensorEstimate(
            ids[i], position=pa.position, axis=pa.axis, scale=pa.scale, bias=pa.bias,
            bias_times=windows.bias_times, std=sigma_dict(cov_std[sl, sl], lay), crb=crb,
            noise_std_ms2=sigma_class, crb_noise_ms2=float(sig[k]),
            residual_rms_ms2=float(rms[k]),
            noise_density_ms2_rthz=s.noise_density_ms2_rthz,
            validation_rms_ms2=val_rms.get(i), n_identification=int(count[k]),
            n_validation=int(len(windows.valid))))
    dt_std, dt_crb = known.time_offset_std_s, known.time_offset_crb_s
    flags += [f for f in known.identifiability if f.parameter == "time_offset"]
    n_rej = len(ids) - len(active)
    timing.update({"n_motion_variables": problem.n_motion, "n_variables": problem.n_x,
                   "n_residuals": int(len(resid)), "knot_spacing_s": win.h,
                   "sigma_gyro_rads": win.sigma_g, "sigma_f_ms2": win.sigma_f,
                   "reference_noise_source": noise_source,
                   "known_motion": known.stats})
    result = CalibrationResult(
        True, sol.status, f"calibrated {len(active)} of {len(ids)} sensors jointly with the "
        f"motion" + (f" ({n_rej} rejected)" if n_rej else ""), "joint", sensors, dt, dt_std,
        dt_crb, flags, known.identification_span_s, known.validation_span_s,
        known.iterations + sol.iterations, time.perf_counter() - t_start, timing,
        odometer=known.odometer)
    report(1.0, "done")
    return result, JointMotion(spline, sol.coef_omega, sol.coef_f, info)


def calibrate_joint(drive: Drive, config: CalibrationConfig = CalibrationConfig(),
                    guess: Swarm | None = None, progress=None, *,
                    joint: JointConfig = JointConfig(),
                    known: CalibrationResult | None = None) -> CalibrationResult:
    """Calibrate every sensor of a drive jointly with the motion (errors in variables).

    Parameters
    ----------
    drive : Drive
        With ``reference`` (NavTrack at ``O_B``) and ``accel`` (N, S).
    config : CalibrationConfig
        As for the known-motion formulation (split, offset, bias model, outlier tests).
    guess : Swarm or None
        A nominal placement (by sensor id), passed to the known-motion start.
    progress : callable(fraction: float, message: str) or None
    joint : JointConfig
        The reference's noise model and the knot grid.
    known : CalibrationResult or None
        The known-motion calibration of the same drive and config, when already done (its
        rejections and estimates are the start).

    Returns
    -------
    CalibrationResult
        ``formulation`` "joint"; ``success`` false (with IPOPT's ``status``) when a solve
        failed. ``stats`` holds the timings (``known_motion_s``, ``build_s``, ``ipopt_s``,
        ``uncertainty_s``) and the problem's size.

    Raises
    ------
    calibration.checks.CalibrationInputError
        No reference, no overlap, too short or too gentle a drive.
    """
    return calibrate_joint_detailed(drive, config, guess, progress, joint, known)[0]


__all__ = ["JointConfig", "JointMotion", "calibrate_joint", "calibrate_joint_detailed"]
