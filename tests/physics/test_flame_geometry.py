"""Tests of enginecal.physics.flame_geometry: chamber geometry and spherical flame tables.

Analytic references: the sphere ∩ flat-disc slicing of docs/physics.md §4 (itself checked against
the free sphere and the hemisphere), closed-form roof / dome / plug-body volumes, and Monte-Carlo
sampling of `Chamber.contains`. Area comparisons are restricted to radii where A_f exceeds 2 % of
its peak at that piston position (a relative error is meaningless where A_f → 0).
"""

import dataclasses
import math
import time
import types

import numpy as np
import pytest
from scipy import integrate

from enginecal.physics.flame_geometry import (
    PLUG_BODY_GAP_M,
    Chamber,
    FlameTable,
    build_flame_table,
    fibonacci_directions,
    flame_radius_area,
    flat_disc_sphere_intersection,
    pent_roof_volume_m3,
)

# Default engine (dissertation 2.4 L): bore 87.5, stroke 101, rod 155 mm, CR 9.4.
B, S, L, CR = 0.0875, 0.101, 0.155, 9.4
R = B / 2.0
VD = math.pi * B**2 / 4.0 * S
VC = VD / (CR - 1.0)


def spec_namespace(**chamber_overrides):
    """An EngineSpec stand-in with the default geometry and chamber sections (mm, deg)."""
    chamber = dict(
        head="pent_roof", roof_angle_intake_deg=22.0, roof_angle_exhaust_deg=22.0,
        roof_height_mm=17.7, ridge_offset_mm=0.0, crown="dome", crown_height_mm=4.0,
        crown_radius_mm=32.0, spark_plug_x_mm=0.0, spark_plug_y_mm=0.0, spark_plug_z_mm=13.0,
        spark_plug_body_radius_mm=4.0,
    )
    chamber.update(chamber_overrides)
    geometry = types.SimpleNamespace(bore_mm=87.5, stroke_mm=101.0, conrod_mm=155.0,
                                     compression_ratio=9.4)
    return types.SimpleNamespace(geometry=geometry, chamber=types.SimpleNamespace(**chamber))


def flat_disc(plug_xyz_m, body_m=0.0):
    return Chamber.from_dimensions(head="flat", crown="flat", spark_plug_xyz_m=plug_xyz_m,
                                   spark_plug_body_radius_m=body_m)


def integrated_area_m3(tab, j):
    """∫_0^r A_f ds per column j, with A_f/r² linear within each r cell (exact for a free
    sphere): the volume that the area table implies, to compare with the ray volume."""
    r = tab.r_m
    g = np.empty(r.size)
    g[1:] = tab.area_m2[1:, j] / r[1:] ** 2
    g[0] = g[1]
    slope = np.diff(g) / np.diff(r)
    cell = (g[:-1] - slope * r[:-1]) * np.diff(r**3) / 3.0 + slope * np.diff(r**4) / 4.0
    return np.concatenate([[0.0], np.cumsum(cell)])


@pytest.fixture(scope="module")
def default_chamber():
    return Chamber.from_spec(spec_namespace())


@pytest.fixture(scope="module")
def default_table(default_chamber):
    return build_flame_table(default_chamber)


@pytest.fixture(scope="module")
def no_body_table(default_chamber):
    return build_flame_table(dataclasses.replace(default_chamber, spark_plug_body_radius_m=0.0))


# ----------------------------------------------------------------------------------------------
# analytic reference
# ----------------------------------------------------------------------------------------------


def test_reference_free_sphere():
    r = np.array([1e-3, 3e-3, 5.9e-3])
    for offset in (0.0, 0.02):
        v, a = flat_disc_sphere_intersection(r, B, 0.012, offset, 0.006)
        np.testing.assert_allclose(v, 4.0 / 3.0 * math.pi * r**3, rtol=1e-9)
        np.testing.assert_allclose(a, 4.0 * math.pi * r**2, rtol=1e-9)


