"""The measured opening: the closing line through a grasp is followed in the relief to where the pads meet the
object, the grasp moves to the chord's midpoint, and the network's width is kept where no object is under it."""
import math

import numpy as np
import pytest

from service.chord import MIN_CHORD_RELIEF_M, measure_chord
from service.gripper import DEFAULT as PANDA
from service.postprocess import PostprocessConfig, decode_grasps

SIZE = 304
POST = PostprocessConfig(width_max_m=0.10, measure_width=True)
PX_PER_M = SIZE / 0.25
GAP_PX = PANDA.pad_gap_m * PX_PER_M


def box_relief(centre: tuple[float, float], across_px: float, along_px: float, angle: float,
               height_m: float = 0.03) -> np.ndarray:
    """Heights above the table of a box whose short side (across_px) lies along the image direction `angle`; each
    pixel is the mean of 4 x 4 rays, as the resampled relief mixes heights at an edge."""
    ax, ay = math.cos(angle), -math.sin(angle)

    def inside(xx: np.ndarray, yy: np.ndarray) -> np.ndarray:
        dx, dy = xx - centre[0], yy - centre[1]
        across, along = dx * ax + dy * ay, -dx * ay + dy * ax
        return (np.abs(across) <= across_px / 2) & (np.abs(along) <= along_px / 2)

    return ray_relief(inside, height_m)


def ray_relief(inside, height_m: float) -> np.ndarray:
    """Heights of a flat-topped object: each pixel the mean of 4 x 4 rays, each `height_m` where
    `inside(x, y)` (pixel coordinates of the rays) holds and 0 elsewhere."""
    sub = (np.arange(SIZE * 4) + 0.5) / 4 - 0.5
    yy, xx = np.meshgrid(sub, sub, indexing="ij")
    return (inside(xx, yy).reshape(SIZE, 4, SIZE, 4).mean(axis=(1, 3)) * height_m).astype(np.float32)


def peak_maps(row: int, col: int, angle: float, width_m: float):
    q = np.zeros((SIZE, SIZE), np.float32)
    q[row, col] = 1.0
    return (q, np.full_like(q, math.cos(2 * angle)), np.full_like(q, math.sin(2 * angle)),
            np.full_like(q, width_m / POST.width_max_m))


@pytest.mark.parametrize("angle", [0.0, 0.4, -1.2, math.pi / 2 - 0.01])
@pytest.mark.parametrize("across_px", [20.0, 41.5, 70.0])
def test_the_chord_of_a_box_is_its_width_across_the_closing_axis(angle, across_px):
    height = box_relief((150.0, 160.0), across_px, 120.0, angle)
    chord = measure_chord(height, 160, 150, angle, 122.0, PANDA.jaw_reach_m, GAP_PX)
    assert chord is not None
    assert chord.length_px == pytest.approx(across_px, abs=1.0)
    assert abs(chord.midpoint_px) <= 0.5


def test_a_centre_beside_the_chord_midpoint_moves_onto_it():
    angle, across = 0.3, 50.0
    height = box_relief((150.0, 150.0), across, 120.0, angle)
    off = 12.0  # the network's peak 12 px along the closing axis from the box's mid-line
    col, row = round(150 + off * math.cos(angle)), round(150 - off * math.sin(angle))
    (g,) = decode_grasps(*peak_maps(row, col, angle, 0.05), POST, px_per_m=PX_PER_M, height_m=height)
    assert (g.u, g.v) == pytest.approx((150.0, 150.0), abs=1.0)
    assert g.width_px == pytest.approx(across, abs=1.0)
    assert g.width_m is None  # a length in the image now, turned into metres at the grasp's depth


def test_pads_that_reach_only_part_way_down_meet_the_top_not_a_wider_base():
    angle = 0.0
    base = box_relief((150.0, 150.0), 90.0, 120.0, angle, height_m=0.02)
    top = box_relief((150.0, 150.0), 30.0, 120.0, angle, height_m=0.08)
    chord = measure_chord(np.maximum(base, top), 150, 150, angle, 122.0, jaw_reach_m=0.025, pad_gap_px=GAP_PX)
    assert chord.length_px == pytest.approx(30.0, abs=1.0)  # pads at 5.5 cm: the 2 cm base lies below them
    chord = measure_chord(np.maximum(base, top), 150, 150, angle, 122.0, jaw_reach_m=0.07, pad_gap_px=GAP_PX)
    assert chord.length_px == pytest.approx(90.0, abs=1.0)  # pads down to 1 cm: they close on the base


