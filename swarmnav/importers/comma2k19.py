"""A comma2k19 segment (github.com/commaai/comma2k19) -> a whole swarmnav drive.

A segment directory holds NumPy arrays saved without the ``.npy`` extension: ``processed_log/``
(device logs stamped in the device's *boot time*, s) and ``global_pose/`` (comma's fused
GNSS/INS/vision poses of the camera at 20 Hz, in ECEF, with both boot time and GPS week/TOW).

What becomes what
-----------------
``accel.csv``
    The accelerometer triad (axes [forward, right, down]) as three sensors ``acc_x, acc_y,
    acc_z`` reading along the body FLU axes: ``acc_x = x``, ``acc_y = -y``, ``acc_z = -z``
    (FRD -> FLU). The readings are along the *device* axes; the device is taken as aligned with
    the camera frame, which is the body frame here (below). ``nominal_swarm.json`` beside it
    gives their nominal placement: axes ``(1,0,0), (0,1,0), (0,0,1)`` and position
    ``(0,0,0)`` m (a guess: the phone sits at the camera, and its real lever arm is unknown),
    with a ``note`` saying so.
``gyro.csv``
    The gyro triad (same device axes, same stamps as the accelerometer) as ``gyro_x, gyro_y,
    gyro_z`` about the body FLU axes, turned FRD -> FLU like the accelerometer; the nominal
    swarm has them as gyro entries along the same axes, at the same guessed position.
``odometry.csv``
    The CAN speed (``processed_log/CAN/speed``) and the four wheel speeds
    (``processed_log/CAN/wheel_speed``), when the segment has them. On the shared RAV4 segment
    both are in m/s (0.991 x the u-blox speed), the speed is exactly the mean of the four
    wheels, each wheel is quantised to 0.01 km/h, and the wheel columns are [front left, front
    right, rear left, rear right]: the right-minus-left difference of each pair follows the
    gyro's yaw rate, and the road's bumps reach columns 2 and 3 some 2.9 m of travel after
    columns 0 and 1 (the wheelbase is 2.66 m). The units are checked against the u-blox speed
    on every import: a ratio near 3.6 is km/h and is converted (logs of other cars carry km/h),
    anything else far from 1 is refused. ``track_m`` (needed for the wheel columns) is the
    caller's, or else estimated from the rear wheels' speed difference against the gyro's yaw
    rate over 1-s bins; when that estimate is poorly determined (a straight drive) the wheel
    columns are left out with a warning. ``resolution_ms`` is the speed's measured quantum.
``gps.csv``
    The u-blox fixes ``[lat, lon, speed, UTC ms, alt, bearing]``. Their ``alt`` is the height
    above the ellipsoid (it is within ~1 m of the poses' ellipsoidal height; a height above
    the geoid would be ~32 m off here). Time: by default the fix's boot-time stamp mapped to
    GPS time (``fix_time="boot"``); ``fix_time="utc"`` uses the fix record's UTC milliseconds
    (the measurement epoch) instead. The two differ by the receiver's reporting latency
    (~0.2 s on this segment, see :func:`timing_report`). The record has no accuracy, so every
    fix gets the same ``sigma_h_m``/``sigma_v_m``; by default they are measured against the
    segment's own poses (:func:`sigmas_from_poses`: the scatter of fix minus pose per axis
    about its mean over the segment, which every fix of a segment shares: on the shared
    segment 0.20 / 0.41 m about a mean of 1.5 m), and are
    1.0 / 2.0 m where fewer than :data:`MIN_FIXES_FOR_SIGMA` fixes lie within the poses. The
    poses are fused with these fixes, so what the fixes and the poses share is not in the
    scatter.
``reference.csv``
    The poses, taken as the body ``O_B`` with axes FLU = camera [forward, -right, -down]
    (the camera frame is treated as the vehicle body; the body origin is therefore the camera,
    not the rear axle). Positions ECEF -> geodetic; velocities ECEF -> the drive's ENU axes;
    attitude ``mat_nb = mat_ne(origin) mat_e_cam diag(1, -1, -1)`` -> ZYX Euler angles.
    The body rates and specific force are derived from the poses themselves, not copied from the
    device's gyro and accelerometer, so that the reference stays independent of ``accel.csv``:
    ``omega_b`` from the relative rotation of neighbouring poses (``log(R_{k-1}^T R_{k+1}) /
    (t_{k+1} - t_{k-1})``), ``f_b = mat_bn (dv_n/dt + 2 Omega_n x v_n - gamma_n(p))`` with
    central differences of the ENU velocity and normal gravity at the pose
    (:mod:`models.gravity`), the same physics as the simulator writes.
``drive.json``
    Origin at the first u-blox fix; ``epoch_gpst`` the earliest sample of any stream, floored
    to the millisecond, so every ``t_s`` is >= 0; the ``gyro`` and ``odometry`` blocks.

Clocks
------
``frame_gps_times - frame_times`` is constant to 1e-10 s on a segment: that offset maps every
boot time to GPS time. The timing report also measures, without correcting anything, the
offsets of the fixes, the accelerometer and the gyro against the poses (a least-squares lag
search); public car logs have such offsets (0.125 s between accelerometer and reference in one).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pymap3d
from scipy.spatial.transform import Rotation

from models import frames
from models.gravity import gravity_n_np
from models.records import Drive, GpsFixes, GyroSamples, NavTrack, OdometrySamples, Swarm
from swarmnav.errors import InputError
from swarmnav.importers import gnss_time
from swarmnav.importers.imu import (ACCEL_IDS, GYRO_IDS, nominal_imu_swarm, quantum,
                                    sample_rate_hz)
from swarmnav.io.aiding import KMH_PER_MS, KMH_RATIO_TOLERANCE, looks_like_kmh

log = logging.getLogger(__name__)

SENSOR_IDS = ACCEL_IDS
FRD_TO_FLU = np.diag([1.0, -1.0, -1.0])     # v_flu = FRD_TO_FLU @ v_frd (and back)
DEFAULT_SIGMA_H_M = 1.0         # per-axis horizontal sigma without poses to measure it
DEFAULT_SIGMA_V_M = 2.0
MIN_FIXES_FOR_SIGMA = 30        # fixes within the poses' span to measure the sigmas
MIN_SIGMA_M = 0.1               # a consumer receiver's fix is not taken as better than this
BOOT_OFFSET_TOLERANCE_S = 1e-3   # spread of frame_gps_times - frame_times that is still one clock
NOMINAL_SWARM_NOTE = (
    "nominal placement, a guess: the phone accelerometer and gyro triads of the comma device, "
    "axes [forward, right, down] turned into FLU; positions unknown, set to (0, 0, 0). In this "
    "drive O_B is the camera of the global poses, not the rear axle")
WHEEL_ORDER = (2, 3, 0, 1)       # the segment's [fl, fr, rl, rr] -> FORMATS.md's (rl, rr, fl, fr)
SPEED_COMPARE_MIN_MS = 2.0       # compare CAN and u-blox speeds only above this
TRACK_BIN_S = 1.0                # bins of the track-width regression
TRACK_MAX_REL_SIGMA = 0.15       # an estimated track with a larger relative sigma is not used
TRACK_RANGE_M = (1.0, 2.5)       # a car's track width

FILES = {
    "accel_t": ("processed_log/IMU/accelerometer/t", (None,)),
    "accel": ("processed_log/IMU/accelerometer/value", (None, 3)),
    "gyro_t": ("processed_log/IMU/gyro/t", (None,)),
    "gyro": ("processed_log/IMU/gyro/value", (None, 3)),
    "gnss_t": ("processed_log/GNSS/live_gnss_ublox/t", (None,)),
    "gnss": ("processed_log/GNSS/live_gnss_ublox/value", (None, 6)),
    "pose_t": ("global_pose/frame_times", (None,)),
    "pose_gps": ("global_pose/frame_gps_times", (None, 2)),
    "pose_r": ("global_pose/frame_positions", (None, 3)),
    "pose_v": ("global_pose/frame_velocities", (None, 3)),
    "pose_q": ("global_pose/frame_orientations", (None, 4)),
}
# optional arrays: the CAN speed and the wheel speeds (both or neither of each pair)
CAN_FILES = {
    "can_t": ("processed_log/CAN/speed/t", (None,)),
    "can": ("processed_log/CAN/speed/value", (None, 1)),
    "wheel_t": ("processed_log/CAN/wheel_speed/t", (None,)),
    "wheel": ("processed_log/CAN/wheel_speed/value", (None, 4)),
}


@dataclass
class Comma2k19Import:
    """What :func:`import_segment` produces.

    Attributes
    ----------
    drive : Drive
        accel, gps and reference, ENU about the first fix, ``epoch_gpst`` set.
    nominal_swarm : Swarm
        The triads' nominal axes (accelerometer and gyro) and a nominal odometer when the drive
        has odometry; positions a guess (see :data:`NOMINAL_SWARM_NOTE`).
    epoch_ns : int, GPS nanoseconds of ``t = 0``
    boot_to_gps_ns : int, GPS nanoseconds minus boot nanoseconds
    report : dict, the clocks and offsets measured (:func:`timing_report`)
    """

    drive: Drive
    nominal_swarm: Swarm
    epoch_ns: int
    boot_to_gps_ns: int
    report: dict = field(default_factory=dict)


def load_segment(segment_dir) -> dict:
    """Load and shape-check the arrays of a segment (see :data:`FILES`).

    Raises
    ------
    InputError
        Naming the missing or malformed file.
    """
    root = Path(segment_dir)
    if not root.is_dir():
        raise InputError(root, "no such segment directory" if not root.exists()
                         else "not a directory; expected a comma2k19 segment directory")
    out = {}
    files = dict(FILES)
    for key, (rel, shape) in CAN_FILES.items():
        if (root / rel).exists() or (root / rel).parent.exists():   # a pair: both or neither
            files[key] = (rel, shape)
    for key, (rel, shape) in files.items():
        path = root / rel
        if not path.is_file():
            raise InputError(path, "missing: a comma2k19 segment needs this array "
                             "(a .npy file saved without its extension)")
        try:
            arr = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as err:
            raise InputError(path, f"not a NumPy array file ({err})") from None
        arr = np.asarray(arr, float)
        if arr.ndim != len(shape) or (len(shape) == 2 and arr.shape[1] != shape[1]):
            want = "(N,)" if len(shape) == 1 else f"(N, {shape[1]})"
            raise InputError(path, f"array of shape {arr.shape}; expected {want}")
        if not np.all(np.isfinite(arr)):
            row = int(np.flatnonzero(~np.all(np.isfinite(arr.reshape(len(arr), -1)), 1))[0])
            raise InputError(path, f"row {row} is not finite")
        out[key] = arr
    pairs = [("accel_t", "accel"), ("gyro_t", "gyro"), ("gnss_t", "gnss"),
             ("pose_t", "pose_gps"), ("pose_t", "pose_r"), ("pose_t", "pose_v"),
             ("pose_t", "pose_q"), ("can_t", "can"), ("wheel_t", "wheel")]
    for t_key, v_key in pairs:
        if v_key in out and len(out[t_key]) != len(out[v_key]):
            raise InputError(root / files[v_key][0], f"{len(out[v_key])} rows but its times "
                             f"({files[t_key][0]}) have {len(out[t_key])}")
    for t_key in ("accel_t", "gyro_t", "gnss_t", "pose_t", "can_t", "wheel_t"):
        if t_key not in out:
            continue
        bad = np.flatnonzero(np.diff(out[t_key]) <= 0)
        if bad.size:
            raise InputError(root / files[t_key][0], f"times not strictly increasing at row "
                             f"{bad[0] + 1}")
    if "can" in out:
        out["can"] = out["can"][:, 0]
    return out


def boot_to_gps_offset_ns(pose_t, pose_gps, path=None) -> int:
    """GPS minus boot time (ns) from the poses' two clocks; raises if it is not one constant."""
    gps_s = pose_gps[:, 0] * gnss_time.SECONDS_PER_WEEK + pose_gps[:, 1]
    diff = gps_s - pose_t
    spread = float(np.ptp(diff))
    if spread > BOOT_OFFSET_TOLERANCE_S:
        raise InputError(path, f"GPS time minus boot time varies by {spread:.6f} s over the "
                         f"poses; expected one constant offset (within "
                         f"{BOOT_OFFSET_TOLERANCE_S} s)")
    # week and TOW separately, to keep the nanoseconds exact
    week = int(pose_gps[0, 0])
    tow_minus_boot = float(np.median(pose_gps[:, 1] + (pose_gps[:, 0] - week)
                                     * gnss_time.SECONDS_PER_WEEK - pose_t))
    return week * 604800 * gnss_time.NS + int(round(tow_minus_boot * gnss_time.NS))


