"""The profile extractor on synthetic piles with known flank angles."""

import json
import math

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from strawcal_cli.main import main

from strawcal.errors import InputError, MeasurementError
from strawcal.profile import extract_profile, isodata_threshold


def synthetic_pile(left_deg, right_deg, *, h=600, w=1600, height=380, polarity="dark", noise=6.0,
                   gradient=40.0, texture=True, rounded=True, seed=0):
    """A heap with exact flank angles, rendered at 4x and area-averaged (anti-aliased)."""
    rng = np.random.default_rng(seed)
    s = 4
    base, apex_x = (h - 60) * s, (w / 2) * s
    top = base - height * s
    xl = apex_x - height * s / math.tan(math.radians(left_deg))
    xr = apex_x + height * s / math.tan(math.radians(right_deg))
    big = np.zeros((h * s, w * s), np.uint8)
    poly = np.array([[xl, base], [apex_x, top], [xr, base]], np.int32)
    cv2.fillPoly(big, [poly], 255)
    if rounded:  # knock the apex off with a round cap inside the top 15 %
        cap = int(0.15 * height * s)
        big[: top + cap] = 0
        cv2.circle(big, (int(apex_x), top + cap + int(0.3 * cap)), int(0.9 * cap), 255, -1)
        big[base:] = 0
    mask = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA).astype(float) / 255
    bg, fg = (200.0, 60.0) if polarity == "dark" else (50.0, 190.0)
    img = bg + (fg - bg) * mask
    if texture:
        tex = cv2.GaussianBlur(rng.normal(0, 12, (h, w)), (0, 0), 3)
        img += tex * mask
    img += np.linspace(-gradient / 2, gradient / 2, w)[None, :]  # uneven lighting
    img += rng.normal(0, noise, (h, w))
    img[h - 60:] = 120  # the base plate
    return np.clip(img, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("left,right,polarity,seed", [
    (42.3, 42.3, "dark", 0), (35.0, 48.0, "dark", 1), (30.0, 30.0, "light", 2),
    (55.0, 38.0, "light", 3), (28.0, 40.0, "dark", 4),
])
def test_flank_angles_within_half_a_degree(left, right, polarity, seed):
    img = synthetic_pile(left, right, polarity=polarity, seed=seed)
    res = extract_profile(img, base_row=img.shape[0] - 61)
    assert res.polarity == polarity
    assert res.left_deg == pytest.approx(left, abs=0.5)
    assert res.right_deg == pytest.approx(right, abs=0.5)
    assert res.left.r2 > 0.99 and res.right.r2 > 0.99


def test_otsu_and_detected_base_work_too():
    img = synthetic_pile(40, 44, seed=5)
    res = extract_profile(img, method="otsu", roi=(0, 0, img.shape[1], img.shape[0] - 60))
    assert res.left_deg == pytest.approx(40, abs=0.5) and res.right_deg == pytest.approx(44, abs=0.5)


def test_isodata_splits_two_levels():
    img = np.concatenate([np.full(500, 40), np.full(500, 200)]).astype(np.uint8)
    assert 100 < isodata_threshold(img) < 140


def test_bad_images(tmp_path):
    with pytest.raises(MeasurementError, match="uniform"):
        extract_profile(np.full((200, 200), 128, np.uint8))
    cut = synthetic_pile(42, 42, w=900, height=380)[:, 200:700]
    with pytest.raises(MeasurementError, match="cut by the left or right image border"):
        extract_profile(cut, base_row=cut.shape[0] - 61)
    with pytest.raises(InputError, match="does not lie inside"):
        extract_profile(synthetic_pile(42, 42), roi=(0, 0, 5000, 10))


def test_measure_cli_json_overlay_and_errors(tmp_path):
    img = synthetic_pile(38, 46, seed=7)
    path = tmp_path / "pile.png"
    cv2.imwrite(str(path), img)
    over = tmp_path / "overlay.png"
    r = CliRunner().invoke(main, ["measure", str(path), "--json", "--overlay", str(over),
                                  "--roi", f"0,0,{img.shape[1]},{img.shape[0] - 60}", "--reference-mm", "320"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["left_deg"] == pytest.approx(38, abs=0.5) and d["right_deg"] == pytest.approx(46, abs=0.5)
    assert d["angle_deg"] == pytest.approx(42, abs=0.5)
    assert d["mm_per_px"] == pytest.approx(0.2)
    assert over.stat().st_size > 1000
    junk = tmp_path / "junk.jpg"
    junk.write_text("not an image")
    r = CliRunner().invoke(main, ["measure", str(junk)])
    assert r.exit_code == 2 and "is not a readable image" in r.output
    flat = tmp_path / "flat.png"
    cv2.imwrite(str(flat), np.full((100, 100), 90, np.uint8))
    r = CliRunner().invoke(main, ["measure", str(flat)])
    assert r.exit_code == 4 and "uniform" in r.output
