"""Road design rules and the driver's comfort limits."""
import numpy as np
import pytest
from scipy.signal import welch

from models.sim import SimConfig, simulate_motion
from models.sim import roads
from models.sim.scenarios import ROAD_BUILDERS, road_length_for
from models.sim.suspension import VanParameters

SEED = 7
DURATION_S = 120.0
LATERAL_LIMIT_MS2 = 2.0            # comfort limit of plain and mountain
ACCEL_TOL_MS2 = 0.02               # m/s^2, slack on the longitudinal limits (smoothing)
PSD_REL_TOL = 0.3                  # ISO 8608 level within 30 % (one 12 km track, Welch)


@pytest.fixture(scope="module", params=["plain", "mountain"])
def road_motion(request):
    m = simulate_motion(SimConfig(scenario=request.param, duration_s=DURATION_S, seed=SEED))
    return request.param, m


def test_curvature_is_continuous_with_bounded_slope():
    for name, design in (("plain", roads.PLAIN_DESIGN), ("mountain", roads.MOUNTAIN_DESIGN)):
        road = ROAD_BUILDERS[name](road_length_for(name, 600.0), np.random.default_rng(SEED),
                                   VanParameters())
        slope = np.abs(np.diff(road.curvature)) / roads.ROAD_GRID_M
        # a clothoid's slope is 1 / (R L_s) <= 1 / (R^2 / 9) for the tightest radius allowed
        r_min = 20.0 if name == "mountain" else design.min_radius_m
        assert slope.max() <= 9.0 / r_min ** 2, name
        assert np.abs(road.grade).max() <= design.grade_max + 1e-12, name
        assert np.abs(road.superelevation).max() <= design.e_max + 1e-12, name


def test_superelevation_has_no_corner_where_it_reaches_its_cap():
    """Off the centre line a corner in the superelevation is a step in the surface's grade
    (``e' d``): at a mountain hairpin, 3.9 m off, a 1.6-deg pitch step within 5 cm. Where e
    reaches e_max it is rounded like the curvature: its slope changes by no more per grid step
    than a clothoid's does anywhere else."""
    road = ROAD_BUILDERS["mountain"](road_length_for("mountain", 600.0),
                                     np.random.default_rng(SEED), VanParameters())
    design = roads.MOUNTAIN_DESIGN
    slope = np.diff(road.superelevation) / roads.ROAD_GRID_M
    capped = np.abs(road.superelevation[1:]) > design.e_max - 1e-9
    assert capped.any(), "the road never reaches e_max: the test sees no cap"
    turn = np.abs(np.diff(slope))          # change of the slope per grid step
    # the largest change of e' anywhere but at the caps: the clothoids' own rounded corners
    near_cap = np.convolve(capped, np.ones(41), mode="same")[1:] > 0
    assert turn[near_cap].max() <= 1.5 * turn[~near_cap].max() + 1e-12


def test_plain_radii_respect_the_design_speed():
    road = ROAD_BUILDERS["plain"](8000.0, np.random.default_rng(SEED), VanParameters())
    assert np.abs(road.curvature).max() <= 1.0 / roads.PLAIN_DESIGN.min_radius_m + 1e-12
    # R_min = v^2 / (g (e + f)) = 400 / (9.81 * 0.19)
    assert roads.PLAIN_DESIGN.min_radius_m == pytest.approx(214.6, abs=0.1)


def test_bank_raises_the_outer_edge():
    road = ROAD_BUILDERS["plain"](8000.0, np.random.default_rng(SEED), VanParameters())
    left = road.curvature > 1e-3
    right = road.curvature < -1e-3
    assert left.any() and right.any()
    assert np.all(road.bank_roll[left] < 0) and np.all(road.bank_roll[right] > 0)
    up = road.grade > 0.002
    assert np.all(road.grade_pitch[up] < 0)


def test_roughness_follows_iso8608():
    rng = np.random.default_rng(SEED)
    tracks = roads.iso8608_tracks(240_000, roads.ROAD_GRID_M, "B", 1.7, rng)
    n, psd = welch(tracks[0], fs=1 / roads.ROAD_GRID_M, nperseg=2 ** 14)
    band = (n > 0.05) & (n < 1.5)
    expected = roads.ISO8608_GD0["B"] * (n[band] / roads.ISO8608_N0) ** -2
    ratio = np.median(psd[band] / expected)
    assert abs(ratio - 1) < PSD_REL_TOL
    # the tracks share the long wavelengths, not the short ones
    long_corr = np.corrcoef(tracks)[0, 1]
    assert long_corr > 0.5


def test_speed_profile_respects_comfort_limits(road_motion):
    name, m = road_motion
    info = m.info
    assert np.abs(info["a_lat"]).max() <= LATERAL_LIMIT_MS2
    assert info["a"].max() <= 1.2 + ACCEL_TOL_MS2
    assert info["a"].min() >= -2.0 - ACCEL_TOL_MS2
    assert info["v"].min() >= 0 and info["v"].max() <= (20.0 if name == "plain" else 12.0) + 1e-9
    # C1 speed: the acceleration has no jumps (bounded jerk on the grid)
    jerk = np.abs(np.diff(info["a"])) / np.diff(m.grid_t)
    assert jerk.max() < 4.0
    # starts from standstill, then drives off
    t = m.grid_t
    assert np.all(info["v"][t < 4.9] < 1e-9) and info["v"][-1] > 1.0


def test_calibration_scenario_works_short_and_excites_everything():
    m = simulate_motion(SimConfig(scenario="calibration", duration_s=600.0, seed=SEED))
    ev = m.evaluate(np.arange(0.0, 600.0, 0.05), specific_force=False)
    info = m.info
    assert info["a"].min() < -4.5                              # hard braking
    assert info["a_lat"].max() > 2.5 and info["a_lat"].min() < -2.5   # tight turns both ways
    assert np.abs(ev["euler"][:, 1]).max() > np.radians(5)      # the ramp
    assert np.abs(ev["alpha_b"][:, 1]).max() > 0.5              # bumps, rad/s^2
    short = simulate_motion(SimConfig(scenario="calibration", duration_s=60.0, seed=SEED))
    assert short.span[1] >= 60.0
