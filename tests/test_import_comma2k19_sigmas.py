"""The comma2k19 importer's fix sigmas measured against the poses (sigmas_from_poses): the
scatter about the segment's mean difference, along and across the track and up, on synthetic
fixes of known noise."""
import numpy as np
import pytest

from models.records import GpsFixes, NavTrack
from swarmnav.importers.comma2k19 import MIN_FIXES_FOR_SIGMA, MIN_SIGMA_M, sigmas_from_poses


def poses_and_fixes(n_fixes: int, sigma_h: float, sigma_v: float, offset, seed: int = 1):
    """A curving drive at 15 m/s: poses at 20 Hz, fixes at 10 Hz with a constant offset and
    white noise of the given sigmas per axis."""
    t = np.arange(0.0, n_fixes / 10 + 1.0, 0.05)
    yaw = 0.02 * t
    p = np.column_stack([np.cumsum(15 * np.cos(yaw)) * 0.05, np.cumsum(15 * np.sin(yaw)) * 0.05,
                         0.1 * t])
    v = np.column_stack([15 * np.cos(yaw), 15 * np.sin(yaw), np.full_like(t, 0.1)])
    zeros = np.zeros((len(t), 3))
    poses = NavTrack(t=t, p_n=p, euler=np.column_stack([yaw, 0 * t, 0 * t]), v_n=v,
                     omega_b=zeros, f_b=zeros)
    rng = np.random.default_rng(seed)
    tf = 0.5 + np.arange(n_fixes) / 10
    pf = np.column_stack([np.interp(tf, t, p[:, i]) for i in range(3)]) + np.asarray(offset)
    pf += rng.normal(0, 1, pf.shape) * np.array([sigma_h, sigma_h, sigma_v])
    ones = np.ones(n_fixes)
    return GpsFixes(t=tf, p_n=pf, sigma_h=ones, sigma_v=ones), poses


def test_scatter_about_the_mean_difference_is_measured():
    n = 2000
    gps, poses = poses_and_fixes(n, 0.3, 0.6, offset=(1.2, -0.8, 2.0))
    h, v = sigmas_from_poses(gps.t, gps.p_n, poses)
    # the offset is common to every fix and left out; the sample sigma's relative sd is
    # 1 / sqrt(2 n) (1 / sqrt(4 n) for the two horizontal axes pooled)
    assert h == pytest.approx(0.3, rel=5 / np.sqrt(4 * n))
    assert v == pytest.approx(0.6, rel=5 / np.sqrt(2 * n))


def test_floor_and_too_few_fixes():
    gps, poses = poses_and_fixes(500, 0.001, 0.002, offset=(0, 0, 0))
    assert sigmas_from_poses(gps.t, gps.p_n, poses) == (MIN_SIGMA_M, MIN_SIGMA_M)
    gps, poses = poses_and_fixes(MIN_FIXES_FOR_SIGMA - 1, 0.3, 0.6, offset=(0, 0, 0))
    assert sigmas_from_poses(gps.t, gps.p_n, poses) is None
