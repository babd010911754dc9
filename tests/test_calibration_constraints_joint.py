"""Constrained joint (errors-in-variables) calibration: every constraint kind holds in the joint
solution to the solver's tolerance, and the reported Cramer-Rao bound is the one on the
constraint manifold (against a closed-form null-space basis)."""
import numpy as np
import pytest

from calibration import CalibrationConfig
from calibration.constraints import (AxisInCone, AxisInPlane, Bounds, Common, ConstraintSet,
                                     Fix, Orthogonal)
from calibration.constraints_layer import cayley
from calibration.joint import calibrate_joint_detailed
from calibration.parameters import SensorLayout
from test_calibration_constraints import _board_swarm
from test_calibration_factory import SynthConfig, synthetic_drive

SOLVER_TOL = 1e-7           # constraint residual in the solution (m, rad, cosine)
CLOSED_FORM_RTOL = 1e-6     # constrained CRB against the closed form (relative)
ZERO_SIGMA = 1e-9           # the bound of a fixed parameter (rounding only)


@pytest.fixture(scope="module")
def drive():
    return synthetic_drive(SynthConfig(duration_s=30.0, n_sensors=5, seed=21))


def _by_id(res):
    return {s.id: s for s in res.sensors}


def test_fix_bounds_plane_cone_common_hold_in_the_joint_solution(drive):
    tr = drive.swarm_truth.sensors
    tilt = cayley(np.tan(np.radians(1.0) / 2) * np.array([1.0, 0, 0]))
    normal = np.cross(tilt @ tr[2].axis, [0.3, 0.5, 0.8])
    cone_dir = cayley(np.tan(np.radians(3.0) / 2) * np.array([0, 1.0, 0])) @ tr[3].axis
    x_max = tr[1].position_m[0] - 0.01
    cs = ConstraintSet((
        Fix("cad", ("a00",), position_m=tuple(tr[0].position_m), scale=1.0),
        Fix("known axis", ("a04",), axis=tuple(tr[4].axis), bias_ms2=0.01),
        Bounds("front wall", ("a01",), position_max_m=(x_max, None, None),
               bias_ms2=(-0.01, 0.01)),
        AxisInPlane("face", ("a02",), tuple(normal)),
        AxisInCone("nominal", ("a03",), tuple(cone_dir), np.radians(1.0)),
        Common("lot", ("a01", "a03"), scale=True)), "all kinds")
    res, _ = calibrate_joint_detailed(drive, CalibrationConfig(constraints=cs))
    assert res.success, res.message
    assert res.formulation == "joint"
    e = _by_id(res)
    assert np.allclose(e["a00"].position, tr[0].position_m, atol=SOLVER_TOL)
    assert abs(e["a00"].scale - 1.0) < SOLVER_TOL
    assert np.allclose(e["a04"].axis, tr[4].axis, atol=SOLVER_TOL)
    assert abs(e["a04"].bias_ms2 - 0.01) < SOLVER_TOL
    assert e["a01"].position[0] <= x_max + SOLVER_TOL
    assert -0.01 - SOLVER_TOL <= e["a01"].bias_ms2 <= 0.01 + SOLVER_TOL
    assert abs(e["a02"].axis @ normal) < SOLVER_TOL
    assert e["a03"].axis @ cone_dir >= np.cos(np.radians(1.0)) - SOLVER_TOL
    assert abs(e["a01"].scale - e["a03"].scale) < SOLVER_TOL
    assert res.stats["violated_constraints"] == []
    # a fixed parameter has a zero bound on the manifold
    assert np.all(np.asarray(e["a00"].crb["position_m"]) < ZERO_SIGMA)
    assert e["a04"].crb["axis_rad"][0] < ZERO_SIGMA


def test_boards_and_triads_hold_in_the_joint_solution():
    swarm, boards = _board_swarm()
    drv = synthetic_drive(SynthConfig(duration_s=30.0, seed=12), swarm=swarm)
    cs = ConstraintSet((boards[0], Orthogonal("triad 1", boards[1].sensors)), "boards")
    res, _ = calibrate_joint_detailed(drv, CalibrationConfig(constraints=cs))
    assert res.success, res.message
    e = _by_id(res)
    b = boards[0]
    pose = res.stats["board_poses"][0]
    rot, pos = np.asarray(pose["rotation"]), np.asarray(pose["position_m"])
    for k, sid in enumerate(b.sensors):
        assert np.allclose(e[sid].position, pos + rot @ np.asarray(b.offsets_m[k]),
                           atol=SOLVER_TOL)
        assert np.allclose(e[sid].axis, rot @ np.asarray(b.axes[k]), atol=SOLVER_TOL)
    ax = [e[s].axis for s in boards[1].sensors]
    for i in range(3):
        for j in range(i + 1, 3):
            assert abs(ax[i] @ ax[j]) < SOLVER_TOL


def test_constrained_crb_is_the_closed_form_on_the_manifold(drive):
    """A fixed p_z and a common scale: the manifold's basis is the identity without the p_z
    column and with the two scale columns merged, so ``C = N (N^T I N)^-1 N^T`` in closed form
    from the joint's own information."""
    tr = drive.swarm_truth.sensors
    cs = ConstraintSet((Fix("cad z", ("a00",), position_m=(None, None, tr[0].position_m[2])),
                        Common("lot", ("a01", "a02"), scale=True)), "closed form")
    res, motion = calibrate_joint_detailed(drive, CalibrationConfig(constraints=cs))
    assert res.success, res.message
    lay = SensorLayout(1)
    n = lay.size
    info = motion.information
    ids = [s.id for s in res.usable()]
    i0, i1, i2 = ids.index("a00"), ids.index("a01"), ids.index("a02")
    keep = [c for c in range(info.shape[0]) if c not in (i0 * n + 2, i2 * n + lay.scale)]
    basis = np.eye(info.shape[0])[:, keep]
    basis[i2 * n + lay.scale, keep.index(i1 * n + lay.scale)] = 1.0
    cov = basis @ np.linalg.inv(basis.T @ info @ basis) @ basis.T
    for k, sid in enumerate(ids):
        sl = slice(k * n, (k + 1) * n)
        sd = np.sqrt(np.clip(np.diag(cov[sl, sl]), 0, None))
        est = _by_id(res)[sid].crb
        np.testing.assert_allclose(est["position_m"], sd[lay.position], rtol=CLOSED_FORM_RTOL,
                                   atol=ZERO_SIGMA)
        np.testing.assert_allclose(est["scale"], sd[lay.scale], rtol=CLOSED_FORM_RTOL)
    assert _by_id(res)["a00"].crb["position_m"][2] < ZERO_SIGMA
