"""The SDF ray caster against closed-form shapes."""
import numpy as np
import pytest

from scanner.twin.trace import HIT_TOL_MM, Surface, cylinder_span, first_hit, normals, unblocked


def sphere(r=2.0, c=(0.0, 0.0, 5.0)):
    c = np.asarray(c)
    return Surface(lambda p: np.linalg.norm(p - c, axis=1) - r, 1.0, r + np.hypot(*c[:2]), c[2] - r, c[2] + r), c


def test_first_hit_on_a_sphere_to_a_tenth_of_a_micron():
    surf, c = sphere()
    rng = np.random.default_rng(1)
    o = np.array([30.0, 4.0, 6.0])
    target = c + rng.uniform(-1.9, 1.9, (2000, 3))
    d = target - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t_in, t_out = cylinder_span(surf, o, d)
    t = first_hit(surf, o, d, t_in, t_out)
    # closed form: |o + t d - c| = r
    b = d @ (o - c)
    with np.errstate(invalid="ignore"):
        exact = -b - np.sqrt(b * b - (np.sum((o - c) ** 2) - 4.0))
    hit = np.isfinite(exact)
    assert np.array_equal(np.isfinite(t), hit)
    assert np.max(np.abs(t[hit] - exact[hit])) < HIT_TOL_MM


def test_rays_that_miss_or_leave_the_span_return_inf():
    surf, c = sphere()
    o = np.array([30.0, 0.0, 5.0])
    d = np.array([[-1.0, 0.0, 0.0], [-1.0, 0.2, 0.0], [1.0, 0.0, 0.0]])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t_in, t_out = cylinder_span(surf, o, d)
    t = first_hit(surf, o, d, t_in, np.minimum(t_out, [20.0, np.inf, np.inf]))
    assert np.isinf(t).all()  # stopped before the sphere, missed it, pointed away
    assert first_hit(surf, o, d[:1], t_in[:1], t_out[:1])[0] == pytest.approx(28.0, abs=HIT_TOL_MM)


def test_normals_and_shadow_rays():
    surf, c = sphere()
    p = c + 2.0 * np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0]])
    assert np.allclose(normals(surf, p), (p - c) / 2.0, atol=1e-6)
    light = np.array([50.0, 0.0, 5.0])
    # the +x point faces the light; a point on the far side (-x) faces away: its own body shades it
    far = c + 2.0 * np.array([[-0.6, 0.8, 0.0]])
    pts = np.vstack([p[:1], far])
    assert unblocked(surf, pts, normals(surf, pts), light).tolist() == [True, False]


def test_an_occluder_blocks_the_shadow_ray():
    centres, radii = np.array([[0.0, 0, 5], [10.0, 0, 5]]), np.array([1.0, 0.3])

    def two_spheres(p):
        return np.min(np.linalg.norm(p[:, None] - centres[None], axis=2) - radii, axis=1)

    surf = Surface(two_spheres, 1.0, 11.0, 4.0, 6.0)
    p = np.array([[1.0, 0, 5], [0.6, 0.8, 5]])
    free = unblocked(surf, p, normals(surf, p), np.array([40.0, 0, 5]))
    assert free.tolist() == [False, True]  # the first looks straight into the small sphere
