"""The three strategies on exact polygons, against geometry.md's closed forms."""
import math

import numpy as np
import pytest

from scanner.wear import Reference, WearParams, stock_removal
from scanner.wear.frame import ToothSection
from scanner.wear.stock_removal import solve_tooth, tooth_sections

FINE = WearParams(tol_mm=1e-5)
# (params, depth tolerance of the single-face strategies, of min_removal's pair, relative area)
CASES = [(WearParams(), 0.003, 0.005, 0.025), (FINE, 0.0003, 0.001, 0.002)]


def _solve(sections, params=WearParams()):
    sections = sections if isinstance(sections, list) else [sections]
    per, _ = tooth_sections(sections, None, params)
    return per[0], solve_tooth(per[0], params)


def _mean_area(ts: list[ToothSection], pair) -> float:
    return float(np.mean([t.removed_area(*pair) for t in ts]))


def _chamfer_area(x, y, a, b, lr, lc, c):
    """Removed area (oblique units) on straight faces: strips along both faces, cut square
    by the window ends, the corner counted once, less the chamfer's air. c = cos(beta)."""
    return x * lc - x * x * c / 2 + y * lr - y * y * c / 2 - x * y - a * b / 2


def _chamfer_min_removal(a, b, lr, lc, c):
    """On the frontier X = a(1-t), Y = b t the removed area is convex in t: its stationary point."""
    t = (a * lc - a * a * c - b * lr + a * b) / (2 * a * b - c * (a * a + b * b))
    t = min(max(t, 0.0), 1.0)
    x, y = a * (1 - t), b * t
    return x, y, _chamfer_area(x, y, a, b, lr, lc, c)


@pytest.mark.parametrize("params,tol,tol_mixed,rel", CASES)
def test_chamfer_closed_form(tooth, params, tol, tol_mixed, rel):
    a, b, lr, lc = 0.15, 0.12, 1.0, 0.8
    t = tooth(chamfer=(a, b), rake_face_mm=lr, land_mm=lc, clearance_window_mm=lc)
    sb = math.sin(t.beta_rad)
    ts, sol = _solve(t.section(), params)
    # geometry.md: keep_length needs a sin(beta) on the clearance, keep_diameter b sin(beta) on the rake
    assert sol["keep_length"][0] == 0.0
    assert sol["keep_length"][1] == pytest.approx(a * sb, abs=tol)
    assert sol["keep_diameter"][1] == 0.0
    assert sol["keep_diameter"][0] == pytest.approx(b * sb, abs=tol)
    c = math.cos(t.beta_rad)
    assert _mean_area(ts, sol["keep_length"]) == pytest.approx(sb * _chamfer_area(a, 0, a, b, lr, lc, c), rel=rel)
    assert _mean_area(ts, sol["keep_diameter"]) == pytest.approx(sb * _chamfer_area(0, b, a, b, lr, lc, c), rel=rel)
    x, y, area_xy = _chamfer_min_removal(a, b, lr, lc, c)
    d_r, d_c = sol["min_removal"]
    assert d_c == pytest.approx(x * sb, abs=tol_mixed)
    assert d_r == pytest.approx(y * sb, abs=tol_mixed)
    mr = _mean_area(ts, sol["min_removal"])
    assert mr == pytest.approx(sb * area_xy, rel=rel)
    # the corner is ground once: a mixed pair beats either single face here (by 1.9 %; the
    # default 2 um tolerance takes 1.7 % off keep_length's area)
    beat = 0.985 if params is FINE else 1.0
    assert mr < beat * min(_mean_area(ts, sol["keep_length"]), _mean_area(ts, sol["keep_diameter"]))


def test_sharp_tooth_needs_nothing(tooth):
    ts, sol = _solve(tooth().section())
    for name, pair in sol.items():
        assert pair == (0.0, 0.0), name
        assert _mean_area(ts, pair) == pytest.approx(0.0, abs=1e-9)


