"""Known-motion calibration: the reference gives the motion, the horizon reduces to
sufficient statistics, and one small IPOPT NLP finds every sensor's parameters.

Steps (each a function of the modules named):

1. checks (:mod:`calibration.checks`): a reference, overlapping samples, a long and lively
   enough identification window; the first ``split`` of the overlap identifies, the rest
   validates;
2. raw-reading screening (:mod:`calibration.outliers`): dead, stuck, saturating sensors;
3. motion terms at every accelerometer sample's own time (:mod:`calibration.motion`) and
   per-sensor statistics (:mod:`calibration.statistics`). The reference is a noisy
   measurement of the motion (errors in variables): with its noise model
   (:class:`calibration.motion.ReferenceNoise`, by default a tactical-grade unit) the
   statistics are taken per frequency band, each band weighted by the sensor's residual
   density there (its own noise plus the reference's specific-force noise and its
   differentiated gyro noise times the lever arm, eq. (B1)), and corrected for the bias the
   regressor noise causes (eq. (B2)); every solve below uses them unchanged, and the
   information of eq. (U1) on them is the errors-in-variables bound (the motion-known bound
   is kept beside it as ``crb_known_motion``);
4. coarse start without a guess (:mod:`calibration.initial`), or the better of it and the
   guess; a first offset estimate, the median of the sensors' linear ones;
5. per-sensor NLPs at that offset (:mod:`calibration.nlp`, one solver reused for every
   sensor) and the residual and pose tests, which reject noisy and misplaced sensors;
6. the time offset, common to all sensors, by a first-order expansion in ``dt`` with the
   derivative motion terms inside one NLP over all usable sensors; the motion is then
   re-interpolated at the new offset and the NLP re-solved until the step is below
   ``offset_tolerance_s`` (a Gauss-Newton iteration on the offset);
7. uncertainty (:mod:`calibration.uncertainty`), validation residuals, identifiability report.
   The sensor's own noise, for the noisy-sensor test, the std and the validation figure, is
   estimated from its residual with the reference's modelled share removed (eq. (B3)); as a
   density it is reported where its standard deviation (eq. (B5)) is below
   ``DENSITY_MAX_REL_STD``. Beside the bound, eq. (U3) predicts the joint formulation's
   (``crb_motion_refined``), from the same statistics.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from calibration import checks, outliers
from calibration.aiding import AidingSensors
from calibration.config import CalibrationConfig
from calibration.constraints import check as check_constraints
from calibration.constraints_layer import ConstraintLayer
from calibration.initial import best_start, coarse_parameters, guess_start
from calibration.motion import MotionSamples, ReferenceMotion
from calibration.nlp import build_constrained_nlp, build_nlp
from calibration.parameters import SensorParameters
from calibration.result import CalibrationResult, IdentifiabilityFlag, SensorEstimate
from calibration.statistics import (band_statistics, chunk_statistics, feature_matrix,
                                    swarm_statistics)
from calibration.uncertainty import (MANOEUVRES, coefficient_jacobian, constrained_covariance,
                                     correlation_inflation, covariance, identifiability_flags,
                                     information_matrix, sigma_dict, swarm_information)
from models.records import Drive, Swarm
from models.swarm import readings_np

log = logging.getLogger(__name__)
COARSE_OFFSET_STEP_S = 0.2     # largest offset step taken from the coarse linear estimate
SHIFT_LIMIT_S = 2e-3           # offset steps up to this: eq. (B4) on the band statistics
SIGMA_FLOOR = 0.5              # std's noise: at least this fraction of the class noise
NOISIER_THAN_CLASS = 1.2       # a kept sensor this much noisier than its class: its own noise
#                                is the bound's (a chip's noisier z axis; eq. (B3)'s estimate
#                                is good to a fraction of a percent on a drive of minutes)
DENSITY_MAX_REL_STD = 0.1     # a sensor's noise density is written when eq. (B5) puts its
#                                standard deviation below this fraction
REWEIGHTS = 2                  # per-sensor solves re-weighted with the sensor's own eq. (B1)
# the weighting of a sensor not yet solved: a lever arm of 1 m across a unit axis (eq. (B1))
NOMINAL = SensorParameters(np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]))


class WindowStatistics:
    """The statistics of the identification window at one time offset.

    With a reference noise model (``noise``, :class:`calibration.motion.MotionNoise`) they are
    the band statistics of eq. (B2), weighted per sensor by its eq.-(B1) density and
    corrected for the regressor errors; without, the plain eq. (S1) ones.
    """

    def __init__(self, motion: MotionSamples, readings, masks, windows: "Windows",
                 with_rate: bool, noise, rate_hz: float, correct: bool = True):
        self.noise = noise
        self.correct = correct
        if noise is None:
            self.plain = swarm_statistics(motion, readings, masks, windows.segment,
                                          windows.n_bias, with_rate)
            self.bands = None
        else:
            self.plain = None
            self.bands = band_statistics(motion, readings, masks, windows.segment,
                                         windows.n_bias, with_rate, noise, rate_hz)

    def shifted(self, delta_s: float) -> "WindowStatistics":
        """The same window with the motion delayed by ``delta_s`` (band statistics only:
        :meth:`calibration.statistics.BandStatistics.shifted`)."""
        out = object.__new__(WindowStatistics)
        out.noise, out.plain, out.bands = self.noise, None, self.bands.shifted(delta_s)
        out.correct = self.correct
        return out

    def sensor(self, i: int, params: SensorParameters | None, sigma: float,
               correct: bool = True):
        """Sensor ``i``'s statistics (eq. (B2) weights for ``params`` and noise ``sigma``)."""
        if self.bands is None:
            return self.plain[i]
        return self.bands.sensor(i, params if params is not None else NOMINAL, sigma,
                                 self.noise, correct and self.correct)

    def residual_rms(self, i: int, params: SensorParameters, sigma: float) -> float:
        """The sensor's own noise (m/s^2) from its residual at ``params``: eq. (B3) with a
        reference noise model (the reference's modelled share removed), the plain residual
        RMS without."""
        if self.bands is None:
            st = self.plain[i]
            st = st.without_rate() if st.with_rate else st
            return st.rms(params.coefficients(with_rate=False))
        return float(np.sqrt(self.bands.noise_estimate(i, params, self.noise)))

    def noise_rel_std(self, i: int, params: SensorParameters, sigma: float) -> float:
        """The relative standard deviation of :meth:`residual_rms` as the sensor's noise
        ``sigma`` (m/s^2): eq. (B5) (plain residuals: ``1 / sqrt(2 N)``)."""
        var = max(float(sigma) ** 2, 1e-30)
        if self.bands is None:
            return float(1.0 / np.sqrt(2.0 * max(self.plain[i].count, 1)))
        return 0.5 * self.bands.noise_estimate_std(i, params, self.noise, var) / var

    def test_rms(self, i: int, params: SensorParameters, sigma: float) -> float:
        """The figure the noisy-sensor test compares (m/s^2): the smaller of eq. (B3) and the
        whitened residual RMS (each band weighted by ``sigma^2 / V``). A white-noise excess
        raises both; a misfit at low frequency (a constraint the data contradict, say) raises
        eq. (B3), which weighs those bands most, but not the whitened RMS."""
        b3 = self.residual_rms(i, params, sigma)
        if self.bands is None:
            return b3
        st = self.sensor(i, params, sigma, correct=False)
        st = st.without_rate() if st.with_rate else st
        return min(b3, st.rms(params.coefficients(with_rate=False)))

    def known_motion(self, i: int):
        """The unweighted, uncorrected statistics (the motion taken as exact)."""
        if self.bands is None:
            return self.plain[i]
        return self.bands.sensor(i, None, 1.0, None)