def test_reference_hemisphere_on_head_plane():
    r = np.array([2e-3, 8e-3, 11.9e-3])
    for offset in (0.0, 0.03):
        v, a = flat_disc_sphere_intersection(r, B, 0.012, offset, 0.0)
        np.testing.assert_allclose(v, 2.0 / 3.0 * math.pi * r**3, rtol=1e-9)
        np.testing.assert_allclose(a, 2.0 * math.pi * r**2, rtol=1e-9)


def test_reference_sphere_containing_the_disc():
    v, a = flat_disc_sphere_intersection(0.2, B, 0.012, 0.015, 0.005)
    assert v == pytest.approx(math.pi * R**2 * 0.012, rel=1e-9)
    assert a == 0.0


def test_reference_area_is_volume_derivative():
    r, h = 0.03, 0.012
    dr = 1e-6
    vp, _ = flat_disc_sphere_intersection(r + dr, B, h, 0.015, 0.005)
    vm, _ = flat_disc_sphere_intersection(r - dr, B, h, 0.015, 0.005)
    _, a = flat_disc_sphere_intersection(r, B, h, 0.015, 0.005)
    assert (vp - vm) / (2 * dr) == pytest.approx(a, rel=1e-6)


def test_fibonacci_directions_are_unit_and_equal_area():
    n = 5000
    d = fibonacci_directions(n)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, rtol=1e-14)
    assert np.abs(d.mean(axis=0)).max() < 2e-3
    for mu in (-0.7, 0.1, 0.93):  # equal weights 4π/N reproduce cap areas to 1/N
        assert abs((d[:, 2] > mu).mean() - (1 - mu) / 2) <= 1.0 / n
    with pytest.raises(ValueError, match=r"^n_dir: 4: allowed >= 16$"):
        fibonacci_directions(4)


# ----------------------------------------------------------------------------------------------
# chamber geometry
# ----------------------------------------------------------------------------------------------


def test_default_chamber_volume_and_clearance(default_chamber):
    ch = default_chamber
    assert ch.deck_clearance_m == pytest.approx(Chamber.from_dimensions().deck_clearance_m)
    assert ch.clearance_volume_m3 == pytest.approx(VC, rel=1e-14)
    x_p = np.linspace(0.0, S, 11)
    np.testing.assert_allclose(ch.volume_m3(x_p), VC + math.pi * B**2 / 4.0 * x_p, rtol=1e-12)
    assert ch.volume_m3(S) / ch.volume_m3(0.0) == pytest.approx(CR, rel=1e-12)
    assert ch.deck_clearance_m > 0.0
    assert ch.dome_roof_gap_tdc_m > 0.0
    # the gap at TDC is never below the dome top's clearance to the ridge-line roof
    dome_top = -ch.deck_clearance_m + ch.crown_height_m
    assert ch.dome_roof_gap_tdc_m <= ch.roof_height_m - dome_top + 1e-12


def test_roof_volume_closed_form():
    alpha = 22.0
    h = R * math.tan(math.radians(alpha))  # roof meets the deck exactly at the bore edge
    v = pent_roof_volume_m3(B, h, alpha, alpha, 0.0)
    assert v == pytest.approx(math.pi * R**2 * h - 4.0 / 3.0 * math.tan(math.radians(alpha))
                              * R**3, rel=1e-12)
    # asymmetric roof with squish bands and an offset ridge against plain quadrature
    h, a_in, a_ex, xr = 0.012, 25.0, 18.0, 0.004

    def z_roof(x):
        t = math.tan(math.radians(a_in if x < xr else a_ex))
        return max(0.0, h - t * abs(x - xr))

    ref = integrate.quad(lambda x: z_roof(x) * 2.0 * math.sqrt(R * R - x * x), -R, R,
                         points=[xr, xr - h / math.tan(math.radians(a_in)),
                                 xr + h / math.tan(math.radians(a_ex))],
                         epsabs=0.0, epsrel=1e-12, limit=200)[0]
    assert pent_roof_volume_m3(B, h, a_in, a_ex, xr) == pytest.approx(ref, rel=1e-10)