def test_removed_area_matches_raster(tooth, raster):
    t = tooth(chamfer=(0.1, 0.2), land_mm=0.5)   # land runs into the secondary inside the window
    (ts,), _ = _solve(t.section())
    e, r_f, c_f = t.edge, t.r_f, t.c_f
    inv = np.linalg.inv(np.stack([r_f, c_f], axis=1))
    for d_r, d_c in [(0.0, 0.1), (0.19, 0.0), (0.05, 0.07)]:
        sb = ts.sin_beta

        def removed(p, d_r=d_r, d_c=d_c):
            xy = (p - e) @ inv.T
            q = p - e
            inside = ((xy[:, 0] >= 0) & (xy[:, 1] >= 0) & (q @ r_f <= ts.rake_window_mm)
                      & (q @ c_f <= ts.clearance_window_mm))
            return inside & ((xy[:, 0] < d_c / sb) | (xy[:, 1] < d_r / sb))

        window = e + np.array([[0, 0], [ts.rake_window_mm, 0], [0, ts.clearance_window_mm],
                               [ts.rake_window_mm, ts.clearance_window_mm]]) @ np.stack([r_f, c_f])
        assert ts.removed_area(d_r, d_c) == pytest.approx(raster(t.polygon(), removed, window, 0.002), rel=0.01)


@pytest.mark.parametrize("params,slack", [(WearParams(), None), (FINE, 1.5e-3)])
def test_rounded_edge(tooth, params, slack):
    rho = 0.05
    t = tooth(round_mm=rho)
    exact = rho * (1 + math.cos(t.beta_rad))  # E' on a face at the fillet's tangent point
    # a face within tol of the fillet is on it: the tangent point is found early by sqrt(2 rho tol)
    bias = math.sqrt(2 * rho * params.tol_mm) * math.sin(t.beta_rad)
    ts, sol = _solve(t.section(), params)
    for name, k in (("keep_length", 1), ("keep_diameter", 0)):
        got = sol[name][k]
        assert exact - (slack or bias + 1e-3) <= got <= exact + 1e-4, name
    mr = _mean_area(ts, sol["min_removal"])
    assert mr <= min(_mean_area(ts, sol["keep_length"]), _mean_area(ts, sol["keep_diameter"])) + 1e-12
    # the new edge is outside the fillet's reach: no worn point left on it
    d_r, d_c = sol["min_removal"]
    assert ts[0].feasible(d_r, d_c)
    assert not ts[0].feasible(0.5 * d_r, 0.5 * d_c)


def test_notches_on_the_faces(tooth):
    depth, y0, y1 = 0.03, 0.3, 0.4
    t = tooth(notches=[("clearance", y0, y1, depth)])
    sb = math.sin(t.beta_rad)
    _, sol = _solve(t.section(), FINE)
    assert sol["keep_length"][1] == pytest.approx(depth, abs=3e-4)      # grind the land below the notch
    assert sol["keep_diameter"][0] == pytest.approx(y1 * sb, abs=3e-4)  # or move E' past it along the land
    t = tooth(notches=[("rake", y0, y1, depth)])
    _, sol = _solve(t.section(), FINE)
    assert sol["keep_diameter"][0] == pytest.approx(depth, abs=3e-4)
    assert sol["keep_length"][1] == pytest.approx(y1 * sb, abs=3e-4)


def test_chip_over_a_short_z_range_sets_the_one_pair(tooth):
    """One pair of offsets per tooth for all sections: the chipped section decides."""
    a = 0.05
    sections = [tooth(chamfer=(a, a)).section(z) for z in (5.0, 10.0, 20.0)]
    chipped = tooth(chamfer=(a, a), notches=[("clearance", 0.3, 0.35, 0.08)]).section(15.0)
    ts, sol = _solve(sections[:2] + [chipped] + sections[2:], FINE)
    sb = math.sin(tooth().beta_rad)
    assert sol["keep_length"][1] == pytest.approx(0.08, abs=3e-4)
    assert sol["keep_diameter"][0] == pytest.approx(0.35 * sb, abs=3e-4)
    # sections without the chip alone would need only the chamfer's depth
    _, alone = _solve(sections, FINE)
    assert alone["keep_length"][1] == pytest.approx(a * sb, abs=3e-4)
    areas = [t.removed_area(*sol["keep_length"]) for t in ts]
    assert areas[2] < areas[0]  # the chip's notch is air: less to take there
    for pair in sol.values():
        assert all(t.feasible(*pair) for t in ts)


