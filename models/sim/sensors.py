"""Accelerometer presets from datasheets, and the simulation of their readings.

An :class:`AccelSpec` describes one class of single-axis MEMS accelerometer (one axis of a
triad chip; the swarm uses each sensing axis as one sensor). The reading of sensor ``i`` at its
sample ``k``, taken at the jittered instant ``t_k + dt_ik`` (the time stamp says ``t_k``)::

    xi_ik = Q( sat( s_i beta_i . (f_O + M p_i)(t_k + dt_ik) + b_i(t_k) + w_ik ) )

``s_i = 1 + N(0, scale_sigma)``, ``beta_i`` the nominal axis tilted by a mounting misalignment
``N(0, misalignment_sigma)`` in its tangent plane, ``b_i(t) = b_i0 + sqrt(rate) * W(t)`` a
turn-on bias ``N(0, bias_sigma)`` plus a random walk (bias instability), ``w_ik`` white noise,
``sat`` the range saturation and ``Q`` the quantisation to multiples of the LSB. The drive's
``swarm_truth`` holds ``p_i, beta_i, s_i`` and the turn-on bias ``b_i0`` (the bias at ``t = 0``).

White noise: the datasheet's noise density ``N`` (m/s^2/sqrt(Hz)) is read as the density of
continuous white noise, so a sample at rate ``f_s`` has standard deviation ``N sqrt(f_s)``
(the convention of IMU noise models, e.g. Kalibr's, and of the velocity random walk);
:func:`white_noise_std`. Triad chips whose z axis is noisier (ADXL345) give every third sensor
(``a02, a05, ...``) the z-axis density.

Datasheet figures (typical values; sigmas are one third of the data sheets' limits where only
limits are given):

=========  =====================  =========  ===========  =====================================
preset     noise                  range      LSB          source
=========  =====================  =========  ===========  =====================================
adxl355    25 ug/rtHz             +-2 g      3.9 ug       ADXL354/355 data sheet rev. D (20 bit)
adxl345    290 ug/rtHz xy, 430 z  +-16 g     3.9 mg       ADXL345 rev. G (13 bit full res.)
mpu6050    400 ug/rtHz            +-2 g      61 ug        MPU-6000/6050 spec rev. 3.4 (16 bit)
=========  =====================  =========  ===========  =====================================
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from models.swarm import axis_tangents

G0 = 9.80665                                   # standard gravity, m/s^2 (datasheets' g)
UG = 1e-6 * G0                                 # micro-g in m/s^2


@dataclass(frozen=True)
class AccelSpec:
    """A class of single-axis accelerometer.

    Attributes
    ----------
    name : str
    noise_density_ms2_rthz : float, m/s^2/sqrt(Hz), white noise (x/y axes of a chip)
    noise_density_z_ms2_rthz : float or None, z axis where it differs
    bias_sigma_ms2 : float, m/s^2, turn-on bias (zero-g offset) standard deviation
    bias_walk_ms2_rts : float, m/s^2/sqrt(s), bias instability as a random walk
    scale_sigma : float, sensitivity error standard deviation (fraction)
    misalignment_sigma_rad : float, rad, mounting misalignment against the nominal axis
    lsb_ms2 : float, m/s^2, quantisation step (0: none)
    range_ms2 : float, m/s^2, saturation at +-range
    max_rate_hz : float, Hz, highest output data rate
    jitter_sigma_s : float, s, timing jitter of the sample instants
    """

    name: str
    noise_density_ms2_rthz: float
    bias_sigma_ms2: float
    bias_walk_ms2_rts: float
    scale_sigma: float
    misalignment_sigma_rad: float
    lsb_ms2: float
    range_ms2: float
    max_rate_hz: float
    jitter_sigma_s: float
    noise_density_z_ms2_rthz: float | None = None

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("name",) or value is None:
                continue
            if not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
                raise ValueError(f"AccelSpec {f.name} must be a finite number >= 0, got {value!r}")
        if self.range_ms2 <= 0 or self.max_rate_hz <= 0:
            raise ValueError("AccelSpec range_ms2 and max_rate_hz must be > 0")

    @classmethod
    def from_dict(cls, d: dict) -> "AccelSpec":
        """A spec from a dict with the attribute names (e.g. a JSON file's object); ``base``
        names a preset whose values the others override. Raises ``ValueError`` naming an
        unknown or missing key."""
        d = dict(d)
        base = d.pop("base", None)
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown accelerometer spec key(s) {unknown}; expected some of "
                             f"{sorted(known | {'base'})}")
        if base is not None:
            if base not in ACCEL_PRESETS:
                raise ValueError(f"unknown base preset {base!r}; presets: {sorted(ACCEL_PRESETS)}")
            d = {**asdict(ACCEL_PRESETS[base]), **d}
        missing = sorted(f.name for f in fields(cls)
                         if f.name not in d and f.name != "noise_density_z_ms2_rthz")
        if missing:
            raise ValueError(f"accelerometer spec misses {missing}")
        return cls(**d)

    @classmethod
    def from_file(cls, path) -> "AccelSpec":
        """A spec from a JSON or TOML file (see :meth:`from_dict`)."""
        path = Path(path)
        text = path.read_text(encoding="utf-8")
        if path.suffix.lower() == ".toml":
            import tomllib
            return cls.from_dict(tomllib.loads(text))
        return cls.from_dict(json.loads(text))

    def densities(self, n_sensors: int) -> np.ndarray:
        """(S,) m/s^2/sqrt(Hz): every third sensor is a chip's z axis (see module docstring)."""
        out = np.full(n_sensors, self.noise_density_ms2_rthz)
        if self.noise_density_z_ms2_rthz is not None:
            out[2::3] = self.noise_density_z_ms2_rthz
        return out


ACCEL_PRESETS = {
    "adxl355": AccelSpec(name="adxl355", noise_density_ms2_rthz=25 * UG,
                         bias_sigma_ms2=8e-3 * G0, bias_walk_ms2_rts=1e-5,
                         scale_sigma=0.003, misalignment_sigma_rad=float(np.radians(0.5)),
                         lsb_ms2=3.9 * UG, range_ms2=2 * G0, max_rate_hz=4000.0,
                         jitter_sigma_s=1e-5),
    "adxl345": AccelSpec(name="adxl345", noise_density_ms2_rthz=290 * UG,
                         noise_density_z_ms2_rthz=430 * UG,
                         bias_sigma_ms2=25e-3 * G0, bias_walk_ms2_rts=5e-5,
                         scale_sigma=0.02, misalignment_sigma_rad=float(np.radians(1.0)),
                         lsb_ms2=3.9e-3 * G0, range_ms2=16 * G0, max_rate_hz=3200.0,
                         jitter_sigma_s=5e-5),
    "mpu6050": AccelSpec(name="mpu6050", noise_density_ms2_rthz=400 * UG,
                         bias_sigma_ms2=30e-3 * G0, bias_walk_ms2_rts=1e-4,
                         scale_sigma=0.01, misalignment_sigma_rad=float(np.radians(1.0)),
                         lsb_ms2=G0 / 16384, range_ms2=2 * G0, max_rate_hz=1000.0,
                         jitter_sigma_s=5e-5),
}


def white_noise_std(noise_density, rate_hz: float):
    """Per-sample standard deviation of white noise of density ``noise_density``
    (m/s^2/sqrt(Hz)) sampled at ``rate_hz``: ``N sqrt(f_s)`` (m/s^2)."""
    return np.asarray(noise_density, float) * np.sqrt(rate_hz)


def quantise(x, lsb: float):
    """Round to multiples of ``lsb`` (no rounding when ``lsb`` is 0)."""
    return np.round(x / lsb) * lsb if lsb > 0 else x


def saturate(x, range_ms2: float):
    """Clip to ``+-range_ms2``."""
    return np.clip(x, -range_ms2, range_ms2)


def misaligned_axes(axes, sigma_rad: float, rng: np.random.Generator) -> np.ndarray:
    """Tilt unit axes (S, 3) by small random angles: two tangent-plane components, each
    ``N(0, sigma_rad)``; returns unit vectors (S, 3)."""
    axes = np.asarray(axes, float)
    axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    t1, t2 = axis_tangents(axes)
    a = rng.normal(0.0, sigma_rad, size=(len(axes), 2))
    ang = np.hypot(a[:, 0], a[:, 1])[:, None]
    direction = (a[:, [0]] * t1 + a[:, [1]] * t2) / np.maximum(ang, 1e-300)
    return np.cos(ang) * axes + np.sin(ang) * direction


@dataclass(frozen=True)
class SensorErrors:
    """The drawn errors of S sensors: ``axes`` (S, 3) true (misaligned) unit axes, ``bias0``
    (S,) m/s^2 turn-on bias, ``scale`` (S,), ``density`` (S,) m/s^2/sqrt(Hz)."""

    axes: np.ndarray
    bias0: np.ndarray
    scale: np.ndarray
    density: np.ndarray


def draw_errors(spec: AccelSpec, nominal_axes, rng: np.random.Generator) -> SensorErrors:
    """Draw each sensor's misalignment, turn-on bias and scale error."""
    return draw_axis_errors(nominal_axes, spec.misalignment_sigma_rad, spec.bias_sigma_ms2,
                            spec.scale_sigma, spec.densities(len(nominal_axes)), rng)


def draw_axis_errors(nominal_axes, misalignment_sigma_rad: float, bias_sigma: float,
                     scale_sigma: float, density, rng: np.random.Generator) -> SensorErrors:
    """Misaligned axes, turn-on biases ``N(0, bias_sigma)`` and scales ``1 + N(0,
    scale_sigma)`` of single-axis sensors of any kind (``density`` (S,) is carried along)."""
    n = len(nominal_axes)
    axes = misaligned_axes(nominal_axes, misalignment_sigma_rad, rng)
    return SensorErrors(axes=axes, bias0=rng.normal(0.0, bias_sigma, n),
                        scale=1.0 + rng.normal(0.0, scale_sigma, n),
                        density=np.asarray(density, float))


def add_errors(clean, t, spec: AccelSpec, errors: SensorErrors, rate_hz: float,
               rng: np.random.Generator) -> np.ndarray:
    """Readings (N, S) m/s^2 from noise-free ones ``clean`` (N, S) (already with scale,
    misalignment and turn-on bias): adds the bias random walk since ``t = 0`` and white noise,
    then saturates and quantises."""
    return add_noise(clean, t, spec.bias_walk_ms2_rts, errors.density, rate_hz,
                     spec.range_ms2, spec.lsb_ms2, rng)


def add_noise(clean, t, bias_walk_rts: float, density, rate_hz: float, range_: float,
              lsb: float, rng: np.random.Generator) -> np.ndarray:
    """The errors of :func:`add_errors` for sensors of any kind, in the units of ``clean``:
    bias random walk of ``bias_walk_rts`` per sqrt(s) from ``t = 0``, white noise of
    ``density`` (S,) per sqrt(Hz), saturation at ``+-range_``, quantisation to ``lsb``."""
    n, s = clean.shape
    dt = np.diff(t, prepend=t[0])
    walk = np.cumsum(rng.normal(size=(n, s)) * np.sqrt(dt)[:, None], axis=0) * bias_walk_rts
    walk -= walk[np.argmin(np.abs(t))]                        # b(0) = the turn-on bias
    noise = rng.normal(size=(n, s)) * white_noise_std(density, rate_hz)[None, :]
    return quantise(saturate(clean + walk + noise, range_), lsb)
