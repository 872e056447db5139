"""Decoding maps into grasps: peaks of smoothed Q, NMS, angle and width decoding."""

import math

import numpy as np
import pytest

from service.postprocess import PostprocessConfig, decode_grasps, wrap_angle

CFG = PostprocessConfig()


def maps(peaks: list[tuple[int, int, float]], angle: float = 0.3, width_px: float = 60.0):
    q = np.zeros((304, 304), np.float32)
    yy, xx = np.mgrid[:304, :304]
    for r, c, amp in peaks:
        q = np.maximum(q, amp * np.exp(-((yy - r) ** 2 + (xx - c) ** 2) / (2 * 4.0**2)).astype(np.float32))
    cos2 = np.full_like(q, math.cos(2 * angle))
    sin2 = np.full_like(q, math.sin(2 * angle))
    width = np.full_like(q, width_px / 150.0)
    return q, cos2, sin2, width


def test_best_grasp_is_the_highest_peak():
    (g,) = decode_grasps(*maps([(100, 150, 0.9), (200, 50, 0.7)]), CFG)
    assert (g.u, g.v) == (150, 100)
    assert g.angle == pytest.approx(0.3, abs=1e-4)
    assert g.width_px == pytest.approx(60.0, rel=1e-3)
    assert 0.5 < g.quality <= 1.0


def test_top_k_is_ranked_and_suppresses_neighbours():
    grasps = decode_grasps(*maps([(100, 150, 0.9), (104, 152, 0.85), (200, 50, 0.7)]), CFG, top_k=3)
    qualities = [g.quality for g in grasps]
    assert qualities == sorted(qualities, reverse=True)
    centres = [(g.v, g.u) for g in grasps]
    for i, a in enumerate(centres):
        for b in centres[i + 1 :]:
            assert math.dist(a, b) > CFG.nms_radius_px


def test_min_quality_drops_weak_grasps():
    assert decode_grasps(*maps([(100, 150, 0.2)]), CFG, top_k=1, min_quality=0.5) == []
    assert len(decode_grasps(*maps([(100, 150, 0.2), (50, 50, 0.9)]), CFG, top_k=5, min_quality=0.5)) == 1


def test_flat_map_gives_no_peaks_beyond_the_best():
    q = np.zeros((304, 304), np.float32)
    assert decode_grasps(q, q, q, q, CFG, top_k=5) == []


@pytest.mark.parametrize("angle", [-1.5, -0.7, 0.0, 0.4, 1.2, 1.5])
def test_angle_decodes_from_double_angle_encoding(angle):
    (g,) = decode_grasps(*maps([(152, 152, 1.0)], angle=angle), CFG)
    assert g.angle == pytest.approx(angle, abs=1e-4)


def test_wrap_angle_is_half_open_interval():
    assert wrap_angle(math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(-math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(math.pi + 0.1) == pytest.approx(0.1)
    arr = wrap_angle(np.array([math.pi / 2, 3.0, -3.0]))
    assert (arr >= -math.pi / 2).all() and (arr < math.pi / 2).all()


@pytest.mark.parametrize("cfg", [CFG, PostprocessConfig(select_sigma=8.0)], ids=["paper", "select_sigma"])
def test_values_at_peaks_equal_the_smoothed_maps_up_to_the_border(cfg):
    rng = np.random.default_rng(1)
    q, cos2, sin2, width = (rng.random((64, 64)).astype(np.float32) for _ in range(4))
    q[0, 1] = q[62, 63] = 5.0  # peaks on the border, where the smoothing reflects the map
    from service.postprocess import smooth_maps

    q_s, angle, width_px = smooth_maps(q, cos2, sin2, width, cfg)
    grasps = decode_grasps(q, cos2, sin2, width, cfg, top_k=8)
    assert any(min(g.v, g.u) < 2 or max(g.v, g.u) > 61 for g in grasps)
    for g in grasps:
        r, c = int(g.v), int(g.u)
        assert g.angle == pytest.approx(float(angle[r, c]), abs=1e-4)
        assert g.width_px == pytest.approx(float(width_px[r, c]), rel=1e-4)
        assert g.quality == pytest.approx(min(float(q_s[r, c]), 1.0), abs=1e-5)


def test_a_wide_selection_smoothing_prefers_a_broad_region_of_good_grasps_to_a_lone_spike():
    q = np.zeros((304, 304), np.float32)
    q[60:120, 180:240] = 0.8  # a 60 px region where every grasp holds
    q[196:205, 96:105] = 1.0  # a spot of 9 px that the network scored higher
    cos2, sin2, width = np.ones_like(q), np.zeros_like(q), np.full_like(q, 0.4)
    (spike,) = decode_grasps(q, cos2, sin2, width, CFG)
    assert (spike.u, spike.v) == (100.0, 200.0)
    (g,) = decode_grasps(q, cos2, sin2, width, PostprocessConfig(select_sigma=8.0))
    assert 180 <= g.u < 240 and 60 <= g.v < 120
    assert g.quality == pytest.approx(0.8, abs=0.01)  # quality is still Q at the paper's smoothing


def test_a_quality_floor_with_selection_smoothing_skips_peaks_below_it():
    q = np.zeros((304, 304), np.float32)
    q[60:120, 180:240] = 0.3  # broad but poor
    q[200:206, 100:106] = 0.9  # small but good
    args = (q, np.ones_like(q), np.zeros_like(q), np.full_like(q, 0.4))
    grasps = decode_grasps(*args, PostprocessConfig(select_sigma=8.0), top_k=1, min_quality=0.5)
    assert len(grasps) == 1 and (grasps[0].u, grasps[0].v) == pytest.approx((102.5, 202.5), abs=1.5)


KNOTS = ((0.2, 0.5), (0.6, 0.95))


@pytest.mark.parametrize("select_sigma", [None, 8.0])
def test_calibration_changes_the_reported_quality_not_the_grasp(select_sigma):
    args = maps([(100, 150, 0.4), (200, 50, 0.3)])
    plain = decode_grasps(*args, PostprocessConfig(select_sigma=select_sigma), top_k=2)
    calibrated = decode_grasps(*args, PostprocessConfig(select_sigma=select_sigma, quality_knots=KNOTS), top_k=2)
    assert [(g.u, g.v, g.angle) for g in plain] == [(g.u, g.v, g.angle) for g in calibrated]
    for p, c in zip(plain, calibrated, strict=True):
        assert c.quality == pytest.approx(float(np.interp(p.quality, (0.2, 0.6), (0.5, 0.95))), abs=1e-6)
        assert c.quality > p.quality


def test_the_quality_floor_applies_to_the_calibrated_quality():
    args = maps([(100, 150, 0.4)])
    cfg = PostprocessConfig(select_sigma=8.0, quality_knots=KNOTS)
    assert decode_grasps(*args, PostprocessConfig(select_sigma=8.0), min_quality=0.6) == []
    (g,) = decode_grasps(*args, cfg, min_quality=0.6)  # raw ~0.4 reads ~0.72 once calibrated
    assert g.quality >= 0.6


def test_calibration_survives_the_manifest_round_trip():
    cfg = PostprocessConfig(select_sigma=8.0, quality_knots=KNOTS)
    assert PostprocessConfig.from_dict(cfg.to_dict()) == cfg
    assert cfg.to_dict()["quality_knots"] == [[0.2, 0.5], [0.6, 0.95]]
    assert cfg.quality(0.0) == 0.5 and cfg.quality(1.0) == 0.95  # held at the ends
    assert PostprocessConfig().quality(1.3) == 1.0  # uncalibrated: Q clipped to [0, 1]