def test_dome_and_plug_body_volumes(default_chamber):
    ch = default_chamber
    h, a = ch.crown_height_m, ch.crown_radius_m
    assert ch.dome_volume_m3 == pytest.approx(math.pi * h * (3 * a * a + h * h) / 6.0, rel=1e-14)
    # plug body on the ridge: ∫∫ over its footprint of (roof − z_b), roof = h_r − tanα |x|
    zb = ch.spark_plug_xyz_m[2] + PLUG_BODY_GAP_M
    rb, t = ch.spark_plug_body_radius_m, math.tan(math.radians(22.0))
    ref = integrate.dblquad(lambda y, x: max(ch.roof_height_m - t * abs(x) - zb, 0.0),
                            -rb, rb, lambda x: -math.sqrt(rb * rb - x * x),
                            lambda x: math.sqrt(rb * rb - x * x), epsabs=1e-14)[0]
    assert ch.plug_body_volume_m3 == pytest.approx(ref, rel=1e-7)


def test_surface_areas():
    flat = flat_disc((0.0, 0.0, -0.004))
    head, liner, piston = flat.surface_areas_m2(0.01)
    assert head == pytest.approx(math.pi * R**2, rel=1e-14)
    assert piston == pytest.approx(math.pi * R**2, rel=1e-14)
    assert liner == pytest.approx(math.pi * B * (flat.deck_clearance_m + 0.01), rel=1e-14)
    # pent roof with squish bands and an offset ridge: area of the graph of z_roof over the disc,
    # sqrt(1 + z_x²) dA, plus the bore wall above the deck, ∮ z_roof(R cos ψ) R dψ, by quadrature
    ch = Chamber.from_dimensions(roof_height_m=0.012, roof_angle_intake_deg=25.0,
                                 roof_angle_exhaust_deg=18.0, ridge_offset_m=0.004,
                                 spark_plug_xyz_m=(0.004, 0.0, 0.008))
    t_in, t_ex = math.tan(math.radians(25.0)), math.tan(math.radians(18.0))

    def slope(x):
        z = 0.012 - (t_in if x < 0.004 else t_ex) * abs(x - 0.004)
        return 0.0 if z <= 0.0 else (t_in if x < 0.004 else t_ex)

    ref = integrate.quad(lambda x: math.sqrt(1.0 + slope(x) ** 2) * 2 * math.sqrt(R * R - x * x),
                         -R, R, points=[0.004, 0.004 - 0.012 / t_in, 0.004 + 0.012 / t_ex],
                         epsabs=0.0, epsrel=1e-12, limit=200)[0]
    ref += integrate.quad(lambda p: ch.roof_z_m(R * math.cos(p)) * R, 0.0, 2 * math.pi,
                          points=[math.acos((0.004 - 0.012 / t_in) / R), math.acos(0.004 / R),
                                  math.acos((0.004 + 0.012 / t_ex) / R)],
                          epsabs=0.0, epsrel=1e-12, limit=200)[0] * 1.0
    head, liner, piston = ch.surface_areas_m2(np.array([0.0, 0.05]))
    np.testing.assert_allclose(head, ref, rtol=1e-10)
    np.testing.assert_allclose(liner, math.pi * B * (ch.deck_clearance_m + np.array([0, 0.05])))
    np.testing.assert_allclose(piston, math.pi * R**2 + math.pi * ch.crown_height_m**2)


def test_head_side_wall_where_the_roof_meets_the_bore_above_the_deck():
    ch = Chamber.from_dimensions(compression_ratio=8.0, crown="flat", roof_height_m=0.021,
                                 spark_plug_xyz_m=(0.0, 0.0, 0.015))
    assert ch.deck_clearance_m > 0.0
    t = math.tan(math.radians(22.0))
    planes = 2.0 * (math.pi * R**2 / 2.0) / math.cos(math.radians(22.0))
    wall = 2.0 * integrate.quad(lambda p: (0.021 - t * R * abs(math.cos(p))) * R, 0.0,
                                math.pi, epsabs=0.0, epsrel=1e-12)[0]
    assert ch.surface_areas_m2(0.0)[0] == pytest.approx(planes + wall, rel=1e-10)