@dataclass
class Windows:
    """The identification and validation samples of a drive (indices into ``accel``)."""

    ident: np.ndarray
    valid: np.ndarray
    segment: np.ndarray          # (len(ident),) bias segment of each identification sample
    n_bias: int
    bias_times: np.ndarray       # (n_bias + 1,) s


def class_noise(drive: Drive, config: CalibrationConfig) -> float | None:
    """Per-sample noise (m/s^2) of the sensor class: the configured value, or the drive's noise
    density read as continuous white noise sampled at the rate, ``density * sqrt(rate)`` (the
    simulator's convention, :func:`models.sim.sensors.white_noise_std`), or None."""
    if config.noise_std_ms2 is not None:
        return float(config.noise_std_ms2)
    if drive.noise_density_ms2_rthz:
        return float(drive.noise_density_ms2_rthz * np.sqrt(drive.accel_rate_hz))
    return None


def split_windows(drive: Drive, reference: ReferenceMotion, config: CalibrationConfig) -> Windows:
    """Eq.-free bookkeeping: the overlap, its split, and the bias segments."""
    margin = abs(config.time_offset_s) + (config.max_time_offset_s
                                          if config.estimate_time_offset else 0.0)
    t = np.asarray(drive.accel_t, float)
    inside = checks.overlap_mask(t, reference.t_start, reference.t_end, margin)
    checks.check_overlap(inside, t, reference.t_start, reference.t_end)
    idx = np.flatnonzero(inside)
    t_split = t[idx[0]] + config.split * (t[idx[-1]] - t[idx[0]])
    ident, valid = idx[t[idx] <= t_split], idx[t[idx] > t_split]
    checks.check_duration(t[ident], config.min_identification_s)
    t0, t1 = t[ident[0]], t[ident[-1]]
    if config.bias_segment_s is None:
        k = 1
    else:
        k = max(1, int(np.ceil((t1 - t0) / config.bias_segment_s - 1e-9)))
    edges = np.linspace(t0, t1, k + 1)
    segment = np.clip(np.searchsorted(edges, t[ident], side="right") - 1, 0, k - 1)
    return Windows(ident, valid, segment, k, edges)


def _rw_variance(config: CalibrationConfig, windows: Windows, n: int):
    if windows.n_bias == 1:
        return None
    seg = float(windows.bias_times[1] - windows.bias_times[0])
    # variance of the difference of the means of a random walk over adjacent segments: 2 q T / 3
    return np.full(n, 2.0 / 3.0 * config.bias_random_walk ** 2 * seg)


def _linear_cost(ws: "WindowStatistics", active, sigmas) -> float:
    """Sum over ``active`` sensors of the linear least-squares cost ``j*`` (eq. (S2)) of the
    base features, each over its noise ``sigmas[i]`` squared (weights of :data:`NOMINAL`)."""
    total = 0.0
    for i in active:
        st = ws.sensor(i, None, sigmas[i])
        st = st.without_rate() if st.with_rate else st
        total += st.reduced()[2] / sigmas[i] ** 2
    return total


def _failure(status: str, message: str, ids, t0: float, **kw) -> CalibrationResult:
    return CalibrationResult(False, status, message, "known",
                             [SensorEstimate(i, status="rejected", reason=message) for i in ids],
                             solve_time_s=time.perf_counter() - t0, **kw)


