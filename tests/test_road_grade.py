"""The level-road grade's spread from the drive's fixes (``mhe.road_grade``): the fixes' climb
angle against a road of known grade, the intensity against the stationary variance of the
critically damped grade (a Lyapunov solve), and ``vehicle_problem`` taking it for one IMU from
the kept fixes only, capped at the road noise, and leaving a spread swarm's grade alone."""
from dataclasses import replace

import numpy as np
import pytest
from scipy.linalg import solve_continuous_lyapunov

from mhe.road_grade import (GRADE_FLOOR_RAD, GRADE_MARGIN, grade_noise, grade_rms,
                            grade_sigma)
from models.records import GpsFixes


def _fixes_on_a_grade(amplitude: float, speed: float = 20.0, seconds: float = 120.0,
                      sigma: float = 0.02, seed: int = 3) -> GpsFixes:
    """10-Hz fixes of a car driving east at ``speed`` over a road whose grade is
    ``amplitude sin(2 pi s / 600 m)``, with white position noise of ``sigma`` m."""
    t = np.arange(0.0, seconds, 0.1)
    s = speed * t
    length = 600.0
    height = -amplitude * length / (2 * np.pi) * np.cos(2 * np.pi * s / length)
    rng = np.random.default_rng(seed)
    p = np.column_stack([s, np.zeros_like(s), height]) + rng.normal(0, sigma, (t.size, 3))
    return GpsFixes(t, p, np.full(t.size, sigma), np.full(t.size, sigma))


def test_the_fixes_climb_angle_has_the_roads_rms():
    amplitude = 0.03                      # 3 % at the crests: RMS angle atan(g) ~ g / sqrt 2
    t = np.linspace(0.0, 2 * np.pi, 100001)
    truth = np.sqrt(np.mean(np.arctan(amplitude * np.sin(t)) ** 2))
    assert grade_rms(_fixes_on_a_grade(amplitude)) == pytest.approx(truth, rel=0.03)
    assert grade_rms(_fixes_on_a_grade(0.0, sigma=0.002)) < 0.1 * truth     # a flat road
    # the fixes' noise only opens the prior: 10-cm white noise reads a steeper road
    assert grade_rms(_fixes_on_a_grade(amplitude, sigma=0.1)) > grade_rms(
        _fixes_on_a_grade(amplitude, sigma=0.002))


def test_the_sigma_has_its_margin_and_floor_and_needs_motion():
    fixes = _fixes_on_a_grade(0.03)
    assert grade_sigma(fixes) == pytest.approx(GRADE_MARGIN * grade_rms(fixes))
    assert grade_sigma(_fixes_on_a_grade(0.0, sigma=0.002)) == GRADE_FLOOR_RAD
    standing = _fixes_on_a_grade(0.03, speed=2.0)
    assert grade_rms(standing) is None and grade_sigma(standing) is None


@pytest.mark.parametrize("sigma, hz", [(0.028, 0.05), (0.006, 0.05), (0.05, 0.2)])
def test_the_intensity_gives_the_stationary_sigma(sigma, hz):
    """``x'' = w - w_g^2 x - 2 w_g x'``: its stationary variance from the Lyapunov equation."""
    w = 2 * np.pi * hz
    a = np.array([[0.0, 1.0], [-w ** 2, -2 * w]])
    q = grade_noise(sigma, hz) ** 2
    p = solve_continuous_lyapunov(a, -np.array([[0.0, 0.0], [0.0, q]]))
    assert np.sqrt(p[0, 0]) == pytest.approx(sigma, rel=1e-9)


def test_one_imu_takes_the_grade_from_the_kept_fixes_capped_at_the_road_noise():
    from mhe.problem import ProblemConfig, vehicle_problem
    from mhe.synthetic import SyntheticDrive, synthesise
    from models.records import Swarm
    drive = synthesise(SyntheticDrive(duration_s=12.0, n_sensors=12, seed=1))
    triad = Swarm([replace(s, position_m=np.zeros(3)) for s in drive.swarm_truth.sensors[:3]])
    config = ProblemConfig(compile=False)
    hz = config.level_road_grade_hz
    noise = vehicle_problem(drive, triad, config).config.noise
    expected = grade_noise(grade_sigma(drive.gps), hz)
    assert expected < config.noise.road and noise.grade == pytest.approx(expected)
    # the fixes kept: the first half's climb alone
    keep = drive.gps.t < drive.gps.t[0] + 6.0
    steep = replace(drive, gps=replace(drive.gps, p_n=drive.gps.p_n + np.column_stack(
        [np.zeros((len(drive.gps), 2)), np.where(keep, 0.0, 0.5 * (drive.gps.t - 6.0))])))
    kept = vehicle_problem(steep, triad, config, keep).config.noise.grade
    assert kept == pytest.approx(grade_noise(grade_sigma(drive.gps.slice(keep)), hz))
    # the hidden half climbs at 0.5 m/s: with it the prior would open, up to the road noise
    assert vehicle_problem(steep, triad, config).config.noise.grade == config.noise.road
    own = replace(config, noise=replace(config.noise, grade=0.002))
    assert vehicle_problem(drive, triad, own).config.noise.grade == 0.002
    assert vehicle_problem(drive, drive.swarm_truth, config).config.noise.grade is None