def test_monte_carlo_volume_from_contains(default_chamber):
    rng = np.random.default_rng(1)
    for x_p in (0.0, 0.03):
        ch = default_chamber
        zlo, zhi = ch.crown_z_m(x_p), ch.roof_height_m
        n = 400_000
        pts = np.column_stack([rng.uniform(-R, R, n), rng.uniform(-R, R, n),
                               rng.uniform(zlo, zhi, n)])
        frac = ch.contains(pts, x_p).mean()
        box = (2 * R) ** 2 * (zhi - zlo)
        sigma = box * math.sqrt(frac * (1 - frac) / n)
        assert abs(box * frac - ch.volume_m3(x_p)) < 4 * sigma


def test_from_spec_reads_the_spec_fields():
    ch = Chamber.from_spec(spec_namespace(head="flat", crown="flat", spark_plug_x_mm=10.0,
                                          spark_plug_z_mm=-3.0, spark_plug_body_radius_mm=0.0))
    assert ch.head == "flat" and ch.crown == "flat"
    assert ch.spark_plug_xyz_m == pytest.approx((0.010, 0.0, -0.003))
    assert ch.deck_clearance_m == pytest.approx(VC / (math.pi * R**2), rel=1e-12)


def test_roof_too_high_error_message_and_limit():
    with pytest.raises(ValueError) as err:
        Chamber.from_spec(spec_namespace(roof_height_mm=25.0, spark_plug_z_mm=16.0))
    msg = str(err.value)
    assert "\n" not in msg
    prefix = ("chamber.roof_height_mm: 25: roof and dome volumes exceed the clearance volume at "
              "compression ratio 9.4; allowed < ")
    assert msg.startswith(prefix)
    limit_mm = float(msg[len(prefix):])
    # just below the limit the flat crown sits just below the deck, just above it fails
    below = spec_namespace(roof_height_mm=limit_mm - 0.01, spark_plug_z_mm=16.0)
    assert 0.0 < Chamber.from_spec(below).deck_clearance_m < 2e-5
    with pytest.raises(ValueError, match=r"^chamber\.roof_height_mm: "):
        Chamber.from_spec(spec_namespace(roof_height_mm=limit_mm + 0.01, spark_plug_z_mm=16.0))
    with pytest.raises(ValueError, match=r"^roof_height_m: 0\.025: roof and dome volumes"):
        Chamber.from_dimensions(roof_height_m=0.025, spark_plug_xyz_m=(0.0, 0.0, 0.016))


def test_dome_touching_the_roof_is_rejected():
    with pytest.raises(ValueError) as err:
        Chamber.from_spec(spec_namespace(crown_height_mm=22.0, crown_radius_mm=22.0,
                                         spark_plug_z_mm=17.0))
    msg = str(err.value)
    assert msg.startswith("chamber.crown_height_mm: 22: the dome touches the head at TDC")
    assert "\n" not in msg
    limit_mm = float(msg.rsplit("allowed < ", 1)[1])
    ok = Chamber.from_spec(spec_namespace(crown_height_mm=limit_mm - 0.02, crown_radius_mm=22.0,
                                          spark_plug_z_mm=17.0))
    assert 0.0 < ok.dome_roof_gap_tdc_m < 1e-4


@pytest.mark.parametrize(
    ("overrides", "start"),
    [
        (dict(head="hemi"), "chamber.head: 'hemi': allowed"),
        (dict(crown="bowl"), "chamber.crown: 'bowl': allowed"),
        (dict(spark_plug_z_mm=30.0), "chamber.spark_plug_z_mm: 30: the spark gap lies outside"),
        (dict(spark_plug_x_mm=50.0), "chamber.spark_plug_x_mm: 50: the spark gap lies outside"),
        (dict(roof_angle_intake_deg=95.0), "chamber.roof_angle_intake_deg: 95: allowed"),
        (dict(roof_height_mm="17.7"), "chamber.roof_height_mm: '17.7': allowed a finite"),
        (dict(spark_plug_body_radius_mm=44.0), "chamber.spark_plug_body_radius_mm: 44:"),
        (dict(crown_radius_mm=50.0), "chamber.crown_radius_mm: 50: allowed"),
    ],
)
def test_invalid_chamber_inputs(overrides, start):
    with pytest.raises(ValueError) as err:
        Chamber.from_spec(spec_namespace(**overrides))
    assert str(err.value).startswith(start)
    assert "\n" not in str(err.value)


