"""Normal gravity against closed-form values and an independent pymap3d computation."""
import numpy as np
import pymap3d

from models import gravity

ATOL_G = 1e-9          # m/s^2
ATOL_TILT = 1e-9       # rad


def test_somigliana_equator_pole_and_45_degrees():
    assert abs(gravity.normal_gravity(0.0, 0.0) - 9.7803253359) < ATOL_G
    assert abs(gravity.normal_gravity(np.pi / 2, 0.0) - 9.8321849378) < ATOL_G
    # WGS84 at 45 deg on the ellipsoid: 9.7803253359 (1 + k/2) / sqrt(1 - e^2/2) with
    # k = 0.00193185265241, e^2 = 0.00669437999013 (TR8350.2 table 3.4), worked by hand
    assert abs(gravity.normal_gravity(np.pi / 4, 0.0) - 9.806197769) < 1e-8


def test_free_air_gradient():
    lat = np.radians(45.0)
    gradient = (gravity.normal_gravity(lat, 100.0) - gravity.normal_gravity(lat, 0.0)) / 100.0
    assert abs(gradient - (-3.0861e-6)) < 0.002e-6      # the textbook 0.3086 mGal/m


def test_direction_is_the_ellipsoid_normal_where_the_vehicle_is():
    origin = (45.4064, 11.8768, 12.0)
    rng = np.random.default_rng(7)
    p_n = rng.uniform(-6000, 6000, (12, 3)) * [1, 1, 0.01]
    g = gravity.gravity_n_np(p_n, origin)
    lat, lon, alt = pymap3d.enu2geodetic(p_n[:, 0], p_n[:, 1], p_n[:, 2], *origin)
    up_e = np.stack([np.cos(np.radians(lat)) * np.cos(np.radians(lon)),
                     np.cos(np.radians(lat)) * np.sin(np.radians(lon)),
                     np.sin(np.radians(lat))], axis=1)
    up_n = np.stack(pymap3d.ecef2enuv(up_e[:, 0], up_e[:, 1], up_e[:, 2], origin[0], origin[1]), axis=1)
    np.testing.assert_allclose(-g / np.linalg.norm(g, axis=1)[:, None], up_n, atol=ATOL_TILT)
    magnitude = gravity.normal_gravity(np.radians(lat), alt)
    np.testing.assert_allclose(np.linalg.norm(g, axis=1), magnitude, atol=ATOL_G)


def test_tilt_is_about_0p16_mrad_per_km():
    g = gravity.gravity_n_np([[0, 0, 0], [1000.0, 0, 0], [0, 1000.0, 0]], (45.4, 11.9, 0.0))
    tilt = np.arctan2(np.hypot(g[:, 0], g[:, 1]), -g[:, 2])
    assert abs(tilt[0]) < 1e-12
    assert 0.150e-3 < tilt[1] < 0.165e-3 and 0.150e-3 < tilt[2] < 0.165e-3