def _boot_ns(t_boot, offset_ns):
    return np.round(np.asarray(t_boot, float) * gnss_time.NS).astype(np.int64) + np.int64(offset_ns)


def reference_from_poses(t, r_e, v_e, q_wxyz_e_cam, origin_deg) -> NavTrack:
    """The body (FLU = camera FRD turned) track of the poses, in the ENU frame of ``origin_deg``.

    Parameters
    ----------
    t : (N,) float, s
    r_e : (N, 3) float, m, ECEF position
    v_e : (N, 3) float, m/s, ECEF velocity
    q_wxyz_e_cam : (N, 4) float, Hamilton quaternion ``(w, x, y, z)`` of camera -> ECEF
    origin_deg : (lat_deg, lon_deg, alt_m)

    Returns
    -------
    NavTrack
    """
    lat, lon, h = pymap3d.ecef2geodetic(r_e[:, 0], r_e[:, 1], r_e[:, 2])
    p_n = frames.geodetic_to_enu_np(lat, lon, h, origin_deg)
    mat_en0 = np.asarray(frames.mat_en(np.radians(origin_deg[0]), np.radians(origin_deg[1])),
                         float)
    v_n = v_e @ mat_en0                                       # mat_ne0 @ v_e, row-wise
    mat_e_cam = Rotation.from_quat(q_wxyz_e_cam[:, [1, 2, 3, 0]]).as_matrix()
    mat_nb = mat_en0.T @ mat_e_cam @ FRD_TO_FLU               # FLU body -> ENU
    yaw, pitch, roll = frames.euler_from_mat_np(mat_nb)
    rot = Rotation.from_matrix(mat_nb)
    # body rate: R_{k+1} = R_{k-1} exp([w]x dt) for a rate w in body axes
    omega_b = np.empty((len(t), 3))
    omega_b[1:-1] = ((rot[:-2].inv() * rot[2:]).as_rotvec()
                     / (t[2:] - t[:-2])[:, None])
    omega_b[0] = (rot[0].inv() * rot[1]).as_rotvec() / (t[1] - t[0])
    omega_b[-1] = (rot[-2].inv() * rot[-1]).as_rotvec() / (t[-1] - t[-2])
    # specific force: a_rel + 2 Omega x v - gamma (models package docstring)
    a_n = np.gradient(v_n, t, axis=0)
    lat0 = np.radians(origin_deg[0])
    earth_n = frames.EARTH_RATE * np.array([0.0, np.cos(lat0), np.sin(lat0)])
    f_n = a_n + 2.0 * np.cross(earth_n, v_n) - gravity_n_np(p_n, origin_deg)
    f_b = np.einsum("nji,nj->ni", mat_nb, f_n)                # mat_bn @ f_n
    return NavTrack(t=np.asarray(t, float), p_n=p_n, euler=np.stack([yaw, pitch, roll], -1),
                    v_n=v_n, omega_b=omega_b, f_b=f_b)