# ----------------------------------------------------------------------------------------------
# rays and star shape
# ----------------------------------------------------------------------------------------------


def test_star_shaped_without_plug_body(default_chamber):
    """Without the plug body the default chamber is star-shaped from the gap: every ray has one
    inside interval [0, d], and `contains` agrees: inside before d, outside at all samples after.
    """
    ch = dataclasses.replace(default_chamber, spark_plug_body_radius_m=0.0)
    dirs = fibonacci_directions(3000)
    for x_p in (0.0, 0.02, S):
        starts, ends = ch.ray_intervals_m(ch.spark_plug_xyz_m, dirs, x_p)
        assert np.all((ends > starts).sum(axis=1) == 1)
        d = ch.ray_distance_m(ch.spark_plug_xyz_m, dirs, x_p)
        plug = np.asarray(ch.spark_plug_xyz_m)
        inside_f = np.array([0.05, 0.3, 0.6, 0.9, 0.999])
        outside_f = np.array([1.001, 1.05, 1.3, 2.0, 4.0])
        pts_in = plug + (inside_f[:, None, None] * d[None, :, None]) * dirs[None]
        pts_out = plug + (outside_f[:, None, None] * d[None, :, None]) * dirs[None]
        assert ch.contains(pts_in, x_p).all()
        assert not ch.contains(pts_out, x_p).any()


def test_plug_body_shadow_breaks_star_shape_and_intervals_match_contains(default_chamber):
    ch = default_chamber
    dirs = fibonacci_directions(3000)
    starts, ends = ch.ray_intervals_m(ch.spark_plug_xyz_m, dirs, 0.0)
    n_int = (ends > starts).sum(axis=1)
    assert n_int.max() >= 2  # rays re-enter the chamber behind the plug body
    d_first = ch.ray_distance_m(ch.spark_plug_xyz_m, dirs, 0.0)
    assert np.all(d_first > 0.0)
    # membership along every ray: inside iff within one of its intervals
    s = np.linspace(1e-5, 0.03, 300)
    pts = np.asarray(ch.spark_plug_xyz_m) + s[:, None, None] * dirs[None]
    inside = ch.contains(pts, 0.0)
    in_iv = ((s[:, None, None] >= starts[None]) & (s[:, None, None] <= ends[None])).any(axis=2)
    near = (np.abs(s[:, None, None] - starts[None]) < 1e-9) | (
        np.abs(s[:, None, None] - ends[None]) < 1e-9)
    mismatch = (inside != in_iv) & ~near.any(axis=2)
    assert not mismatch.any()


# ----------------------------------------------------------------------------------------------
# flame tables against the analytic flat-disc reference
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("plug", [(0.0, 0.0, -0.005), (0.015, 0.0, -0.005), (0.01, -0.012, -0.003)])
def test_flat_disc_table_matches_analytic(plug):
    ch = flat_disc(plug)
    tab = build_flame_table(ch)
    offset, depth = math.hypot(plug[0], plug[1]), -plug[2]
    for j in (0, 7, 30, tab.x_p_m.size - 1):
        h = ch.deck_clearance_m + tab.x_p_m[j]
        idx = np.arange(1, tab.r_m.size, 3)
        v, a = flat_disc_sphere_intersection(tab.r_m[idx], B, h, offset, depth)
        np.testing.assert_allclose(tab.volume_m3[idx, j], v, rtol=2e-4)
        keep = a > 0.02 * a.max()
        np.testing.assert_allclose(tab.area_m2[idx, j][keep], a[keep], rtol=3e-3)
        assert tab.volume_m3[-1, j] == pytest.approx(ch.volume_m3(tab.x_p_m[j]), rel=2e-4)


def test_table_volume_monotone_and_reaches_chamber_volume(default_table):
    tab = default_table
    assert np.all(np.diff(tab.volume_m3, axis=0) >= 0.0)
    np.testing.assert_allclose(tab.volume_m3[-1], tab.chamber_volume_m3, rtol=2e-4)
    np.testing.assert_allclose(tab.chamber_volume_m3, VC + math.pi * B**2 / 4 * tab.x_p_m,
                               rtol=1e-12)
    assert np.all(tab.area_m2 >= 0.0)
    assert np.all(tab.area_m2[-1] == 0.0)
    assert tab.r_m[0] == 0.0 and tab.x_p_m[-1] == pytest.approx(S)