def _alternating_step(single, stats, params, active, rms, rw_var, bound):
    """Per-sensor solves at the current offset, then the offset step minimising the summed
    weighted cost (S1) along the rate features: ``dt = sum (h.v - w0 G v) / sum v G v`` with
    ``v`` the coefficients' derivative in ``dt`` (eq. A2). Returns ``(step, status, ok)``."""
    num = den = 0.0
    status = "Solve_Succeeded"
    for i in active:
        base = stats[i].without_rate()
        sol = single.solve([base], [params[i]], [max(rms[i], 1e-9)],
                           None if rw_var is None else rw_var[i:i + 1])
        if not sol.success:
            return 0.0, sol.status, False
        params[i] = sol.params[0]
        w0 = params[i].coefficients(0.0, True)
        v = params[i].coefficients(1.0, True) - w0
        g, h = stats[i].gram, stats[i].moment
        wgt = 1.0 / max(rms[i], 1e-9) ** 2
        num += wgt * (h @ v - w0 @ g @ v)
        den += wgt * (v @ g @ v)
    step = float(np.clip(num / den, -bound, bound)) if den > 0 else 0.0
    return step, status, True


def manifold_covariance(info: np.ndarray, layer: ConstraintLayer, params, poses,
                        with_offset: bool, extra_rows=None) -> np.ndarray:
    """Eq. (U2) for ``info`` over ``[theta_1 .. theta_S, (odometer), (dt)]`` (eq. U1): the
    board variables (no information of their own) appended, the covariance on the manifold of
    the layer's active constraints (and of ``extra_rows`` (m, n) over ``info``'s own columns,
    the odometer's), and the ``[theta, (odometer), dt]`` block returned."""
    n = info.shape[0]
    full = np.zeros((n + layer.n_extra, n + layer.n_extra))
    full[:n, :n] = info
    jac = layer.active_jacobian(params, poses)             # columns [theta, z]
    n_theta = len(params) * layer.n_theta
    a = np.zeros((len(jac), n + layer.n_extra))
    a[:, :n_theta] = jac[:, :n_theta]
    a[:, n:] = jac[:, n_theta:]
    if extra_rows is not None and len(extra_rows):
        more = np.zeros((len(extra_rows), n + layer.n_extra))
        more[:, :n] = extra_rows
        a = np.vstack([a, more])
    return constrained_covariance(full, a)[:n, :n]


def _rw_with(rw_var, active, aid):
    """The bias-step variances of the ``active`` accelerometers, then of the gyros (or None)."""
    if rw_var is None:
        return None
    return np.concatenate([rw_var[active], aid.rw_variance() if aid is not None else []])


def _constrained_common(config, restat, stats, params, active, rms, rw_var, dt, ids,
                        aid=None):
    """The common solve under ``config.constraints`` over the ``active`` sensors: the offset
    re-linearised as in the unconstrained loop (or held, without offset estimation). Updates
    ``stats``, ``params`` and ``rms`` in place (``restat(dt)`` gives the
    :class:`WindowStatistics` at an offset, ``restat.sigma`` the weighting noise and
    ``restat.n_bias`` the bias segments); returns ``(dt, layer, poses, status, iterations,
    ipopt_iterations)`` or a failed :class:`CalibrationResult` (an infeasible set names the
    constraints it leaves violated). ``aid`` (:class:`calibration.aiding.AidingSensors`):
    the gyros, after the accelerometers in the layer, and the odometer join the solve."""
    rate_terms = config.estimate_time_offset
    act_ids = [ids[i] for i in active]
    n_g = aid.n_gyros if aid is not None else 0
    odometer = aid is not None and aid.has_odometer
    all_ids = act_ids + (aid.gyro_ids if aid is not None else [])
    layer = ConstraintLayer(config.constraints.resolved(all_ids, act_ids), all_ids,
                            restat.n_bias, aid.gyro_ids if aid is not None else ())
    nlp = build_constrained_nlp(layer, rate_terms, config.ipopt_max_iter, config.ipopt_tol,
                                odometer)
    start, poses = layer.start([params[i] for i in active] + (aid.params if n_g else []))
    for i, pa in zip(active, start):
        params[i] = pa
    if n_g:
        aid.params = start[len(active):]
    iterations = ipopt_iters = 0
    status = "Solve_Succeeded"
    for _ in range(config.max_outer if rate_terms or odometer else 1):
        sig = [max(rms[i], 1e-9) for i in active]
        use = [stats[i] if rate_terms else stats[i].without_rate() for i in active]
        if n_g:
            sig += aid.sigmas
            use += [st if rate_terms else st.without_rate() for st in aid.gyro_stats]
        sol = nlp.solve(use, [params[i] for i in active] + (aid.params if n_g else []), poses,
                        sig, _rw_with(rw_var, active, aid), config.max_time_offset_s,
                        aid.odometer_term() if odometer else None)
        iterations += 1
        ipopt_iters += sol.iterations
        status = sol.status
        if not sol.success or sol.violated:
            bind = ", ".join(repr(v) for v in sol.violated) or "none reported"
            kind = ("infeasible" if "Infeasible" in sol.status or sol.violated
                    else "failed")
            msg = (f"IPOPT: the constrained problem is {kind} ({sol.status}); constraints "
                   f"left violated: {bind}")
            fail = _failure(sol.status if sol.status != "Solve_Succeeded" else "infeasible",
                            msg, ids, 0.0, iterations=iterations,
                            stats={"violated_constraints": list(sol.violated)})
            return fail
        for i, pa in zip(active, sol.params):
            params[i] = pa
        if aid is not None:
            aid.take(sol.params[len(active):], sol.odometer)
        poses = sol.poses
        if not rate_terms:
            if aid is None or abs(aid.delay_step) < config.offset_tolerance_s:
                break
            aid.restat(dt)
            aid.update_sigmas()
            continue
        dt += sol.dt_step
        if abs(dt - config.time_offset_s) > config.max_time_offset_s + 1e-9:
            return _failure("offset_out_of_bounds", f"the time offset left its bound "
                            f"(+-{config.max_time_offset_s} s)", ids, 0.0)
        ws = restat(dt)
        for i in active:
            stats[i] = ws.sensor(i, params[i], restat.sigma[i])
            rms[i] = ws.residual_rms(i, params[i], restat.sigma[i])
        if aid is not None:
            aid.restat(dt)
            aid.update_sigmas()
        if abs(sol.dt_step) < config.offset_tolerance_s and (
                aid is None or abs(aid.delay_step) < config.offset_tolerance_s):
            break
    if not rate_terms:
        ws = restat(dt)
        for i in active:
            rms[i] = ws.residual_rms(i, params[i], restat.sigma[i])
    return dt, layer, poses, status, iterations, ipopt_iters