def test_mixed_pair_beats_both_where_the_land_runs_into_a_secondary(tooth):
    """A short land into a steep secondary makes clearance grinding grow faster than linear."""
    a, b = 0.15, 0.1
    t = tooth(chamfer=(a, b), land_mm=0.15, secondary_deg=40.0, rake_face_mm=0.3)
    sb = math.sin(t.beta_rad)
    ts, sol = _solve(t.section(), FINE)
    kl, kd, mr = (_mean_area(ts, sol[k]) for k in ("keep_length", "keep_diameter", "min_removal"))
    assert mr < 0.9 * min(kl, kd)
    # brute force along the chamfer's exact frontier X / a + Y / b = 1
    frontier = [(b * s * sb, a * (1 - s) * sb) for s in np.linspace(0, 1, 2001)]
    best = min(_mean_area(ts, p) for p in frontier)
    assert mr == pytest.approx(best, rel=2e-3)
    d_r, d_c = sol["min_removal"]
    assert d_c / (a * sb) + d_r / (b * sb) == pytest.approx(1.0, abs=0.01)


def test_block_two_teeth_diameters(tooth, two_teeth):
    t0 = tooth(chamfer=(0.1, 0.1), phi_deg=30.0)
    t1 = tooth(chamfer=(0.05, 0.05), phi_deg=210.0)
    block = stock_removal([two_teeth(t0, t1)], None, FINE)
    assert block["reference"] is None
    kl = block["strategies"]["keep_length"]
    radii = [np.linalg.norm(t.edge + c * t.r_f) for t, c in ((t0, 0.1), (t1, 0.05))]
    assert kl["new_diameter_mm"] == pytest.approx(2 * max(radii), abs=1e-3)
    assert kl["equalised_diameter_mm"] == pytest.approx(2 * min(radii), abs=1e-3)
    assert [t["index"] for t in kl["teeth"]] == [0, 1]
    sb = math.sin(t0.beta_rad)
    assert kl["teeth"][0]["clearance_depth_mm"] == pytest.approx(0.1 * sb, abs=3e-4)
    assert kl["teeth"][1]["clearance_depth_mm"] == pytest.approx(0.05 * sb, abs=3e-4)
    kd = block["strategies"]["keep_diameter"]
    assert kd["new_diameter_mm"] > kl["new_diameter_mm"]
    for name in ("keep_length", "keep_diameter", "min_removal"):
        for tt in block["strategies"][name]["teeth"]:
            assert tt["area_mm2"] == pytest.approx(np.mean([s["area_mm2"] for s in tt["sections"]]))


def _nominal(**kw):
    base = dict(source="family test", kind="nominal", flutes=1, diameter_mm=12.0, rake_deg=5.0,
                clearance_deg=12.0, wedge_deg=73.0, helix_deg=30.0, diameter_tol_mm=0.03, angle_tol_deg=1.0)
    return Reference(**{**base, **kw})


