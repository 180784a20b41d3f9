"""The gauge-pin check on analytic clouds: each error shows in its own figure, and fails its tolerance."""
import json

import numpy as np
import pytest

from scanner.calibrate.verify import Tolerances, VerifyError, verify_cylinder


def _pin(radius_of_z=lambda z: 5.0, centre_of_z=lambda z: (0.0, 0.0), noise_mm=0.0005, lobes_mm=0.0, seed=0):
    rng = np.random.default_rng(seed)
    z = rng.uniform(10, 40, 20000)
    phi = rng.uniform(0, 2 * np.pi, len(z))
    r = np.array([radius_of_z(v) for v in z]) + lobes_mm * np.cos(3 * phi) + rng.normal(0, noise_mm, len(z))
    c = np.array([centre_of_z(v) for v in z])
    return np.column_stack([c[:, 0] + r * np.cos(phi), c[:, 1] + r * np.sin(phi), z])


def test_a_true_pin_passes():
    got = verify_cylinder(_pin(), 10.0)
    assert got["pass"]["all"] and abs(got["diameter_error_um"]) < 0.5 and got["roundness_um"] < 3
    json.dumps(got)  # the report verify --out writes


@pytest.mark.parametrize("pin, failing, key, expect", [
    (dict(radius_of_z=lambda z: 5.004), "diameter", "diameter_error_um", 8.0),
    (dict(lobes_mm=0.004), "roundness", "roundness_um", 8.0),
    (dict(radius_of_z=lambda z: 5.0 + 0.0002 * (z - 25)), "taper", "taper_um", 0.4 * 0.9 * 30 * 0.98),
    # a bent pin: its centre also moves across a slab, which roundness sees too
    (dict(centre_of_z=lambda z: (0.0, 0.0001 * (z - 25) ** 2)), "straightness", "straightness_um", 6.0),
])
def test_each_error_fails_its_own_check(pin, failing, key, expect):
    got = verify_cylinder(_pin(**pin), 10.0, Tolerances(3.0, 3.0, 3.0, 3.0))
    assert not got["pass"][failing] and not got["pass"]["all"]
    assert abs(got[key]) > 0.8 * expect
    others = {"diameter", "taper"} if failing == "straightness" else set(got["pass"]) - {failing, "all"}
    assert all(got["pass"][name] for name in others)


def test_too_few_points_is_refused():
    with pytest.raises(VerifyError, match="points"):
        verify_cylinder(_pin()[:100], 10.0)
