"""Gyro axes and the odometer in the known-motion calibration, as terms of the same NLP.

Gyro axes
---------
With the reference's motion known, a gyro axis (eq. (G) of :mod:`models.aiding`) reads
``w = s beta . omega_ib(t + dt) + b``: eq. (7) with ``omega_ib`` in place of ``f_O`` and no
lever arm. Its feature rows are therefore those of :mod:`calibration.statistics` with the lever-
arm columns zero::

    phi = [omega_ib (3), 0 (9), e (K), alpha_ib (3), 0 (9)]                             (G1)

(``alpha_ib`` the rate's derivative, the time-offset term), the coefficient vector is eq. (A2)
unchanged and a gyro is one more sensor of the NLP of :mod:`calibration.nlp`, with the same
parameter layout, chart, scale, bias segments, shared time offset and constraint layer. Its
position is in none of its terms: the NLP's proximal term keeps it at its start (a board sets
it from its offset, harmlessly), the information gets a weak prior
(:data:`GYRO_POSITION_PRIOR_M`) so that it stays invertible, and the result reports none.
The reference's rate noise (per sample ``sigma_r^2``) is a regressor error: it adds ``s^2
sigma_r^2`` to the residual's variance and ``n sigma_r^2`` to the rate block of the Gram
matrix, which is removed (the errors-in-variables correction of eq. (B2) for white noise).

The odometer
------------
Eq. (O) ``v(t) = k v_bx(t + dt - tau)`` (sample stamps on the swarm's clock, ``dt`` the common
offset, ``tau`` the delay), expanded about the current ``(dt0, tau0)`` as the accelerometers'
offset is::

    v ~ k v_bx(t') + k (ddt - dtau) a_bx(t'),   t' = t + dt0 - tau0,
    w_o = [k, k (ddt - dtau)],   phi_o = [v_bx, a_bx]                                    (O1)

linear in ``w_o`` with the statistics of eq. (S1); every solve re-linearises (the delay as the
offset is). Samples below :data:`ODOMETER_MIN_SPEED_MS` (the wheel-speed sensors' cut-off
reads 0 there) are left out. Alone the odometer sees only ``dt - tau``; the accelerometers and
gyros fix ``dt``.

The reference's own errors that do not average out
--------------------------------------------------
Its velocity error (``ReferenceNoise.velocity_ms`` per ENU axis, slowly varying: constant
over a window, seen by the odometer through the body's x axis ``x_k`` in ENU)
and its rate bias (``gyro_bias_rads``) are regressor errors ``e`` constant over the window. The
fit, which does not estimate them, moves by ``dx = C g e`` (``C`` the covariance, ``g`` the
information's cross term with ``e``), so both the std and the bound get ``var(e) (C g)(C
g)^T`` (the sandwich covariance, :meth:`AidingSensors.constant_errors`): for a tactical
reference's 5 mm/s that is some 500 ppm of odometer scale at 10 m/s, far above the CAN speed's
white noise. A constant rate bias is absorbed by each gyro's bias (``db = -s beta . e``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration.nlp import MAX_DELAY_STEP_S, SCALE_BOUNDS, OdometerTerm, build_nlp
from calibration.parameters import SensorParameters
from calibration.result import OdometerEstimate, SensorEstimate
from calibration.statistics import N_BASE, SensorStatistics, n_features, sensor_statistics
from calibration.uncertainty import coefficient_jacobian, information_matrix

GYRO_POSITION_PRIOR_M = 10.0      # std of the prior on a gyro's unused position, m
ODOMETER_MIN_SPEED_MS = 1.0       # CAN speeds below this are not used (the cut-off's zone)
ACTIVE_TOL = 1e-6                 # relative distance to an odometer bound counted as active


def gyro_features(omega_ib, alpha_ib, segment, n_bias: int, with_rate: bool) -> np.ndarray:
    """Eq. (G1)'s rows (N, F): ``omega_ib``, ``alpha_ib`` (N, 3), ``segment`` (N,) int."""
    n = len(omega_ib)
    phi = np.zeros((n, n_features(n_bias, with_rate)))
    phi[:, 0:3] = omega_ib
    phi[np.arange(n), N_BASE + np.asarray(segment, int)] = 1.0
    if with_rate:
        phi[:, N_BASE + n_bias:N_BASE + n_bias + 3] = alpha_ib
    return phi


def _gyro_sigma_dict(sd: np.ndarray, layout) -> dict:
    """FORMATS.md's gyro ``std``/``crb`` object from the standard deviations of one gyro's
    parameter vector (bias: the last segment's)."""
    return {"axis_rad": sd[layout.axis].copy(), "bias_rads": float(sd[layout.bias][-1]),
            "scale": float(sd[layout.scale])}