def test_a_single_noisy_reading_does_not_end_the_chord():
    height = box_relief((150.0, 150.0), 60.0, 120.0, 0.0)
    height[150, 140] = 0.0  # one dropped pixel on the closing line
    assert measure_chord(height, 150, 150, 0.0, 122.0, 0.025, GAP_PX).length_px == pytest.approx(60.0, abs=1.0)


def test_a_groove_narrower_than_a_pad_is_bridged_and_a_wide_gap_ends_the_chord():
    left = box_relief((130.0, 150.0), 30.0, 100.0, 0.0)
    for gap_px, expected in ((4.0, 64.0), (20.0, 30.0)):
        right = box_relief((130.0 + 30.0 + gap_px, 150.0), 30.0, 100.0, 0.0)
        chord = measure_chord(np.maximum(left, right), 150, 130, 0.0, 122.0, 0.025, GAP_PX)
        assert chord.length_px == pytest.approx(expected, abs=1.0), gap_px


def test_an_object_wider_than_the_search_reads_at_least_that_wide():
    height = box_relief((150.0, 150.0), 280.0, 280.0, 0.0)
    chord = measure_chord(height, 150, 150, 0.0, 122.0, 0.025, GAP_PX)
    assert chord.length_px >= 2 * 122.0 - 1  # so validity refuses it as too wide


def test_a_centre_on_the_table_keeps_the_network_width():
    height = box_relief((60.0, 60.0), 30.0, 60.0, 0.0)
    height += np.float32(MIN_CHORD_RELIEF_M / 4)  # table noise below the object threshold
    (g,) = decode_grasps(*peak_maps(200, 200, 0.0, 0.05), POST, px_per_m=PX_PER_M, height_m=height)
    assert g.width_m == pytest.approx(0.05, abs=1e-4)
    assert (g.u, g.v) == (200.0, 200.0)


def test_measuring_needs_the_relief():
    with pytest.raises(ValueError, match="relief"):
        decode_grasps(*peak_maps(150, 150, 0.0, 0.05), POST, px_per_m=PX_PER_M)


@pytest.mark.parametrize("groove_px", [6.0, 10.0])
@pytest.mark.parametrize("rim_px", [1.0, 1.5, 3.0])
def test_a_rim_beyond_a_bridged_groove_ends_the_chord_at_the_rim(groove_px, rim_px):
    """A rim narrower than the wall look-back: the look-back lands in the groove, below the pads, and the chord
    ends where the rim does (the wall's interpolation there once divided by ~0 and threw the grasp millions of
    pixels away)."""
    left = box_relief((130.0, 150.0), 30.0, 100.0, 0.0)
    rim = box_relief((145.0 + groove_px + rim_px / 2, 150.0), rim_px, 100.0, 0.0)
    chord = measure_chord(np.maximum(left, rim), 150, 130, 0.0, 122.0, 0.025, GAP_PX)
    assert chord.length_px == pytest.approx(30.0 + groove_px + rim_px, abs=1.0)


def test_a_closing_line_slanted_to_a_box_face_is_oblique_and_a_square_one_or_a_round_side_is_not():
    height = box_relief((150.0, 150.0), 100.0, 100.0, 0.0)  # its corners 30 px and more from the line
    square = measure_chord(height, 150, 150, 0.0, 122.0, PANDA.jaw_reach_m, GAP_PX)
    slanted = measure_chord(height, 171, 171, math.pi / 4, 122.0, PANDA.jaw_reach_m, GAP_PX)  # 45 deg to both faces
    assert square.contact_slope < 0.1
    assert slanted.contact_slope == pytest.approx(1.0, abs=0.15) and slanted.contact_slope > PANDA.friction
    yy, xx = np.mgrid[0:SIZE, 0:SIZE]
    disc = ((xx - 150.0) ** 2 + (yy - 150.0) ** 2 <= 20.0**2).astype(np.float32) * 0.05  # a standing cylinder
    assert measure_chord(disc, 150, 150, 0.7, 122.0, PANDA.jaw_reach_m, GAP_PX).contact_slope < 0.1