def test_table_area_is_volume_derivative(default_table):
    """∫ A_f dr over each r cell (A_f/r² linear in the cell) reproduces the ray volume."""
    tab = default_table
    r = tab.r_m
    for j in (0, 10, 40, 80):
        v_int = integrated_area_m3(tab, j)
        sel = r > 0.008  # the cell rule is crude in the cells of the plug-body kinks (1, 4 mm)
        np.testing.assert_allclose(v_int[sel], tab.volume_m3[sel, j], rtol=3e-3)


def test_table_against_monte_carlo_sphere_chamber_volume(default_chamber, default_table):
    ch, tab = default_chamber, default_table
    rng = np.random.default_rng(7)
    plug = np.asarray(ch.spark_plug_xyz_m)
    x_p = tab.x_p_m[4]
    n = 400_000
    for i in (20, 50, 90):
        r = tab.r_m[i]
        lo = np.maximum(plug - r, [-R, -R, ch.crown_z_m(x_p)])
        hi = np.minimum(plug + r, [R, R, ch.roof_height_m])
        pts = rng.uniform(lo, hi, (n, 3))
        hit = ch.contains(pts, x_p) & (np.linalg.norm(pts - plug, axis=1) <= r)
        box = float(np.prod(hi - lo))
        frac = hit.mean()
        sigma = box * math.sqrt(frac * (1 - frac) / n)
        assert abs(box * frac - tab.volume_m3[i, 4]) < 4 * sigma


def test_plug_body_area_and_volume_small_radius(default_table, no_body_table):
    """For 1 mm < r < sqrt(1 + 4²) mm the sphere cap above the plug-body bottom lies inside the
    body: open fraction (1 + a/r)/2 and V = 4/3 π r³ − π (r − a)² (2r + a)/3, a = 1 mm."""
    tab, ref = default_table, no_body_table
    a = PLUG_BODY_GAP_M
    r = tab.r_m
    sel = (r > 1.05e-3) & (r < 4.1e-3)
    assert sel.sum() >= 4
    np.testing.assert_allclose(tab.area_m2[sel, 0], 2 * math.pi * r[sel] ** 2 * (1 + a / r[sel]),
                               rtol=1e-9)
    v_ref = 4 / 3 * math.pi * r[sel] ** 3 - math.pi * (r[sel] - a) ** 2 * (2 * r[sel] + a) / 3
    np.testing.assert_allclose(tab.volume_m3[sel, 0], v_ref, rtol=2e-3)
    small = (r > 0) & (r < a)
    np.testing.assert_allclose(tab.area_m2[small, 0], 4 * math.pi * r[small] ** 2, rtol=1e-12)
    # the body cuts A_f at small radii (Fig. 2-10); the tables' r grids differ slightly, so
    # compare the open solid-angle fractions A_f/(4π r²) interpolated to the same radii
    band = np.linspace(1.2e-3, 4.5e-3, 30)  # beyond ~5.5 mm the roof cuts that cap anyway
    frac_body = np.interp(band, r[1:], tab.area_m2[1:, 0] / r[1:] ** 2)
    frac_free = np.interp(band, ref.r_m[1:], ref.area_m2[1:, 0] / ref.r_m[1:] ** 2)
    assert np.all(frac_body < frac_free - 0.01 * 4 * math.pi)


def test_off_centre_plug_lowers_peak_area_and_slows_burn(default_chamber, default_table):
    central = default_table  # 81 piston positions
    off = build_flame_table(dataclasses.replace(default_chamber,
                                                spark_plug_xyz_m=(0.018, 0.0, 0.008)), n_xp=21)
    for j in (0, 2, 5):
        assert off.x_p_m[j] == pytest.approx(central.x_p_m[4 * j])
        assert off.area_m2[:, j].max() < 0.95 * central.area_m2[:, 4 * j].max()
        v90 = 0.9 * off.chamber_volume_m3[j]
        r90_c, _ = central.radius_area(off.x_p_m[j], v90)
        r90_o, _ = off.radius_area(off.x_p_m[j], v90)
        assert r90_o > 1.05 * r90_c