def best_lag(t_ref, x_ref, t_sig, x_sig, max_lag_s=0.5, step_s=0.002):
    """The delay ``d`` (s) of a signal's time stamps against a reference: the ``d`` that
    minimises ``sum |x_sig(t_ref + d) - x_ref(t_ref)|^2`` over a grid of ``step_s`` in
    ``[-max_lag_s, max_lag_s]``, refined by a parabola through the three best points.

    A positive ``d`` means the signal records an event ``d`` seconds later than the reference.

    Parameters
    ----------
    t_ref : (N,) s;  x_ref : (N, K)
    t_sig : (M,) s;  x_sig : (M, K), increasing ``t_sig``

    Returns
    -------
    lag_s : float
    rms : float, the RMS of the residual at that lag (units of ``x``)
    rms_at_zero : float, the RMS at zero lag
    """
    x_ref = np.asarray(x_ref, float).reshape(len(t_ref), -1)
    x_sig = np.asarray(x_sig, float).reshape(len(t_sig), -1)
    inside = (t_ref - max_lag_s >= t_sig[0]) & (t_ref + max_lag_s <= t_sig[-1])
    tr, xr = t_ref[inside], x_ref[inside]

    def cost(d):
        xi = np.stack([np.interp(tr + d, t_sig, x_sig[:, k]) for k in range(x_sig.shape[1])], -1)
        return float(np.mean(np.sum((xi - xr) ** 2, axis=1)))

    lags = np.arange(-max_lag_s, max_lag_s + 0.5 * step_s, step_s)
    costs = np.array([cost(d) for d in lags])
    k = int(np.argmin(costs))
    lag = float(lags[k])
    if 0 < k < len(lags) - 1:
        c0, c1, c2 = costs[k - 1:k + 2]
        denom = c0 - 2 * c1 + c2
        if denom > 0:
            lag += 0.5 * step_s * (c0 - c2) / denom
    return lag, float(np.sqrt(cost(lag))), float(np.sqrt(cost(0.0)))