def validation_rms(drive: Drive, ref: ReferenceMotion, valid_idx, params: dict,
                   dt: float, noise=None, sigmas: dict | None = None) -> dict:
    """Validation residual RMS (m/s^2) per sensor column: the readings of the held-back
    samples ``valid_idx`` against eq. (7) with the estimated ``params`` (``{column:
    SensorParameters}``) and the reference's motion at time offset ``dt``; samples that are
    missing or clipped at the range are left out. Returns ``{column: rms}``.

    With ``noise`` (:class:`calibration.motion.MotionNoise`) the figure is the sensor's own
    noise estimated from that residual by eq. (B3) (the reference's modelled share removed),
    comparable with the sensor class's noise even where the reference's angular-acceleration
    noise, times the lever arm, dominates the raw residual; without, the raw residual RMS
    against the smoothed motion. ``sigmas`` is accepted for the caller's bookkeeping."""
    out = {}
    if not len(valid_idx) or not params:
        return out
    cols = list(params)
    x_val = np.asarray(drive.accel, float)[valid_idx]
    if noise is not None and sigmas is not None and len(valid_idx) > 16:
        mv = ref.at(drive.accel_t[valid_idx], dt)
        ok = np.isfinite(x_val)
        for i in cols:
            ok[:, i] &= ~outliers.clipped_mask(x_val[:, i], drive.range_ms2)
        bands = band_statistics(mv, x_val[:, cols], ok[:, cols], np.zeros(len(mv), int), 1,
                                False, noise, float(drive.accel_rate_hz))
        for k, i in enumerate(cols):
            pa = params[i]
            one = SensorParameters(pa.position, pa.axis, pa.scale, pa.bias[-1:])
            if bands.n_samples[k]:
                out[i] = float(np.sqrt(bands.noise_estimate(k, one, noise)))      # (B3)
        return out
    mv = ref.at(drive.accel_t[valid_idx], dt, smoothed=True)
    pred = readings_np(mv.f_o, mv.m, [params[i].position for i in cols],
                       [params[i].axis for i in cols], [params[i].bias[-1] for i in cols],
                       [params[i].scale for i in cols])
    for k, i in enumerate(cols):
        ok = np.isfinite(x_val[:, i]) & ~outliers.clipped_mask(x_val[:, i], drive.range_ms2)
        if ok.any():
            out[i] = float(np.sqrt(np.mean((x_val[ok, i] - pred[ok, k]) ** 2)))
    return out


def calibrate_known_motion(drive: Drive, config: CalibrationConfig = CalibrationConfig(),
                           guess: Swarm | None = None, progress=None) -> CalibrationResult:
    """Calibrate every sensor of a drive against its reference (the known-motion formulation).

    Parameters
    ----------
    drive : Drive
        With ``reference`` (NavTrack at ``O_B``) and ``accel`` (N, S).
    config : CalibrationConfig
    guess : Swarm or None
        A nominal placement (by sensor id). It is one candidate start beside the coarse
        initialisation, and sensors far from it are rejected.
    progress : callable(fraction: float, message: str) or None

    Returns
    -------
    CalibrationResult
        ``success`` false (with IPOPT's ``status``) when the common solve failed.

    Raises
    ------
    calibration.checks.CalibrationInputError
        No reference, no overlap, too short or too gentle a drive.
    """
    # every matrix here is small: one BLAS thread is several times faster than many
    with threadpool_limits(1):
        return _calibrate_known_motion(drive, config, guess, progress)