def test_flame_centre_override_and_outside_rejected(default_chamber):
    tab = build_flame_table(default_chamber, plug_xyz_m=(0.002, 0.001, 0.012), n_xp=5)
    assert tab.plug_xyz_m.tolist() == [0.002, 0.001, 0.012]
    np.testing.assert_allclose(tab.volume_m3[-1], tab.chamber_volume_m3, rtol=5e-4)
    sel = tab.r_m > 0.008  # centre off the plug-body axis: area and volume stay consistent
    for j in (0, 2):
        np.testing.assert_allclose(integrated_area_m3(tab, j)[sel], tab.volume_m3[sel, j],
                                   rtol=2e-3)
    with pytest.raises(ValueError, match=r"^plug_xyz_m: .*outside the chamber"):
        build_flame_table(default_chamber, plug_xyz_m=(0.0, 0.0, 0.03))


# ----------------------------------------------------------------------------------------------
# lookup
# ----------------------------------------------------------------------------------------------


def test_lookup_round_trip_and_limits(default_table):
    tab = default_table
    args = tab.kernel_args
    for j in (0, 3, 40, tab.x_p_m.size - 1):
        x_p = tab.x_p_m[j]
        for i in range(1, tab.r_m.size - 1):
            if tab.area_m2[i, j] <= 0.0:
                continue
            r, a = flame_radius_area(*args, x_p, tab.volume_m3[i, j])
            assert abs(r - tab.r_m[i]) <= 1e-9 * tab.r_max_m
            assert a == pytest.approx(tab.area_m2[i, j], rel=1e-9)
            # mid-cell volume: radius inside the cell, area between the cell's end values
            vm = 0.5 * (tab.volume_m3[i, j] + tab.volume_m3[i + 1, j])
            r, a = flame_radius_area(*args, x_p, vm)
            assert tab.r_m[i] <= r <= tab.r_m[i + 1]
            lo, hi = sorted(tab.area_m2[i:i + 2, j])
            assert 0.98 * lo <= a <= 1.02 * hi
    assert flame_radius_area(*args, 0.01, 0.0) == (0.0, 0.0)
    assert flame_radius_area(*args, 0.01, -1e-6) == (0.0, 0.0)
    full = tab.volume_m3[-1, 0]
    assert flame_radius_area(*args, 0.0, full) == (tab.r_max_m, 0.0)
    assert flame_radius_area(*args, 0.0, 2 * full) == (tab.r_max_m, 0.0)
    # x_p outside the grid is clamped
    assert flame_radius_area(*args, -1.0, 1e-5) == flame_radius_area(*args, 0.0, 1e-5)
    assert flame_radius_area(*args, 9.0, 1e-4) == flame_radius_area(*args, S, 1e-4)


def test_lookup_exact_for_free_kernel(default_table, no_body_table):
    """V_f^{1/3} and A_f/r² interpolation is exact while the sphere is free: in the first cell
    with the plug body, up to the roof-plane distance (4.36 mm) without it."""
    for tab, radii in ((default_table, (0.1e-3, 0.3e-3, 0.5e-3)),
                       (no_body_table, (0.1e-3, 0.6e-3, 1.5e-3, 3.9e-3))):
        for r in radii:
            rf, af = tab.radius_area(0.0, 4 / 3 * math.pi * r**3)
            assert rf == pytest.approx(r, rel=1e-9)
            assert af == pytest.approx(4 * math.pi * r**2, rel=1e-9)


def test_lookup_between_columns_against_analytic():
    ch = flat_disc((0.015, 0.0, -0.005))
    tab = build_flame_table(ch)
    for x_p in (0.5 * tab.dxp_m, 5.5 * tab.dxp_m, 30.5 * tab.dxp_m):
        h = ch.deck_clearance_m + x_p
        for r_true in (0.004, 0.012, 0.03, 0.05):
            v, a = flat_disc_sphere_intersection(r_true, B, h, 0.015, 0.005)
            r, area = tab.radius_area(x_p, v)
            assert r == pytest.approx(r_true, rel=3e-3)
            assert area == pytest.approx(a, rel=2e-2)