def _minus_poses(t: np.ndarray, p_n: np.ndarray, ref: NavTrack):
    """``(inside (N,) bool, d (M, 3) m)``: fixes at ``t`` and ``p_n`` minus the reference
    interpolated to their times, for the fixes inside the reference's span."""
    inside = (t >= ref.t[0]) & (t <= ref.t[-1])
    p = np.stack([np.interp(t[inside], ref.t, ref.p_n[:, k]) for k in range(3)], -1)
    return inside, p_n[inside] - p


def _fix_offsets(gps: GpsFixes, ref: NavTrack):
    """Horizontal distance and along/cross/up components (m) of fixes against the
    interpolated reference (inside the reference's span)."""
    inside, d = _minus_poses(gps.t, gps.p_n, ref)
    v = np.stack([np.interp(gps.t[inside], ref.t, ref.v_n[:, k]) for k in range(2)], -1)
    heading = v / np.linalg.norm(v, axis=1, keepdims=True)
    along = np.sum(d[:, :2] * heading, axis=1)
    cross = heading[:, 0] * d[:, 1] - heading[:, 1] * d[:, 0]      # positive to the left
    return np.hypot(d[:, 0], d[:, 1]), along, cross, d[:, 2]


def fix_agreement(gps: GpsFixes, ref: NavTrack) -> dict:
    """How the fixes agree with the reference interpolated to their times (m): horizontal
    distance median / 95th percentile / max, and the median along-track, cross-track (left
    positive) and up offsets. Antenna vs camera lever arms are not removed."""
    dist, along, cross, up = _fix_offsets(gps, ref)
    return {"fixes_compared": int(dist.size),
            "horizontal_median_m": float(np.median(dist)),
            "horizontal_p95_m": float(np.percentile(dist, 95)),
            "horizontal_max_m": float(np.max(dist)),
            "along_median_m": float(np.median(along)), "cross_median_m": float(np.median(cross)),
            "up_median_m": float(np.median(up)), "up_std_m": float(np.std(up))}


