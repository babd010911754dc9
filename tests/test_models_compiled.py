"""Compiled CasADi functions equal the interpreted ones and are built once."""
import numpy as np

from models import compiled
from models.vehicle import VehicleConfig, VehicleParameters, vehicle_model

ATOL = 1e-12


def test_compiled_step_equals_interpreted_and_reuses_the_build(tmp_path, monkeypatch):
    monkeypatch.setenv("SWARMNAV_CACHE", str(tmp_path))
    model = vehicle_model(VehicleConfig(n_sensors=2))
    fast = compiled.compiled(model.step)
    rng = np.random.default_rng(31)
    theta = VehicleParameters().vector()
    for _ in range(5):
        x, w = rng.normal(size=model.nx), rng.normal(size=model.nw)
        np.testing.assert_allclose(np.array(fast(x, w, 0.01, theta)),
                                   np.array(model.step(x, w, 0.01, theta)), atol=ATOL)
    built = sorted((tmp_path / "compiled").glob("*.so"))
    assert len(built) == 1
    mtime = built[0].stat().st_mtime_ns
    compiled.compiled(model.step)
    assert sorted((tmp_path / "compiled").glob("*.so")) == built
    assert built[0].stat().st_mtime_ns == mtime