def _calibrate_known_motion(drive: Drive, config: CalibrationConfig, guess: Swarm | None,
                            progress) -> CalibrationResult:
    t_start = time.perf_counter()
    report = progress or (lambda fraction, message: None)
    checks.check_drive(drive)
    ids = list(drive.sensor_ids)
    constraints = config.constraints
    if constraints:
        check_constraints(constraints, ids, drive.gyro.sensor_ids if drive.gyro else (),
                          drive.odometry is not None)
    n_s = len(ids)
    ref = ReferenceMotion(drive.reference, drive.origin_deg, config.motion)
    win = split_windows(drive, ref, config)
    t_id = drive.accel_t[win.ident]
    x_id = np.asarray(drive.accel, float)[win.ident]
    rate = float(drive.accel_rate_hz)
    sigma_class = class_noise(drive, config)
    noise = ref.noise()
    correct = config.motion.attenuation_correction
    timing = {}
    report(0.05, "screening readings")

    reasons: list[str | None] = [outliers.screen_readings(x_id[:, i], rate, drive.range_ms2,
                                                          config.outliers) for i in range(n_s)]
    masks = np.isfinite(x_id)
    for i in range(n_s):
        masks[:, i] &= ~outliers.clipped_mask(x_id[:, i], drive.range_ms2)

    dt = float(config.time_offset_s)
    rate_terms = config.estimate_time_offset
    tic = time.perf_counter()
    motion = ref.at(t_id, dt)
    timing["motion_s"] = time.perf_counter() - tic
    checks.check_excitation(motion.f_o, config.min_excitation_ms2)
    tic = time.perf_counter()
    ws = WindowStatistics(motion, x_id, masks, win, rate_terms, noise, rate, correct)
    timing["statistics_s"] = time.perf_counter() - tic
    sig_w: dict[int, float] = {}           # the noise each sensor's weights assume (eq. (B1))
    for i in range(n_s):
        if sigma_class is not None:
            sig_w[i] = sigma_class
        else:   # unknown class: start from the plain residual (an overestimate), then refine
            plain = ws.known_motion(i)
            plain = plain.without_rate() if plain.with_rate else plain
            sig_w[i] = max(np.sqrt(plain.reduced()[2] / max(plain.count, 1)), 1e-9)
    stats = {i: ws.sensor(i, None, sig_w[i]) for i in range(n_s)}
    active = [i for i in range(n_s) if reasons[i] is None]
    if not active:
        return _failure("no_usable_sensor", "every sensor failed the reading checks", ids,
                        t_start)
    report(0.15, "coarse initialisation")

    # step 4: coarse start (eq. I1), the guess as a second candidate
    params: dict[int, SensorParameters] = {}
    dts = []
    for i in active:
        p0, dti = coarse_parameters(stats[i])
        cands = [p0]
        if guess is not None and ids[i] in guess.ids:
            g = guess.by_id(ids[i])
            cands.append(guess_start(stats[i], g.position_m, g.axis))
        params[i] = best_start(stats[i], cands)
        dts.append(dti)
    if rate_terms:
        # the first-order step is only trusted so far; the common solve iterates on
        # (kept only if it lowers the swarm's linear least-squares cost, eq. (S2)'s j*: the
        # lever-arm-free estimate can be tens of ms off on a lively drive)
        step = min(COARSE_OFFSET_STEP_S, config.max_time_offset_s)
        trial = dt + float(np.clip(np.median(dts), -step, step))
        ws_trial = WindowStatistics(ref.at(t_id, trial), x_id, masks, win, rate_terms, noise,
                                    rate, correct)
        if _linear_cost(ws_trial, active, sig_w) < _linear_cost(ws, active, sig_w):
            dt, ws = trial, ws_trial
    report(0.3, "per-sensor solves")

    # step 5: per-sensor NLPs at fixed offset, residual and pose tests
    single = build_nlp(1, win.n_bias, False, config.ipopt_max_iter, config.ipopt_tol)
    rw_var = _rw_variance(config, win, n_s)
    rms = {}
    ipopt_iters = 0
    failed_status = None
    for i in active:
        # with the offset estimated the common solve re-weights anyway: one pass here
        for rep in range(REWEIGHTS if noise is not None and not rate_terms else 1):
            stats[i] = ws.sensor(i, params[i], sig_w[i])
            base = stats[i].without_rate() if rate_terms else stats[i]
            sol = single.solve([base], [params[i]], [sig_w[i]],
                               None if rw_var is None else rw_var[i:i + 1])
            ipopt_iters += sol.iterations
            if not sol.success:
                reasons[i] = f"solver failed on this sensor (IPOPT status {sol.status})"
                failed_status = sol.status
                break
            params[i] = sol.params[0]
            rms[i] = ws.residual_rms(i, params[i], sig_w[i])
            if sigma_class is None and noise is not None:
                sig_w[i] = max(rms[i], 1e-9)
        if reasons[i] is None:
            stats[i] = ws.sensor(i, params[i], sig_w[i])
    active = [i for i in active if reasons[i] is None]
    if not active and failed_status is not None:
        return _failure(failed_status, f"IPOPT failed on every sensor ({failed_status})", ids,
                        t_start)
    if active:
        test = {i: ws.test_rms(i, params[i], sig_w[i]) for i in active}
        level = outliers.reference_level([test[i] for i in active], sigma_class)
        for i in active:
            reasons[i] = outliers.residual_reason(test[i], level, config.outliers)
    active = [i for i in active if reasons[i] is None]
    if not active:
        return _failure("no_usable_sensor", "every sensor was rejected", ids, t_start)
    for i, r in enumerate(reasons):
        if r is not None:
            log.info("sensor %s rejected: %s", ids[i], r)

    # the gyros and the odometer (eqs. (G1), (O1) of calibration.aiding): linear starts at
    # this offset; they join the common solve
    aid = None
    if drive.gyro is not None or drive.odometry is not None:
        aid = AidingSensors(drive, ref, (float(t_id[0]), float(t_id[-1])), win.bias_times,
                            rate_terms, noise, constraints.odometer() if constraints else None,
                            margin_s=config.max_time_offset_s if rate_terms else 0.0)
        aid.restat(dt)
        aid.start(dt)

    # step 6: common time offset, re-linearised (with the constraints: one constrained NLP)
    def restat(at_dt):
        """The window's statistics at offset ``at_dt``: small steps from the last full
        evaluation by eq. (B4), larger ones re-interpolate the motion."""
        if restat.last[0] != at_dt:
            base_dt, base = restat.base
            if (noise is not None and rate_terms
                    and abs(at_dt - base_dt) <= SHIFT_LIMIT_S):
                new = base.shifted(at_dt - base_dt)
            else:
                new = WindowStatistics(ref.at(t_id, at_dt), x_id, masks, win, rate_terms,
                                       noise, rate, correct)
                restat.base = (at_dt, new)
            restat.last = (at_dt, new)
        return restat.last[1]
    restat.sigma = sig_w
    restat.n_bias = win.n_bias
    restat.last = restat.base = (dt, ws)
    iterations = 0
    status, success = "Solve_Succeeded", True
    layer = poses = None
    if constraints:
        report(0.4, "constrained common solve")
        out = _constrained_common(config, restat, stats, params, active, rms, rw_var, dt, ids,
                                  aid)
        if isinstance(out, CalibrationResult):
            out.solve_time_s = time.perf_counter() - t_start
            return out
        dt, layer, poses, status, iters, its = out
        iterations += iters
        ipopt_iters += its
        motion = ref.at(t_id, dt)
    elif rate_terms:
        n_g = aid.n_gyros if aid is not None else 0
        odometer = aid is not None and aid.has_odometer
        joint = build_nlp(len(active) + n_g, win.n_bias, True, config.ipopt_max_iter,
                          config.ipopt_tol, odometer)
        aid_solved = aid is None
        for it in range(config.max_outer):
            report(0.4 + 0.4 * it / config.max_outer, f"common solve {it + 1}")
            sig = [max(rms[i], 1e-9) for i in active] + (aid.sigmas if n_g else [])
            sol = joint.solve([stats[i] for i in active] + (aid.gyro_stats if n_g else []),
                              [params[i] for i in active] + (aid.params if n_g else []), sig,
                              _rw_with(rw_var, active, aid), config.max_time_offset_s,
                              aid.odometer_term() if odometer else None)
            iterations += 1
            ipopt_iters += sol.iterations
            status, success = sol.status, sol.success
            if success:
                for i, pa in zip(active, sol.params):
                    params[i] = pa
                if aid is not None:
                    aid.take(sol.params[len(active):], sol.odometer)
                aid_solved = True
                step = sol.dt_step
            else:
                # fall back on alternating: per-sensor solves at fixed offset, then the
                # closed-form Gauss-Newton step of the offset (the common solve's own failure
                # is logged; a failure here is reported)
                log.info("common solve: %s; alternating instead", status)
                step, status, success = _alternating_step(single, stats, params, active, rms,
                                                          rw_var, config.max_time_offset_s)
                if not success:
                    return _failure(status, f"IPOPT failed in the common solve ({status})",
                                    ids, t_start, iterations=iterations)
                aid_solved = aid is None
            dt += step
            if abs(dt - config.time_offset_s) > config.max_time_offset_s + 1e-9:
                return _failure("offset_out_of_bounds", f"the time offset left its bound "
                                f"(+-{config.max_time_offset_s} s)", ids, t_start)
            ws = restat(dt)
            for i in active:
                stats[i] = ws.sensor(i, params[i], sig_w[i])
                rms[i] = ws.residual_rms(i, params[i], sig_w[i])
                if sigma_class is None and noise is not None:
                    sig_w[i] = max(rms[i], 1e-9)
            if aid is not None:
                aid.restat(dt)
                aid.update_sigmas()
            if abs(step) < config.offset_tolerance_s and (
                    aid is None or abs(aid.delay_step) < config.offset_tolerance_s):
                break
        if not aid_solved:
            # the last common solve fell back on alternating: the aiding sensors at its offset
            ok, st_aid, its = aid.solve_alone(dt, config)
            ipopt_iters += its
            if not ok:
                return _failure(st_aid, f"IPOPT failed on the gyros and odometer ({st_aid})",
                                ids, t_start, iterations=iterations)
    elif aid is not None:
        # the offset held: the gyros' and the odometer's terms do not couple to the rest
        ok, st_aid, its = aid.solve_alone(dt, config)
        ipopt_iters += its
        if not ok:
            return _failure(st_aid, f"IPOPT failed on the gyros and odometer ({st_aid})", ids,
                            t_start, iterations=iterations)
    # the residual test again at the final offset (a wrong early offset inflates every residual)
    ws_now = restat(dt)
    test = {i: ws_now.test_rms(i, params[i], sig_w[i]) for i in active}
    level = outliers.reference_level([test[i] for i in active], sigma_class)
    for i in active:
        reasons[i] = outliers.residual_reason(test[i], level, config.outliers)
        if reasons[i] is None and guess is not None and ids[i] in guess.ids:
            g = guess.by_id(ids[i])
            reasons[i] = outliers.pose_reason(params[i].position, params[i].axis,
                                              g.position_m, g.axis, config.outliers)
    dropped = [i for i in active if reasons[i] is not None]
    active = [i for i in active if reasons[i] is None]
    if not active:
        return _failure("no_usable_sensor", "every sensor was rejected", ids, t_start)
    if constraints and dropped:
        # the constraints over the remaining sensors (the offset re-estimated without them)
        out = _constrained_common(config, restat, stats, params, active, rms, rw_var, dt, ids,
                                  aid)
        if isinstance(out, CalibrationResult):
            out.solve_time_s = time.perf_counter() - t_start
            return out
        dt, layer, poses, status, iters, its = out
        ipopt_iters += its
        motion = ref.at(t_id, dt)
    report(0.85, "uncertainty and validation")

    # step 7: uncertainty (eq. U1), validation, identifiability
    ws = restat(dt)
    act_params = [params[i] for i in active]
    lay = act_params[0].layout()
    dof = lay.size
    for i in active:
        rms[i] = ws.residual_rms(i, params[i], sig_w[i])
    sig_hat = [rms[i] * np.sqrt(stats[i].count / max(stats[i].count - dof, 1)) for i in active]
    # each sensor's own white-noise density (swarm.json), where eq. (B5) says the residual
    # measures it: not where the reference's noise swamps it, nor at the floor below
    rel_std = [ws.noise_rel_std(i, params[i], v) for i, v in zip(active, sig_hat)]
    density = [v / np.sqrt(rate) if r <= DENSITY_MAX_REL_STD
               and not (noise is not None and sigma_class and v < SIGMA_FLOOR * sigma_class)
               else None for v, r in zip(sig_hat, rel_std)]
    if noise is not None and sigma_class:
        # eq. (B3) cannot tell the sensor's white noise from the reference's white specific-
        # force noise on one sensor: a reference model that overstates the latter drives the
        # estimate down, so it is not trusted below a fraction of the class noise
        low = [k for k, v in enumerate(sig_hat) if v < SIGMA_FLOOR * sigma_class]
        if low:
            log.info("%d sensors' residual noise below %.0f%% of the class noise: the "
                     "reference noise model may overstate the reference's noise", len(low),
                     100 * SIGMA_FLOOR)
        sig_hat = [max(v, SIGMA_FLOOR * sigma_class) for v in sig_hat]
    sig_own = list(sig_hat)     # white noise, before any widening for correlation
    if noise is None and config.correlated_residuals:
        # residuals of a smoothed reference are correlated in time: widen sigma (HAC, Bartlett)
        motion = ref.at(t_id, dt)
        pred = readings_np(motion.f_o, motion.m, [params[i].position for i in active],
                           [params[i].axis for i in active], [0.0] * len(active),
                           [params[i].scale for i in active])
        lag = max(2, int(round(config.correlation_lag_s * rate)))
        for k, i in enumerate(active):
            res = np.where(masks[:, i], x_id[:, i] - pred[:, k], np.nan)
            infl = correlation_inflation(res, lag)
            log.debug("sensor %s: residual correlation inflation %.2f", ids[i], infl)
            sig_hat[k] *= np.sqrt(infl)
    # the bound's noise model: the class's, unless the sensor is clearly noisier than its
    # class yet kept by the noisy-sensor test, judged by the test's own figure (eq. (B3) or
    # the whitened residual, the smaller: a misfit a constraint forces raises only the
    # first); its level is then eq. (B3)'s
    white = ([ws.test_rms(i, params[i], sig_w[i]) for i in active] if noise is not None
             else [0.0] * len(active))
    sig_crb = [own if sigma_class and w > NOISIER_THAN_CLASS * sigma_class
               else (sigma_class or hat) for w, own, hat in zip(white, sig_own, sig_hat)]
    rw_act = None if rw_var is None else 1.0 / rw_var[active]
    # eq. (U1) on the eq.-(B2) statistics: the errors-in-variables information (the reference's
    # noise in the weights and the correction); the motion-known bound beside it
    std_stats = [ws.sensor(i, params[i], sig_hat[k]) for k, i in enumerate(active)]
    crb_stats = [ws.sensor(i, params[i], sig_crb[k]) for k, i in enumerate(active)]
    jacs = [coefficient_jacobian(pa, st.with_rate) for pa, st in zip(act_params, std_stats)]
    info_std = information_matrix(std_stats, act_params, sig_hat, rate_terms, rw_act, jacs)
    info_crb = information_matrix(crb_stats, act_params, sig_crb, rate_terms, rw_act, jacs)
    info_known = (information_matrix([ws.known_motion(i) for i in active], act_params, sig_crb,
                                     rate_terms, rw_act, jacs) if noise is not None else info_crb)
    # eq. (U3): the bound with the reference's errors shared by the swarm (what the joint
    # formulation, refining the motion, can reach), for the choice of formulation
    info_refined = (swarm_information(ws.bands, active, act_params, sig_crb, noise, jacs,
                                      rate_terms, rw_act, correct=ws.correct)
                    if noise is not None else info_known)
    n_acc = len(active) * dof
    extra = None
    if aid is not None:
        # the gyros' and the odometer's information beside the accelerometers' (the
        # motion-known and refined bounds take the gyros' and odometer's bound unchanged)
        aid.restat(dt)
        info_std = aid.extend(info_std, n_acc, rate_terms, crb=False)
        info_crb, info_known, info_refined = (aid.extend(i, n_acc, rate_terms, crb=True)
                                              for i in (info_crb, info_known, info_refined))
        extra = aid.active_rows(n_acc, info_std.shape[0])
    if layer is None:
        cov_std, cov_crb, cov_known, cov_refined = (
            covariance(info_std), covariance(info_crb), covariance(info_known),
            covariance(info_refined))
    else:
        # eq. (U2): on the constraint manifold, the board variables appended
        lay_params = act_params + (aid.params if aid is not None else [])
        cov_std, cov_crb, cov_known, cov_refined = (
            manifold_covariance(info, layer, lay_params, poses, rate_terms, extra)
            for info in (info_std, info_crb, info_known, info_refined))

    t_val = drive.accel_t[win.valid]
    val_rms = validation_rms(drive, ref, win.valid, {i: params[i] for i in active}, dt,
                             noise, {i: sig_w[i] for i in active})

    sensors, flags = [], []
    for i in range(n_s):
        if i not in active:
            pa = params.get(i)
            est = SensorEstimate(ids[i], status="rejected", reason=reasons[i])
            if pa is not None:
                est.position, est.axis, est.scale, est.bias = (pa.position, pa.axis, pa.scale,
                                                               pa.bias)
            sensors.append(est)
            continue
        k = active.index(i)
        sl = slice(k * dof, (k + 1) * dof)
        pa = params[i]
        crb = sigma_dict(cov_crb[sl, sl], lay)
        flags += identifiability_flags(ids[i], crb, config.thresholds)
        sensors.append(SensorEstimate(
            ids[i], position=pa.position, axis=pa.axis, scale=pa.scale, bias=pa.bias,
            bias_times=win.bias_times, std=sigma_dict(cov_std[sl, sl], lay), crb=crb,
            crb_known_motion=sigma_dict(cov_known[sl, sl], lay),
            crb_motion_refined=sigma_dict(cov_refined[sl, sl], lay),
            noise_std_ms2=sigma_class, crb_noise_ms2=float(sig_crb[k]),
            residual_rms_ms2=rms[i],
            noise_density_ms2_rthz=density[k], noise_density_rel_std=rel_std[k],
            validation_rms_ms2=val_rms.get(i), n_identification=stats[i].count,
            n_validation=int(len(win.valid))))
    odometer = None
    if aid is not None:
        cov_std, cov_crb = (aid.constant_errors(c, n_acc) for c in (cov_std, cov_crb))
        gyros, odometer = aid.estimates(cov_std, cov_crb, n_acc, dt, win.bias_times)
        sensors += gyros
    dt_std = dt_crb = None
    if rate_terms:
        dt_std, dt_crb = float(np.sqrt(cov_std[-1, -1])), float(np.sqrt(cov_crb[-1, -1]))
        timing["time_offset_crb_known_motion_s"] = float(np.sqrt(cov_known[-1, -1]))
        if dt_crb > config.thresholds.time_offset_s:
            flags.append(IdentifiabilityFlag("", "time_offset", dt_crb,
                                             config.thresholds.time_offset_s,
                                             MANOEUVRES["time_offset"]))
    n_rej = n_s - len(active)
    timing["ipopt_iterations"] = ipopt_iters
    if layer is not None:
        timing["constraints"] = config.constraints.name
        timing["boards"] = {c.name: {"position_m": p.position, "rotation": p.rotation}
                            for c, p in zip(layer.boards, poses)}
        timing["violated_constraints"] = layer.violated(lay_params, poses)
    result = CalibrationResult(
        success, status, f"calibrated {len(active)} of {n_s} sensors"
        + (f" ({n_rej} rejected)" if n_rej else ""), "known", sensors, dt, dt_std, dt_crb,
        flags, (float(t_id[0]), float(t_id[-1])),
        (float(t_val[0]), float(t_val[-1])) if len(t_val) else None, iterations,
        time.perf_counter() - t_start, timing, odometer=odometer)
    report(1.0, "done")
    return result