def timing_report(seg: dict, drive: Drive, gps_boot: GpsFixes, gps_utc: GpsFixes,
                  boot_ns, epoch_ns) -> dict:
    """Clock checks and offsets against the poses (nothing is corrected).

    ``utc_minus_boot_s``: the fix record's UTC epoch minus its boot stamp, both in GPS time
    (negative: the fix arrives after its epoch). ``*_lag_s``: delay of each stream's stamps
    against the poses (:func:`best_lag`; positive = the stream is late).
    """
    ref = drive.reference
    diff = gps_utc.t - gps_boot.t
    rep = {"boot_to_gps_s": boot_ns / gnss_time.NS,
           "fix_utc_minus_boot_s": {"median": float(np.median(diff)),
                                    "std": float(np.std(diff)),
                                    "min": float(diff.min()), "max": float(diff.max())}}

    def to_t(t_boot):
        return gnss_time.seconds_since(_boot_ns(t_boot, boot_ns), epoch_ns)

    # fixes: position against pose position (horizontal), as a function of the stamp delay
    for name, g in (("fix_boot", gps_boot), ("fix_utc", gps_utc)):
        lag, rms, rms0 = best_lag(ref.t, ref.p_n[:, :2], g.t, g.p_n[:, :2], max_lag_s=0.5)
        rep[f"{name}_lag_s"] = lag
        rep[f"{name}_rms_at_lag_m"], rep[f"{name}_rms_at_zero_m"] = rms, rms0
        rep[f"{name}_agreement"] = fix_agreement(g, ref)
    # gyro (FLU) against the pose-derived body rate
    gyro = seg["gyro"] @ FRD_TO_FLU
    lag, rms, rms0 = best_lag(ref.t, ref.omega_b, to_t(seg["gyro_t"]), gyro)
    rep["gyro_lag_s"], rep["gyro_rms_at_lag_rads"], rep["gyro_rms_at_zero_rads"] = lag, rms, rms0
    rep["gyro_mean_minus_pose_rads"] = (np.mean(
        np.stack([np.interp(ref.t, to_t(seg["gyro_t"]), gyro[:, k]) for k in range(3)], -1)
        - ref.omega_b, axis=0)).tolist()
    # accelerometer (FLU) against the pose-derived specific force, both smoothed to ~5 Hz
    t_acc = drive.accel_t
    acc_s = _moving_average(drive.accel, t_acc, 0.2)
    f_s = _moving_average(ref.f_b, ref.t, 0.2)
    lag, rms, rms0 = best_lag(ref.t, f_s, t_acc, acc_s)
    rep["accel_lag_s"], rep["accel_rms_at_lag_ms2"], rep["accel_rms_at_zero_ms2"] = lag, rms, rms0
    acc_at_pose = np.stack([np.interp(ref.t, t_acc, acc_s[:, k]) for k in range(3)], -1)
    rep["accel_mean_minus_pose_ms2"] = np.mean(acc_at_pose - f_s, axis=0).tolist()
    return rep