def test_radius_area_broadcasts(default_table):
    r, a = default_table.radius_area(np.array([0.0, 0.01]), 1e-5)
    assert r.shape == (2,) and a.shape == (2,)
    assert r[0] == default_table.radius_area(0.0, 1e-5)[0]


def test_save_load_npz(tmp_path, default_table):
    path = tmp_path / "flame.npz"
    default_table.save_npz(path)
    with np.load(path, allow_pickle=False) as z:
        assert set(z.files) >= {"r_m", "x_p_m", "volume_m3", "area_m2", "chamber_volume_m3",
                                "plug_xyz_m"}
    back = FlameTable.load_npz(path)
    for name in ("r_m", "x_p_m", "volume_m3", "area_m2", "chamber_volume_m3", "plug_xyz_m"):
        np.testing.assert_array_equal(getattr(back, name), getattr(default_table, name))
    assert back.n_dir == default_table.n_dir and back.n_phi == default_table.n_phi
    assert back.radius_area(0.01, 3e-5) == default_table.radius_area(0.01, 3e-5)


def test_table_rejects_non_uniform_grid(default_table):
    r = default_table.r_m.copy()
    r[5] += 1e-5
    with pytest.raises(ValueError, match=r"^r_m: not uniform"):
        FlameTable(r_m=r, x_p_m=default_table.x_p_m, volume_m3=default_table.volume_m3,
                   area_m2=default_table.area_m2,
                   chamber_volume_m3=default_table.chamber_volume_m3,
                   plug_xyz_m=default_table.plug_xyz_m)


@pytest.mark.slow
@pytest.mark.timing
def test_default_build_time(default_chamber):
    build_flame_table(default_chamber, n_xp=3)  # numba cache / JIT warm-up
    t0 = time.perf_counter()
    build_flame_table(default_chamber)
    build_flame_table(dataclasses.replace(default_chamber, spark_plug_xyz_m=(0.01, 0.005, 0.01)))
    assert (time.perf_counter() - t0) / 2 < 3.0


def test_squish_chamber_not_star_shaped_still_consistent():
    """Low offset pent roof with squish bands, off-axis plug, dome and plug body: rays re-enter
    the squish gap, and the tables still close on the chamber volume, satisfy A_f = dV_f/dr and
    agree with Monte-Carlo sampling of `contains`."""
    ch = Chamber.from_dimensions(compression_ratio=11.0, roof_height_m=0.012,
                                 roof_angle_intake_deg=25.0, roof_angle_exhaust_deg=18.0,
                                 ridge_offset_m=0.004, crown_height_m=0.003, crown_radius_m=0.025,
                                 spark_plug_xyz_m=(0.006, 0.003, 0.007),
                                 spark_plug_body_radius_m=0.003)
    dirs = fibonacci_directions(4000)
    starts, ends = ch.ray_intervals_m(ch.spark_plug_xyz_m, dirs, 0.0)
    assert ((ends > starts).sum(axis=1) >= 2).mean() > 0.05
    tab = build_flame_table(ch, n_xp=11)
    np.testing.assert_allclose(tab.volume_m3[-1], tab.chamber_volume_m3, rtol=1e-3)
    r = tab.r_m
    v_int = integrated_area_m3(tab, 0)
    sel = r > 0.008
    np.testing.assert_allclose(v_int[sel], tab.volume_m3[sel, 0], rtol=2e-3)
    rng = np.random.default_rng(3)
    plug = np.asarray(ch.spark_plug_xyz_m)
    n = 400_000
    for i in (30, 60):
        lo = np.maximum(plug - r[i], [-R, -R, ch.crown_z_m(0.0)])
        hi = np.minimum(plug + r[i], [R, R, ch.roof_height_m])
        pts = rng.uniform(lo, hi, (n, 3))
        frac = (ch.contains(pts, 0.0) & (np.linalg.norm(pts - plug, axis=1) <= r[i])).mean()
        box = float(np.prod(hi - lo))
        assert abs(box * frac - tab.volume_m3[i, 0]) < 4 * box * math.sqrt(frac * (1 - frac) / n)