@dataclass
class DataHistory:
    """Estimates against the amount of identification data (the seed's Fig. 5).

    Attributes
    ----------
    duration_s : (P,) s of data used
    ids : list of S ids (usable sensors)
    position, position_std : (P, S, 3) m
    axis_angle, axis_std : (P, S, 2) rad, tangent angles relative to the final axis
    bias, bias_std : (P, S) m/s^2;  scale, scale_std : (P, S)
    """

    duration_s: np.ndarray
    ids: list
    position: np.ndarray
    position_std: np.ndarray
    axis_angle: np.ndarray
    axis_std: np.ndarray
    bias: np.ndarray
    bias_std: np.ndarray
    scale: np.ndarray
    scale_std: np.ndarray


def estimates_vs_data(drive: Drive, result: CalibrationResult,
                      config: CalibrationConfig = CalibrationConfig(), n_points: int = 12
                      ) -> DataHistory:
    """Re-solve each usable sensor on growing prefixes of the identification window (constant
    bias, the result's time offset), with cumulative statistics: one pass over the data."""
    from calibration.parameters import axis_error_in_chart
    ref = ReferenceMotion(drive.reference, drive.origin_deg, config.motion)
    win = split_windows(drive, ref, config)
    t_id = drive.accel_t[win.ident]
    motion = ref.at(t_id, result.time_offset_s)
    edges = np.linspace(0, len(t_id), n_points + 1).astype(int)
    dur = np.array([t_id[e - 1] - t_id[0] for e in edges[1:]])
    usable = result.usable("accel")
    single = build_nlp(1, 1, False, config.ipopt_max_iter, config.ipopt_tol)
    shape = (n_points, len(usable))
    out = {k: np.full(shape + (3,), np.nan) for k in ("position", "position_std")}
    out.update({k: np.full(shape + (2,), np.nan) for k in ("axis_angle", "axis_std")})
    out.update({k: np.full(shape, np.nan) for k in ("bias", "bias_std", "scale", "scale_std")})
    x_all = np.asarray(drive.accel, float)[win.ident]
    for j, est in enumerate(usable):
        col = drive.sensor_ids.index(est.id)
        x = x_all[:, col]
        mask = np.isfinite(x) & ~outliers.clipped_mask(x, drive.range_ms2)
        chunks = chunk_statistics(motion, x, mask, n_points)
        cum = chunks[0]
        start = SensorParameters(est.position, est.axis, est.scale, est.bias[-1:])
        for p in range(n_points):
            if p:
                cum = cum + chunks[p]
            sig = est.residual_rms_ms2 or 1e-3
            sol = single.solve([cum], [start], [sig])
            if not sol.success:
                continue
            pa = sol.params[0]
            cov = covariance(information_matrix([cum], [pa], [sig], False))
            sd = sigma_dict(cov, pa.layout())
            out["position"][p, j] = pa.position
            out["position_std"][p, j] = sd["position_m"]
            out["axis_angle"][p, j] = -axis_error_in_chart(pa.axis, est.axis)
            out["axis_std"][p, j] = sd["axis_rad"]
            out["bias"][p, j], out["bias_std"][p, j] = pa.bias[0], sd["bias_ms2"]
            out["scale"][p, j], out["scale_std"][p, j] = pa.scale, sd["scale"]
    return DataHistory(dur, [e.id for e in usable], **out)


__all__ = ["calibrate_known_motion", "estimates_vs_data", "DataHistory", "class_noise",
           "split_windows", "Windows", "MotionSamples", "feature_matrix"]