def _moving_average(x, t, window_s):
    """Centred moving average over ``window_s`` of samples ``x`` (N, K) at roughly uniform
    times ``t``."""
    n = max(1, int(round(window_s / np.median(np.diff(t)))))
    kernel = np.ones(n) / n
    out = np.empty_like(np.asarray(x, float))
    for k in range(out.shape[1]):
        padded = np.pad(x[:, k], (n // 2, n - 1 - n // 2), mode="edge")
        out[:, k] = np.convolve(padded, kernel, mode="valid")
    return out


def speed_units(path, t_speed, speed, t_fix, fix_speed):
    """Check a CAN speed (N,) or speeds (N, K) against the u-blox speed and bring it to m/s.

    Returns
    -------
    speed_ms : like ``speed``, m/s (divided by 3.6 when the CAN values are km/h)
    ratio : float, the median CAN / u-blox speed ratio as read (before any conversion)
    unit : {"m/s", "km/h"}

    Raises
    ------
    InputError
        When the ratio is neither near 1 nor near 3.6, or no fix is fast enough to tell.
    """
    moving = fix_speed > SPEED_COMPARE_MIN_MS
    inside = moving & (t_fix >= t_speed[0]) & (t_fix <= t_speed[-1])
    if not inside.any():
        raise InputError(path, f"no u-blox fix faster than {SPEED_COMPARE_MIN_MS} m/s during "
                         f"the CAN speed's span, so its units cannot be checked")
    mean = np.mean(np.reshape(speed, (len(t_speed), -1)), axis=1)
    ratio = float(np.median(np.interp(t_fix[inside], t_speed, mean) / fix_speed[inside]))
    if looks_like_kmh(ratio):
        return np.asarray(speed) / KMH_PER_MS, ratio, "km/h"
    if abs(ratio - 1.0) < KMH_RATIO_TOLERANCE:
        return np.asarray(speed, float), ratio, "m/s"
    raise InputError(path, f"the CAN speed is {ratio:.3g} times the u-blox speed (median): "
                     f"neither m/s (1) nor km/h ({KMH_PER_MS})")


def track_from_yaw_rate(t_wheel, v_rl, v_rr, t_gyro, wz, bin_s: float = TRACK_BIN_S):
    """The rear track width (m) and its standard deviation from ``v_rr - v_rl = track * wz``.

    Both sides are averaged over bins of ``bin_s`` (the wheel quantisation and the gyro noise
    average out; the bins' residuals are nearly independent), and a line with an offset
    (different tyre radii) is fitted by least squares.

    Returns
    -------
    (track_m, sigma_m) : floats; NaN when fewer than 3 bins have data
    """
    edges = np.arange(max(t_wheel[0], t_gyro[0]), min(t_wheel[-1], t_gyro[-1]), bin_s)
    iw, ig = np.digitize(t_wheel, edges), np.digitize(t_gyro, edges)
    d, z = [], []
    for k in range(1, len(edges)):
        mw, mg = iw == k, ig == k
        if mw.any() and mg.any():
            d.append(np.mean(v_rr[mw] - v_rl[mw]))
            z.append(np.mean(wz[mg]))
    if len(d) < 3:
        return float("nan"), float("nan")
    a = np.column_stack([z, np.ones(len(z))])
    coef, *_ = np.linalg.lstsq(a, np.asarray(d), rcond=None)
    resid = np.asarray(d) - a @ coef
    cov = (resid @ resid / (len(d) - 2)) * np.linalg.pinv(a.T @ a)
    return float(coef[0]), float(np.sqrt(cov[0, 0]))


def odometry_from_can(seg: dict, root: Path, to_t, gyro: GyroSamples, fix_t, track_m=None):
    """``OdometrySamples`` from the segment's CAN arrays, and what was found about them.

    Parameters
    ----------
    seg : dict of the segment's arrays (:func:`load_segment`)
    root : Path, the segment (for messages)
    to_t : callable, boot seconds -> the drive's ``t_s``
    gyro : GyroSamples, FLU (its z axis gives the yaw rate for the track estimate)
    fix_t : (M,) s, the u-blox fixes' ``t_s`` (their speed is ``seg["gnss"][:, 2]``)
    track_m : float or None, the rear track (m); None: estimate it

    Returns
    -------
    (OdometrySamples or None, dict)
    """
    if "can" not in seg:
        return None, {"present": False}
    t = to_t(seg["can_t"])
    fix_speed = seg["gnss"][:, 2]
    speed, ratio, unit = speed_units(root / CAN_FILES["can"][0], t, seg["can"], fix_t, fix_speed)
    rep = {"present": True, "speed_unit": unit, "speed_over_ublox": ratio,
           "rate_hz": sample_rate_hz(t)}
    wheels = None
    if "wheel" in seg:
        t_w = to_t(seg["wheel_t"])
        raw, w_ratio, w_unit = speed_units(root / CAN_FILES["wheel"][0], t_w, seg["wheel"],
                                           fix_t, fix_speed)
        raw = raw[:, list(WHEEL_ORDER)]                       # -> rl, rr, fl, fr
        rep.update(wheel_unit=w_unit, wheels_over_ublox=w_ratio,
                   wheel_order="[front left, front right, rear left, rear right]",
                   wheel_resolution_ms=quantum(raw))
        if np.array_equal(seg["wheel_t"], seg["can_t"]):
            rep["speed_minus_wheel_mean_max_ms"] = float(np.max(np.abs(speed - raw.mean(1))))
            wheels = raw
        else:
            log.warning("%s: the wheel speeds are not stamped like the CAN speed; left out",
                        root)
    if wheels is not None and track_m is None:
        est, sigma = track_from_yaw_rate(t, wheels[:, 0], wheels[:, 1], gyro.t, gyro.rate[:, 2])
        rep.update(track_estimate_m=est, track_estimate_sigma_m=sigma)
        if (np.isfinite(est) and sigma < TRACK_MAX_REL_SIGMA * abs(est)
                and TRACK_RANGE_M[0] <= est <= TRACK_RANGE_M[1]):
            track_m = est
        else:
            log.warning("%s: the rear track width is not determined by this drive (%.2f +- "
                        "%.2f m from the yaw rate); the wheel speeds are left out: give the "
                        "track to keep them", root, est, sigma)
            wheels = None
    rep["track_m"] = track_m if wheels is not None else None
    odo = OdometrySamples(t=t, speed=speed, rate_hz=rep["rate_hz"], wheels=wheels,
                          resolution_ms=quantum(speed),
                          track_m=track_m if wheels is not None else None)
    rep["resolution_ms"] = odo.resolution_ms
    return odo, rep


def sigmas_from_poses(t: np.ndarray, p_n: np.ndarray,
                      poses: NavTrack) -> tuple[float, float] | None:
    """The per-axis horizontal and vertical sigma (m) of fixes at ``t`` (N,) s and ``p_n``
    (N, 3) m measured against the poses: the RMS of ``fix - pose`` (the poses interpolated to
    the fixes' times) about its mean over the segment, east and north pooled, each at least
    :data:`MIN_SIGMA_M`; None with fewer than :data:`MIN_FIXES_FOR_SIGMA` fixes within the
    poses' span."""
    _, d = _minus_poses(np.asarray(t, float), np.asarray(p_n, float), poses)
    if len(d) < MIN_FIXES_FOR_SIGMA:
        return None
    d = d - d.mean(axis=0)
    h = float(np.sqrt(np.mean(d[:, :2] ** 2)))
    return max(h, MIN_SIGMA_M), max(float(np.sqrt(np.mean(d[:, 2] ** 2))), MIN_SIGMA_M)


def import_segment(segment_dir, fix_time: str = "boot", sigma_h_m: float | None = None,
                   sigma_v_m: float | None = None,
                   track_m: float | None = None) -> Comma2k19Import:
    """Read a comma2k19 segment into a drive record (nothing is written).

    Parameters
    ----------
    segment_dir : str or Path
    fix_time : {"boot", "utc"}
        Time stamp of the fixes: the boot-time arrival (default) or the fix's UTC epoch.
    sigma_h_m, sigma_v_m : float or None, m
        The per-axis horizontal and the vertical standard deviation given to every fix; None:
        measured against the poses (:func:`sigmas_from_poses`), else the defaults.
    track_m : float or None, m
        The rear track width for the wheel speeds; None: estimated (module docstring).

    Returns
    -------
    Comma2k19Import
    """
    if fix_time not in ("boot", "utc"):
        raise ValueError(f"fix_time must be 'boot' or 'utc', got {fix_time!r}")
    if any(s is not None and not s > 0 for s in (sigma_h_m, sigma_v_m)):
        raise ValueError(f"sigmas must be positive, got {sigma_h_m}, {sigma_v_m}")
    if track_m is not None and not track_m > 0:
        raise ValueError(f"track_m must be positive, got {track_m}")
    root = Path(segment_dir)
    seg = load_segment(root)
    boot_ns = boot_to_gps_offset_ns(seg["pose_t"], seg["pose_gps"], root / FILES["pose_gps"][0])
    accel_ns = _boot_ns(seg["accel_t"], boot_ns)
    gnss_boot_ns = _boot_ns(seg["gnss_t"], boot_ns)
    gnss_utc_ns = np.array([gnss_time.gps_ns_from_unix_ms(ms) for ms in seg["gnss"][:, 3]],
                           dtype=np.int64)
    pose_ns = _boot_ns(seg["pose_t"], boot_ns)
    firsts = [accel_ns[0], _boot_ns(seg["gyro_t"][:1], boot_ns)[0], gnss_boot_ns[0],
              gnss_utc_ns[0], pose_ns[0]]
    firsts += [_boot_ns(seg[k][:1], boot_ns)[0] for k in ("can_t", "wheel_t") if k in seg]
    epoch_ns = gnss_time.floor_ns(int(min(firsts)))
    fixes = seg["gnss"]
    origin = (float(fixes[0, 0]), float(fixes[0, 1]), float(fixes[0, 4]))

    fix_p_n = frames.geodetic_to_enu_np(fixes[:, 0], fixes[:, 1], fixes[:, 4], origin)
    t_boot = gnss_time.seconds_since(gnss_boot_ns, epoch_ns)
    t_utc = gnss_time.seconds_since(gnss_utc_ns, epoch_ns)
    if np.any(np.diff(t_utc) <= 0):
        raise InputError(root / FILES["gnss"][0], "the fixes' UTC times are not strictly "
                         "increasing", column="UTC ms")
    reference = reference_from_poses(gnss_time.seconds_since(pose_ns, epoch_ns), seg["pose_r"],
                                     seg["pose_v"], seg["pose_q"], origin)
    measured = sigmas_from_poses(t_boot if fix_time == "boot" else t_utc, fix_p_n, reference)
    auto_source = "measured against the poses" if measured else "default (too few poses)"
    auto = measured or (DEFAULT_SIGMA_H_M, DEFAULT_SIGMA_V_M)
    sigma_source = {"sigma_h_m": "given" if sigma_h_m is not None else auto_source,
                    "sigma_v_m": "given" if sigma_v_m is not None else auto_source}
    sigma_h_m = float(auto[0] if sigma_h_m is None else sigma_h_m)
    sigma_v_m = float(auto[1] if sigma_v_m is None else sigma_v_m)

    def fixes_at(t):
        n = len(t)
        return GpsFixes(t=t, p_n=fix_p_n.copy(), sigma_h=np.full(n, sigma_h_m),
                        sigma_v=np.full(n, sigma_v_m))

    gps_boot, gps_utc = fixes_at(t_boot), fixes_at(t_utc)
    def to_t(t_boot):
        return gnss_time.seconds_since(_boot_ns(t_boot, boot_ns), epoch_ns)

    accel_t = gnss_time.seconds_since(accel_ns, epoch_ns)
    period = float(np.median(np.diff(accel_t)))
    gyro_t = to_t(seg["gyro_t"])
    gyro = GyroSamples(t=gyro_t, rate=seg["gyro"] @ FRD_TO_FLU, sensor_ids=list(GYRO_IDS),
                       rate_hz=sample_rate_hz(gyro_t))
    odometry, odo_report = odometry_from_can(seg, root, to_t, gyro, gps_boot.t, track_m)
    drive = Drive(origin_deg=origin, sensor_ids=list(SENSOR_IDS), accel_t=accel_t,
                  accel=seg["accel"] @ FRD_TO_FLU, accel_rate_hz=round(1.0 / period, 1),
                  antenna_b=np.zeros(3), epoch_gpst=gnss_time.format_iso_gpst(epoch_ns),
                  gps=gps_boot if fix_time == "boot" else gps_utc, reference=reference,
                  gyro=gyro, odometry=odometry)
    nominal = nominal_imu_swarm(np.eye(3), np.zeros(3), gyro_axes=(0, 1, 2),
                                odometry=odometry is not None)
    report = timing_report(seg, drive, gps_boot, gps_utc, boot_ns, epoch_ns)
    report["fix_time"] = fix_time
    report["gps_sigma"] = {"sigma_h_m": sigma_h_m, "sigma_v_m": sigma_v_m,
                           "source": sigma_source}
    report["odometry"] = odo_report
    log.info("%s: %d accelerometer samples (%.1f Hz), %d fixes, %d poses; epoch %s GPST",
             root, len(accel_t), 1.0 / period, len(gps_boot), len(reference), drive.epoch_gpst)
    return Comma2k19Import(drive=drive, nominal_swarm=nominal, epoch_ns=epoch_ns,
                           boot_to_gps_ns=boot_ns, report=report)