def test_hidden_rake_face_taken_from_the_reference(tooth):
    t = tooth(chamfer=(0.1, 0.2))
    seen = stock_removal([t.section()], _nominal(), FINE)
    hidden = t.section()
    hidden.teeth[0].rake_dir = None
    got = stock_removal([hidden], _nominal(), FINE)
    for name in ("keep_length", "keep_diameter", "min_removal"):
        a, b = seen["strategies"][name]["teeth"][0], got["strategies"][name]["teeth"][0]
        assert b["clearance_depth_mm"] == pytest.approx(a["clearance_depth_mm"], abs=1e-6)
        assert b["rake_depth_mm"] == pytest.approx(a["rake_depth_mm"], abs=1e-6)
    assert any("rake face not seen" in w and "reference" in w for w in got["warnings"])
    none = stock_removal([hidden], _nominal(rake_deg=None), FINE)
    for name in ("keep_length", "keep_diameter", "min_removal"):
        entry = none["strategies"][name]
        assert entry["new_diameter_mm"] is None
        assert entry["teeth"][0]["rake_depth_mm"] is None
        assert "rake face not seen" in entry["teeth"][0]["reason"]


def test_wear_beyond_the_window_is_null_with_reason(tooth):
    t = tooth(chamfer=(0.1, 0.2), clearance_window_mm=0.15)  # flank wear longer than the window
    block = stock_removal([t.section()], None, FINE)
    kd = block["strategies"]["keep_diameter"]
    assert kd["teeth"][0]["rake_depth_mm"] is None and "keep_diameter" in kd["reason"]
    assert block["strategies"]["keep_length"]["teeth"][0]["clearance_depth_mm"] == pytest.approx(
        0.1 * math.sin(t.beta_rad), abs=3e-4)


def test_noisy_dense_profile(tooth, dense):
    """2 um noise on a profile sampled every 2 um: smoothed, within 3 sigma of itself."""
    a, b = 0.1, 0.15
    t = tooth(chamfer=(a, b))
    sb = math.sin(t.beta_rad)
    sec = t.section()
    sec.profile_xy_mm = dense(sec.profile_xy_mm, 0.002, 0.002, seed=3)
    _, sol = _solve(sec, WearParams(noise_mm=0.002))
    assert sol["keep_length"][1] == pytest.approx(a * sb, abs=0.005)
    assert sol["keep_diameter"][0] == pytest.approx(b * sb, abs=0.005)
    # without knowing the noise, outliers read as chips: far more is ground
    _, naive = _solve(sec, WearParams(min_gap_mm=0.0, min_dip_mm=0.0))
    assert naive["keep_diameter"][0] > b * sb + 0.02


def test_tooth_profile_chain_is_preferred(tooth):
    """A tooth's own (open) profile chain, closed through the axis, replaces the section's."""
    t = tooth(chamfer=(0.1, 0.15))
    poly = t.polygon()  # land from the edge, secondary, core (2 points), flute (2), rake face to the edge
    chain = np.roll(poly, -5, axis=0)[:-2]   # flute -> rake -> edge -> land -> secondary: no core
    sec = t.section()
    ang = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    sec.profile_xy_mm = 3.0 * np.column_stack([np.cos(ang), np.sin(ang)])   # useless coarse profile
    sec.teeth[0].profile_xy_mm = chain
    _, sol = _solve(sec, WearParams(tol_mm=1e-5, edge_blur_mm=0.0))  # an exact chain: no optics to undo
    assert sol["keep_length"][1] == pytest.approx(0.1 * math.sin(t.beta_rad), abs=3e-4)


def test_sections_without_teeth_are_left_out(tooth):
    from scanner.wear import WearError, WornSection

    t = tooth(chamfer=(0.1, 0.1))
    empty = WornSection(80.0, np.zeros((0, 2)), [])
    block = stock_removal([empty, t.section(), empty], None, FINE)
    assert block["strategies"]["keep_length"]["teeth"][0]["clearance_depth_mm"] == pytest.approx(
        0.1 * math.sin(t.beta_rad), abs=3e-4)
    assert sum("has no teeth" in w for w in block["warnings"]) == 2
    with pytest.raises(WearError, match="with teeth"):
        stock_removal([empty], None)