@pytest.mark.parametrize("corner_px", [2, 3, 4, 5, 8])
def test_a_closing_line_across_a_plate_s_corner_is_oblique(corner_px):
    """A thin plate's corner between the pads: the line crosses both edges at 45 degrees, and each pad meets an edge
    at its own end, outside the friction cone. Nearer the corner than a pad's half-width, the lines on the corner's
    side run off the plate; they once silenced the slope, and such grasps slipped off flanged plates in clutter."""
    plate = box_relief((150.0, 150.0), 100.0, 100.0, 0.0, height_m=0.008)  # its corner at (100, 100)
    chord = measure_chord(plate, 100 + corner_px, 100 + corner_px, math.pi / 4, 122.0, PANDA.jaw_reach_m, GAP_PX)
    assert chord.length_px == pytest.approx(2 * math.sqrt(2) * corner_px, abs=1.5)
    assert chord.contact_slope == pytest.approx(1.0, abs=0.2) and chord.contact_slope > PANDA.friction


def test_pads_overhanging_a_box_s_end_or_a_round_rim_meet_them_within_the_friction_cone():
    """The other sides a pad overhangs: a box's square face near its end (the face is flat under the pad) and a wide
    round side near its rim, where the pad's end meets the curve at about 33 degrees (tan 0.66)."""
    bar = box_relief((150.0, 150.0), 30.0, 60.0, 0.0)  # across the closing line 30 px, 60 px along rows
    assert measure_chord(bar, 177, 150, 0.0, 122.0, PANDA.jaw_reach_m, GAP_PX).contact_slope < 0.1
    yy, xx = np.mgrid[0:SIZE, 0:SIZE]
    drum = ((xx - 150.0) ** 2 + (yy - 150.0) ** 2 <= 40.0**2).astype(np.float32) * 0.05
    chord = measure_chord(drum, 116, 150, 0.0, 122.0, PANDA.jaw_reach_m, GAP_PX)  # 6 px inside the rim
    assert chord.length_px == pytest.approx(2 * math.sqrt(40.0**2 - 34.0**2), abs=1.5)
    assert 0.45 < chord.contact_slope < PANDA.friction


def frayed_box(seed: int, fray_px: float) -> np.ndarray:
    """A 100 px box 3 cm high whose right and bottom faces the sensor frays: each face's edge moves by up to
    `fray_px` every 2 px along it."""
    rng = np.random.default_rng(seed)
    right, bottom = (200 + np.repeat(rng.uniform(-fray_px, fray_px, SIZE // 2 + 1), 2)[:SIZE] for _ in range(2))

    def inside(xx: np.ndarray, yy: np.ndarray) -> np.ndarray:
        row, col = np.clip(np.rint(yy).astype(int), 0, SIZE - 1), np.clip(np.rint(xx).astype(int), 0, SIZE - 1)
        return (xx >= 100) & (yy >= 100) & (xx <= right[row]) & (yy <= bottom[col])

    return ray_relief(inside, 0.03)


@pytest.mark.parametrize("seed", range(20))
def test_a_slanted_face_whose_edge_the_sensor_frays_by_a_pixel_is_still_oblique(seed):
    """The closing line at 45 degrees to both faces, as across a lying mug's end in clutter, where such grasps
    slipped: with the edges frayed, three neighbouring ends no longer lie on one line, and they once read as two
    parts and slope 0 (3 of these 20); more ends on one fitted line still read the face."""
    chord = measure_chord(frayed_box(seed, 1.0), 171, 171, math.pi / 4, 122.0, PANDA.jaw_reach_m, GAP_PX)
    assert chord.contact_slope > PANDA.friction


def test_the_ends_read_across_a_lying_mug_s_corner_lie_on_one_slanted_face():
    """The ends under one pad of a grasp that slipped off a lying mug's corner in an adversarial_dev pile (lines
    4 px apart, from the first touch inwards): their first three are 2.9 px off one line."""
    from service.chord import _face_slope

    assert 0.85 < _face_slope(np.array([20.5, 15.8, 14.0, 9.3, 6.1, 1.6])) < 1.0
    assert _face_slope(np.array([30.0, 30.0, 22.0, 22.0, 14.0])) == 0.0  # two parts, then a third: no one face