@dataclass
class _Samples:
    """One aiding sensor's identification and validation samples."""

    t: np.ndarray
    x: np.ndarray
    ident: np.ndarray        # bool (N,)
    valid: np.ndarray        # bool (N,)


class AidingSensors:
    """The drive's gyro axes and odometer in one known-motion calibration.

    Parameters
    ----------
    drive : Drive, with ``gyro`` and/or ``odometry``
    ref : ReferenceMotion
    span : (t0, t1) s, the accelerometers' identification window (swarm clock); later
        samples validate
    bias_edges : (K + 1,) s, the bias segments' edges;  with_rate : bool, offset estimated
    noise : MotionNoise or None, the reference's (its rate noise, for the gyros)
    odometer_constraint : calibration.constraints.Odometer or None
    margin_s : float, s, kept from the reference's ends (the offset's range)
    """

    def __init__(self, drive, ref, span, bias_edges, with_rate: bool, noise=None,
                 odometer_constraint=None, margin_s: float = 0.0):
        self.ref = ref
        self.with_rate = bool(with_rate)
        self.edges = np.asarray(bias_edges, float)
        self.n_bias = len(self.edges) - 1
        self.ref_var = 0.0 if noise is None else float(noise.gyro_var)
        self.constraint = odometer_constraint
        lo, hi = ref.t_start + margin_s, ref.t_end - margin_s

        def windows(t):
            t = np.asarray(t, float)
            inside = (t >= lo) & (t <= hi)
            return inside & (t >= span[0]) & (t <= span[1]), inside & (t > span[1])

        self.gyro = None
        self.gyro_ids: list[str] = []
        if drive.gyro is not None:
            g = drive.gyro
            ident, valid = windows(g.t)
            self.gyro = _Samples(np.asarray(g.t, float), np.asarray(g.rate, float).reshape(
                len(g.t), -1), ident, valid)
            self.gyro_ids = list(g.sensor_ids)
            self.segment = np.clip(np.searchsorted(self.edges, self.gyro.t[ident],
                                                   side="right") - 1, 0, self.n_bias - 1)
            dens = g.noise_density_rads_rthz
            self.sigma_class = float(dens * np.sqrt(g.rate_hz)) if dens else None
        self.odo = None
        if drive.odometry is not None:
            o = drive.odometry
            ident, valid = windows(o.t)
            speed = np.asarray(o.speed, float)
            ok = np.isfinite(speed) & (speed >= ODOMETER_MIN_SPEED_MS)
            self.odo = _Samples(np.asarray(o.t, float), speed, ident & ok, valid & ok)
            self.odo_floor = float(o.resolution_ms or 0.0) / np.sqrt(12.0)
        self.params = [SensorParameters(np.zeros(3), [1.0, 0.0, 0.0], 1.0,
                                        np.zeros(self.n_bias)) for _ in self.gyro_ids]
        self.sigmas = [1.0] * len(self.gyro_ids)
        self.scale, self.delay = 1.0, 0.0
        self.odo_sigma = 1.0
        self.delay_step = 0.0
        if self.constraint is not None and self.constraint.delay_s is not None:
            self.delay = float(np.clip(0.0, *self.constraint.delay_s))
        if self.constraint is not None and self.constraint.scale is not None:
            self.scale = float(np.clip(1.0, *self.constraint.scale))
        self.gyro_stats: list[SensorStatistics] = []
        self.odo_stats: SensorStatistics | None = None

    @property
    def n_gyros(self) -> int:
        return len(self.gyro_ids)

    @property
    def has_odometer(self) -> bool:
        return self.odo is not None

    def __bool__(self) -> bool:
        return self.n_gyros > 0 or self.has_odometer

    # --- statistics ---------------------------------------------------------------------------
    def restat(self, dt: float) -> None:
        """The statistics of eqs. (G1) and (O1) at offset ``dt`` (and the current delay)."""
        if self.gyro is not None:
            t = self.gyro.t[self.gyro.ident]
            omega, alpha = self.ref.body_rates(t, dt)
            phi = gyro_features(omega, alpha, self.segment, self.n_bias, self.with_rate)
            x = self.gyro.x[self.gyro.ident]
            self.gyro_stats = []
            for j in range(self.n_gyros):
                st = sensor_statistics(phi, x[:, j], None, self.n_bias, self.with_rate)
                st.gram[0:3, 0:3] -= st.count * self.ref_var * np.eye(3)      # EIV (G1)
                self.gyro_stats.append(st)
        if self.odo is not None:
            t = self.odo.t[self.odo.ident]
            v, a, axis_x = self.ref.forward_speed(t, dt - self.delay, direction=True)
            phi = np.column_stack([v, a])
            self.odo_stats = sensor_statistics(phi, self.odo.x[self.odo.ident], None, 1, True)
            self.odo_cross = phi.T @ axis_x          # (2, 3): features against d v_bx / d v_n

    def start(self, dt: float) -> None:
        """The linear least-squares start of every gyro and the odometer (both models are
        linear at the current offset ``dt``, whose statistics :meth:`restat` made) and their
        noise weights."""
        for j, st in enumerate(self.gyro_stats):
            base = st.without_rate() if st.with_rate else st
            w = base.linear_solution()
            u = w[0:3]
            scale = float(np.linalg.norm(u))
            if not scale > 0:
                u, scale = np.array([1.0, 0.0, 0.0]), 1.0
            self.params[j] = SensorParameters(np.zeros(3), u / scale, scale,
                                              w[N_BASE:N_BASE + self.n_bias])
        if self.odo_stats is not None:
            w = self.odo_stats.linear_solution()
            lo, hi = self.scale_bounds()
            if w[0] > 0:
                self.scale = float(np.clip(w[0], lo, hi))
                step = float(np.clip(-w[1] / w[0], *self.delay_step_bounds()))
                self.delay += step
                self.restat(dt)
        self.update_sigmas()

    def update_sigmas(self) -> None:
        """The noise weights: each gyro's class noise with the reference's rate noise (its
        residual RMS without a class), the odometer's residual RMS (at least its resolution's
        quantisation)."""
        for j, st in enumerate(self.gyro_stats):
            self.sigmas[j] = max(self.gyro_sigma(j, crb=True), 1e-12)
        if self.odo_stats is not None:
            self.odo_sigma = max(self.odometer_rms(), self.odo_floor, 1e-9)

    def gyro_rms(self, j: int) -> float:
        """Gyro ``j``'s identification residual RMS (rad/s) at its parameters."""
        st = self.gyro_stats[j]
        st = st.without_rate() if st.with_rate else st
        return st.rms(self.params[j].coefficients(with_rate=False))

    def gyro_sigma(self, j: int, crb: bool) -> float:
        """The per-sample noise (rad/s) of gyro ``j``'s residual: for the bound (``crb``) the
        class noise with the reference's rate noise, ``sqrt(sigma^2 + s^2 sigma_r^2)``; for
        the std, the residual's, corrected for the degrees of freedom."""
        s = self.params[j].scale
        if crb and self.sigma_class is not None:
            return float(np.sqrt(self.sigma_class ** 2 + s ** 2 * self.ref_var))
        n = self.gyro_stats[j].count
        dof = self.params[j].layout().size - 3          # the position is not in the model
        return self.gyro_rms(j) * float(np.sqrt(n / max(n - dof, 1)))

    def odometer_rms(self) -> float:
        """The odometer's identification residual RMS (m/s) at its scale (delay step 0)."""
        return self.odo_stats.rms([self.scale, 0.0])

    # --- the NLP's terms ----------------------------------------------------------------------
    def scale_bounds(self) -> tuple:
        c = self.constraint
        return c.scale if c is not None and c.scale is not None else SCALE_BOUNDS

    def delay_step_bounds(self) -> tuple:
        lo, hi = -MAX_DELAY_STEP_S, MAX_DELAY_STEP_S
        c = self.constraint
        if c is not None and c.delay_s is not None:
            lo = max(lo, c.delay_s[0] - self.delay)
            hi = min(hi, c.delay_s[1] - self.delay)
        return lo, hi

    def odometer_term(self) -> OdometerTerm | None:
        """Eq. (O1)'s data for the next solve, or None without an odometer."""
        if self.odo_stats is None:
            return None
        return OdometerTerm(self.odo_stats, self.odo_sigma, self.scale, self.scale_bounds(),
                            self.delay_step_bounds())

    def rw_variance(self) -> np.ndarray:
        """(G,): the gyros' bias segments are not tied (no random-walk prior)."""
        return np.full(self.n_gyros, np.inf)

    def take(self, gyro_params, odometer) -> None:
        """A solve's gyro parameters and odometer ``(scale, delay step)`` (or None)."""
        self.params = list(gyro_params)
        self.delay_step = 0.0
        if odometer is not None and self.odo is not None:
            self.scale = float(odometer[0])
            self.delay_step = float(odometer[1])
            self.delay += self.delay_step

    def solve_alone(self, dt: float, config) -> tuple[bool, str, int]:
        """The gyros and the odometer at a fixed offset ``dt`` (their terms do not couple
        without it): the NLP of eq. (N1) over them, re-linearised in the delay. Returns
        ``(success, status, ipopt iterations)``."""
        if not self:
            return True, "Solve_Succeeded", 0
        nlp = build_nlp(self.n_gyros, self.n_bias, False, config.ipopt_max_iter,
                        config.ipopt_tol, self.has_odometer)
        iters, status = 0, "Solve_Succeeded"
        for _ in range(config.max_outer):
            stats = [st.without_rate() if st.with_rate else st for st in self.gyro_stats]
            sol = nlp.solve(stats, self.params, self.sigmas, self.rw_variance(), 0.0,
                            self.odometer_term())
            iters += sol.iterations
            status = sol.status
            if not sol.success:
                return False, status, iters
            self.take(sol.params, sol.odometer)
            self.restat(dt)
            self.update_sigmas()
            if abs(self.delay_step) < config.offset_tolerance_s:
                break
        return True, status, iters

    # --- uncertainty --------------------------------------------------------------------------
    def _odometer_block(self, sigma: float, with_offset: bool) -> np.ndarray:
        """Eq. (U1) for eq. (O1) over ``[k, dtau, (dt)]``."""
        k = self.scale
        jac = np.array([[1.0, 0.0, 0.0], [0.0, -k, k]])
        if not with_offset:
            jac = jac[:, :2]
        return jac.T @ self.odo_stats.gram @ jac / sigma ** 2

    def extend(self, info_acc: np.ndarray, n_acc: int, with_offset: bool, crb: bool
               ) -> np.ndarray:
        """The information over ``[theta_acc (n_acc), theta_gyro (G n), (k, tau), (dt)]``:
        ``info_acc`` over ``[theta_acc, (dt)]`` (eq. (U1)) with the gyros' and the odometer's
        terms added (their class noise for the bound ``crb``, their residuals' for the std)."""
        w = 1 if with_offset else 0
        n_g = sum(p.layout().size for p in self.params)
        n_o = 2 if self.has_odometer else 0
        size = n_acc + n_g + n_o + w
        full = np.zeros((size, size))
        full[:n_acc, :n_acc] = info_acc[:n_acc, :n_acc]
        if w:
            full[:n_acc, -1], full[-1, :n_acc] = info_acc[:n_acc, -1], info_acc[-1, :n_acc]
            full[-1, -1] += info_acc[-1, -1]
        if self.n_gyros:
            sig = [self.gyro_sigma(j, crb) for j in range(self.n_gyros)]
            jacs = [coefficient_jacobian(p, self.with_rate) for p in self.params]
            gi = information_matrix(self.gyro_stats, self.params, sig, with_offset, None, jacs)
            sl = slice(n_acc, n_acc + n_g)
            full[sl, sl] = gi[:n_g, :n_g]
            n = self.params[0].layout().size
            for j in range(self.n_gyros):
                pos = n_acc + j * n + np.arange(3)
                full[pos, pos] += 1.0 / GYRO_POSITION_PRIOR_M ** 2
            if w:
                full[sl, -1], full[-1, sl] = gi[:n_g, -1], gi[-1, :n_g]
                full[-1, -1] += gi[-1, -1]
        if n_o:
            sigma = self.odo_sigma
            block = self._odometer_block(sigma, with_offset)
            so = slice(n_acc + n_g, n_acc + n_g + 2)
            full[so, so] += block[:2, :2]
            if w:
                full[so, -1] += block[:2, 2]
                full[-1, so] += block[2, :2]
                full[-1, -1] += block[2, 2]
        return full

    def active_rows(self, n_acc: int, size: int) -> np.ndarray:
        """Unit rows (m, size) on the odometer's scale and delay where its constraint fixes
        them or they sit at a bound (eq. (U2)'s active set)."""
        rows = []
        c = self.constraint
        if c is None or not self.has_odometer:
            return np.zeros((0, size))
        n_g = sum(p.layout().size for p in self.params)
        for k, (value, rng) in enumerate(((self.scale, c.scale), (self.delay, c.delay_s))):
            if rng is None:
                continue
            tol = ACTIVE_TOL * (1.0 + abs(value))
            if rng[0] == rng[1] or abs(value - rng[0]) < tol or abs(value - rng[1]) < tol:
                row = np.zeros(size)
                row[n_acc + n_g + k] = 1.0
                rows.append(row)
        return np.array(rows).reshape(-1, size)

    def constant_errors(self, cov: np.ndarray, n_acc: int) -> np.ndarray:
        """``cov`` (over :meth:`extend`'s layout) with the reference's constant errors' share
        added (the module docstring's sandwich term): its velocity error through the odometer,
        its rate bias through the gyros' biases."""
        rn = self.ref.config.reference_noise
        if rn is None:
            return cov
        out = cov.copy()
        n_g = sum(p.layout().size for p in self.params)
        if self.has_odometer and rn.velocity_ms > 0:
            k = self.scale
            so = n_acc + n_g
            with_offset = len(cov) > so + 2
            jac = np.array([[1.0, 0.0, 0.0], [0.0, -k, k]])[:, :3 if with_offset else 2]
            for axis in range(3):           # each ENU component of the velocity error
                # cross information of x with e: sample k's prediction moves by k x_k . e
                cross = jac.T @ self.odo_cross[:, axis] * k / self.odo_sigma ** 2
                g = np.zeros(len(cov))
                g[so:so + 2] = cross[:2]
                if with_offset:
                    g[-1] = cross[2]
                d = cov @ g
                out += rn.velocity_ms ** 2 * np.outer(d, d)
        if self.n_gyros and rn.gyro_bias_rads > 0:
            n = self.params[0].layout().size
            for j, pa in enumerate(self.params):
                b = n_acc + j * n + np.arange(6, n)       # every bias segment
                out[b[:, None], b[None, :]] += (pa.scale * rn.gyro_bias_rads) ** 2
        return out

    # --- results ------------------------------------------------------------------------------
    def validation_rms(self, dt: float) -> tuple[list, float | None]:
        """The validation residual RMS of each gyro (rad/s) and of the odometer (m/s) at offset
        ``dt`` (None where no sample is held back)."""
        out = []
        if self.gyro is not None:
            t = self.gyro.t[self.gyro.valid]
            omega = self.ref.body_rates(t, dt)[0] if len(t) else np.zeros((0, 3))
            for j, pa in enumerate(self.params):
                if not len(t):
                    out.append(None)
                    continue
                r = self.gyro.x[self.gyro.valid, j] - (pa.scale * omega @ pa.axis + pa.bias[-1])
                r = r[np.isfinite(r)]
                out.append(float(np.sqrt(np.mean(r ** 2))) if len(r) else None)
        odo = None
        if self.odo is not None and np.any(self.odo.valid):
            t = self.odo.t[self.odo.valid]
            v = self.ref.forward_speed(t, dt - self.delay)[0]
            odo = float(np.sqrt(np.mean((self.odo.x[self.odo.valid] - self.scale * v) ** 2)))
        return out, odo

    def estimates(self, cov_std: np.ndarray, cov_crb: np.ndarray, n_acc: int, dt: float,
                  bias_times) -> tuple[list[SensorEstimate], OdometerEstimate | None]:
        """The gyros' :class:`SensorEstimate` entries (``kind="gyro"``) and the odometer's
        :class:`OdometerEstimate` from covariances over :meth:`extend`'s layout."""
        val_g, val_o = self.validation_rms(dt)
        gyros = []
        off = n_acc
        for j, (gid, pa) in enumerate(zip(self.gyro_ids, self.params)):
            lay = pa.layout()
            sl = slice(off, off + lay.size)
            off += lay.size
            sd = [np.sqrt(np.clip(np.diag(c[sl, sl]), 0, None)) for c in (cov_std, cov_crb)]
            gyros.append(SensorEstimate(
                gid, kind="gyro", axis=pa.axis, scale=pa.scale, bias=pa.bias,
                bias_times=bias_times, std=_gyro_sigma_dict(sd[0], lay),
                crb=_gyro_sigma_dict(sd[1], lay), noise_std_ms2=self.sigma_class,
                crb_noise_ms2=self.gyro_sigma(j, True), residual_rms_ms2=self.gyro_rms(j),
                validation_rms_ms2=val_g[j], n_identification=self.gyro_stats[j].count,
                n_validation=int(np.count_nonzero(self.gyro.valid))))
        odo = None
        if self.has_odometer:
            so = slice(off, off + 2)
            sd = [np.sqrt(np.clip(np.diag(c[so, so]), 0, None)) for c in (cov_std, cov_crb)]
            odo = OdometerEstimate(self.scale, self.delay,
                                   {"scale": float(sd[0][0]), "delay_s": float(sd[0][1])},
                                   {"scale": float(sd[1][0]), "delay_s": float(sd[1][1])},
                                   self.odometer_rms(), val_o, self.odo_stats.count)
        return gyros, odo


__all__ = ["AidingSensors", "GYRO_POSITION_PRIOR_M", "ODOMETER_MIN_SPEED_MS", "gyro_features"]