def test_a_micron_dip_far_along_a_face_is_not_a_chip(tooth):
    """The demo's scan: a sharp tooth whose rake face dips 1.2 um below its line 1.1 mm from
    E (the flute bend's blur) read 1.12 mm of keep_length under a 1 um tolerance. Under the
    default 2 um it is the face; so is a 7 um dip between sound stretches (under min_dip_mm:
    form error, a 4f20's grazing-lit rake face), while a 15 um notch there is a chip and is cleared."""
    for depth in (0.0012, 0.007):
        dip = tooth(notches=[("rake", 1.10, 1.16, depth)], rake_face_mm=1.3)
        _, sol = _solve(dip.section())
        assert sol["keep_length"] == (0.0, 0.0) and sol["keep_diameter"] == (0.0, 0.0), depth
    chip = tooth(notches=[("rake", 1.10, 1.16, 0.015)], rake_face_mm=1.3)
    _, sol = _solve(chip.section())
    assert sol["keep_length"][1] > 1.0  # E' past the notch along the rake face
    assert sol["keep_diameter"][0] == pytest.approx(0.015, abs=3e-4)  # or the rake face ground below it, whole


def test_one_stray_point_between_sound_stretches_is_not_a_chip(tooth):
    """The paper head's sharp tooth: one profile point 11 um inside the body just past the
    restored corner read 77 um of keep_length. One vertex is no chip; two 30 um apart are."""
    t = tooth(rake_face_mm=1.3)
    e, r_f = np.asarray(t.edge, float), np.asarray(t.r_f, float)
    c_f = np.asarray(t.c_f, float)
    n_in = c_f - (c_f @ r_f) * r_f
    n_in /= np.linalg.norm(n_in)
    for inside, chip in (([0.30], False), ([0.30, 0.33], True)):
        sec = t.section()
        poly = np.asarray(sec.profile_xy_mm, float)
        xs = [0.25] + inside + [inside[-1] + 0.05]
        pts = np.array([e + x * r_f + (0.011 * n_in if x in inside else 0.0) for x in xs])
        # the rake face is the polygon's edge from E + rake_face_mm r_f to E
        i = int(np.argmin(np.linalg.norm(poly - (e + t.rake_face_mm * r_f), axis=1)))
        if np.allclose(poly[(i + 1) % len(poly)], e):
            sec.profile_xy_mm = np.vstack([poly[:i + 1], pts[::-1], poly[i + 1:]])
        else:
            assert np.allclose(poly[i - 1], e)
            sec.profile_xy_mm = np.vstack([poly[:i], pts, poly[i:]])
        _, sol = _solve(sec)
        assert (sol["keep_length"][1] > 0.3 * math.sin(t.beta_rad)) == chip, (inside, sol)


def test_a_restored_corner_needs_no_noise_tolerance(tooth):
    """A noisy profile's tolerance (here 12 um) lets a probe riding on its face enter a chamfer
    early; on the restored corner, a model, it must not: the closed forms hold again."""
    a, b = 0.08, 0.04
    t = tooth(chamfer=(a, b))
    sb = math.sin(t.beta_rad)
    params = WearParams()
    # vertices every 10 um, as a restored corner and the profile around it have them
    poly = t.polygon()
    poly = np.vstack([np.linspace(p, q, max(int(np.linalg.norm(q - p) / 0.01), 1), endpoint=False)
                      for p, q in zip(poly, np.roll(poly, -1, axis=0))])
    depths = {}
    for exact_within_mm in (0.0, 0.2):
        ts = ToothSection.build(10.0, 0, poly, t.edge, t.r_f, t.c_f, t.rake_face_mm,
                                t.land_mm + t.secondary_mm, params.tol_mm, sigma_mm=0.004,
                                exact_within_mm=exact_within_mm)
        assert ts.face_tol_mm["rake"] == pytest.approx(0.012)
        depths[exact_within_mm] = solve_tooth([ts], params)
    biased, exact = depths[0.0], depths[0.2]
    assert biased["keep_length"][1] < a * sb - 0.005  # the bias this removes
    assert exact["keep_length"][1] == pytest.approx(a * sb, abs=3e-4)
    assert exact["keep_diameter"][0] == pytest.approx(b * sb, abs=3e-4)
