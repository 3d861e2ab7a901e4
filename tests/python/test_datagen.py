"""Training data generators (uwcore.StereoSet, uwcore.render_images, the seed splits)."""

import json

import numpy as np
import pytest

import uwcore

# Small, clean scenes: quick to render, and the pattern makes every patch distinctive.
CLEAN = dict(
    size=(160, 120),
    supersample=1,
    pattern_on=1.0,
    bubble_weights={"none": 1.0},
    clutter=0.0,
    turbidity=(0.5, 0.6),
)


@pytest.fixture(scope="module")
def clean_set() -> uwcore.StereoSet:
    return uwcore.StereoSet("test", [3, 4], config=uwcore.SceneConfig(**CLEAN))


def test_split_ranges_are_disjoint_and_foreign_seeds_are_refused() -> None:
    # Property: the documented ranges; every generator refuses a seed of another split with an
    # error naming the split it belongs to.
    assert uwcore.split_range("train") == (1_000_000, 2_000_000)
    assert uwcore.split_range("validation") == (2_000_000, 3_000_000)
    assert uwcore.split_range("evaluation") == (10_000, 1_000_000)
    assert uwcore.split_range("test") == (0, 100)
    assert uwcore.split_seeds("train", 5, 3) == [1_000_005, 1_000_006, 1_000_007]
    assert uwcore.split_of_seed(10_000) == "evaluation" and uwcore.split_of_seed(3_000_000) is None
    cfg = uwcore.SceneConfig(**CLEAN)
    with pytest.raises(uwcore.InvalidParameterError, match="validation"):
        uwcore.StereoSet("train", [1_000_000, 2_000_001], config=cfg)
    with pytest.raises(uwcore.InvalidParameterError, match="evaluation"):
        uwcore.render_images("train", [10_000], config=cfg)
    with pytest.raises(uwcore.InvalidParameterError, match="evaluation"):
        uwcore.random_scene_spec("validation", 12_345)
    with pytest.raises(uwcore.InvalidParameterError, match="beyond"):
        uwcore.split_seeds("test", 90, 20)
    with pytest.raises(uwcore.InvalidParameterError, match="split"):
        uwcore.split_range("holdout")


def test_random_scene_specs_are_deterministic_and_vary() -> None:
    # Property: a seed gives the same spec; 30 training seeds give several target kinds, depths
    # within 0.35-1.0 m, and both pattern states.
    a = uwcore.random_scene_spec("train", 1_000_123)
    assert a == uwcore.random_scene_spec("train", 1_000_123)
    specs = [
        json.loads(uwcore.random_scene_spec("train", s)) for s in uwcore.split_seeds("train", 0, 30)
    ]
    assert len({json.dumps(s["scene"]) for s in specs}) >= 4
    assert all(0.35 <= s["depth_m"] <= 1.0 for s in specs)
    assert {s["pattern"] for s in specs} >= {"none", "wave"}


def test_stereo_set_shapes_and_determinism(clean_set: uwcore.StereoSet) -> None:
    # Property: pairs have the configured size and dtypes; the same seed renders the same pair in
    # another set; triplet batches have (B, 1, P, P) patches and are equal for equal seeds and
    # different for other seeds.
    assert len(clean_set) == 2 and clean_set.seeds == [3, 4] and clean_set.split == "test"
    p = clean_set.pair(0)
    assert p.left.shape == (120, 160, 3) and p.left.dtype == np.uint8
    assert p.left_grey.shape == (120, 160) and p.left_grey.dtype == np.float32
    assert abs(float(p.left_grey.mean())) < 1e-3 and abs(float(p.left_grey.std()) - 1.0) < 1e-3
    assert p.disparity.dtype == np.float32 and np.isfinite(p.disparity).mean() > 0.2
    assert p.mask.dtype == np.bool_ and p.nonocc.dtype == np.bool_
    assert not (p.nonocc & ~np.isfinite(p.disparity)).any()
    again = uwcore.StereoSet("test", [3], config=uwcore.SceneConfig(**CLEAN)).pair(0)
    for k in ("left", "right", "disparity", "vertical_offset", "mask", "nonocc"):
        assert np.array_equal(getattr(p, k), getattr(again, k)), k
    a = clean_set.sample_triplets(64, seed=11, patch_size=9)
    b = clean_set.sample_triplets(64, seed=11, patch_size=9)
    c = clean_set.sample_triplets(64, seed=12, patch_size=9)
    assert a.left.shape == (64, 1, 9, 9) and a.left.dtype == np.float32 and len(a) == 64
    assert a.positive.shape == a.negative.shape == (64, 1, 9, 9)
    for k in ("left", "positive", "negative", "disparity", "x", "y", "scene", "neg_offset"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    assert not np.array_equal(a.left, c.left)
    assert set(np.unique(a.scene)) <= {0, 1}
    big = clean_set.sample_triplets(16, seed=1, patch_size=18)
    assert big.left.shape == (16, 1, 18, 18)


def test_positives_are_at_the_true_disparity(clean_set: uwcore.StereoSet) -> None:
    # Property (sub-pixel positions, no positive jitter): each positive patch equals the
    # bilinear sample of the right image at (x - d, y + v) (1e-4), and on these clean, patterned
    # renders the true match beats the negative (sum of squared differences) clearly more often
    # than positions 3 px off it (see below); negatives are 1.5-6 px from the match.
    t = clean_set.sample_triplets(400, seed=5, patch_size=11, pos_max=0.0, subpixel=True)
    off = np.abs(t.neg_offset)
    assert off.min() >= 1.5 - 1e-4 and off.max() <= 6.0 + 1e-4
    assert np.allclose(t.pos_offset, 0.0, atol=1e-5)
    pairs = [clean_set.pair(i) for i in range(len(clean_set))]
    for i in range(0, 400, 37):
        pr = pairs[int(t.scene[i])]
        x, y = int(t.x[i]), int(t.y[i])
        assert t.disparity[i] == pr.disparity[y, x]
        xr, yr = x - float(pr.disparity[y, x]), y + float(pr.vertical_offset[y, x])
        img = pr.right_grey
        uu, vv = np.meshgrid(np.arange(-5, 6) + xr, np.arange(-5, 6) + yr)
        x0, y0 = np.floor(uu).astype(int), np.floor(vv).astype(int)
        fx, fy = uu - x0, vv - y0
        want = (img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx) * (1 - fy) + (
            img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx
        ) * fy
        assert np.allclose(t.positive[i, 0], want, atol=1e-4), i
        assert np.allclose(t.left[i, 0], pr.left_grey[y - 5 : y + 6, x - 5 : x + 6])
    ssd_neg = ((t.left - t.negative) ** 2).sum(axis=(1, 2, 3))

    def wins(shift: float) -> float:
        # Share of triplets where the right patch at the true disparity + shift beats the negative.
        won = []
        for i in range(len(t)):
            pr = pairs[int(t.scene[i])]
            x, y = int(t.x[i]), int(t.y[i])
            xr, yr = x - float(pr.disparity[y, x]) - shift, y + float(pr.vertical_offset[y, x])
            uu, vv = np.meshgrid(np.arange(-5, 6) + xr, np.arange(-5, 6) + yr)
            x0 = np.clip(np.floor(uu).astype(int), 0, pr.right_grey.shape[1] - 2)
            y0 = np.clip(np.floor(vv).astype(int), 0, pr.right_grey.shape[0] - 2)
            fx, fy = uu - x0, vv - y0
            img = pr.right_grey
            p = (img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx) * (1 - fy) + (
                img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx
            ) * fy
            won.append(((t.left[i, 0] - p) ** 2).sum() < ssd_neg[i])
        return float(np.mean(won))

    # At 160x120 with one sample per pixel the renders' blur and forward scatter leave soft
    # texture, so SSD on 11x11 patches separates a match from negatives 1.5-6 px away in only
    # about 2/3 of the triplets (measured 0.69 at the truth, 0.585 / 0.5625 at +3 / -3 px): the
    # truth must win clearly more often than positions 3 px off it (a ground truth off by a few
    # pixels would not).
    at_truth = float(((t.left - t.positive) ** 2).sum(axis=(1, 2, 3)).__lt__(ssd_neg).mean())
    assert at_truth == wins(0.0) and at_truth >= 0.65, at_truth
    assert at_truth > max(wins(3.0), wins(-3.0)) + 0.08, (at_truth, wins(3.0), wins(-3.0))
    # Rounded positions (the default): positives within pos_max + 0.5 px of the true match.
    r = clean_set.sample_triplets(200, seed=6)
    assert np.abs(r.pos_offset).max() <= 1.0 + 1e-4


def test_augmentation_and_bad_options() -> None:
    # Property: MC-CNN augmentation keeps shapes and changes the patches; bad options name the
    # option.
    s = uwcore.StereoSet("test", [5], config=uwcore.SceneConfig(**CLEAN))
    plain = s.sample_triplets(32, seed=2, patch_size=9)
    aug = s.sample_triplets(32, seed=2, patch_size=9, augment="mc-cnn")
    assert aug.left.shape == plain.left.shape and not np.array_equal(aug.left, plain.left)
    custom = s.sample_triplets(
        8, seed=2, patch_size=9, augment=uwcore.Augment(rotate_deg=10.0, contrast=1.2)
    )
    assert np.isfinite(custom.left).all()
    with pytest.raises(uwcore.InvalidParameterError, match="neg_low"):
        s.sample_triplets(8, seed=0, neg_low=5.0, neg_high=2.0)
    with pytest.raises(uwcore.InvalidParameterError, match="patch_size"):
        s.sample_triplets(8, seed=0, patch_size=0)
    with pytest.raises(uwcore.InvalidParameterError, match="contrast"):
        uwcore.Augment(contrast=0.5)
    with pytest.raises(uwcore.InvalidParameterError, match="kind_weights"):
        uwcore.SceneConfig(kind_weights={"dragon": 1.0})


def test_render_images_for_segmentation_and_restoration() -> None:
    # Property: batches have (B, H, W, 3) images and (B, H, W) masks; segmentation scenes have
    # target and background pixels; without pattern and bubbles the image equals its clean
    # texture byte for byte; with much-far bubbles the coverage is > 0.5 on some pixels, and the
    # no-bubble image differs from the image there at least twice as much as elsewhere (elsewhere
    # it differs too, by design: the bubbles' projector and lamp shadows fall on the target and
    # blur and forward scatter spread their light; measured 8.2 vs 3.7 grey levels).
    seg = uwcore.render_images(
        "test",
        [7, 8],
        config=uwcore.SceneConfig(
            size=(96, 80), supersample=1, kind_weights={"fish": 1.0}, clutter=1.0
        ),
    )
    assert (
        seg.images.shape == (2, 80, 96, 3)
        and seg.masks.shape == (2, 80, 96)
        and seg.masks.dtype == np.bool_
    )
    assert all(0.02 < m.mean() < 0.9 for m in seg.masks), [m.mean() for m in seg.masks]
    plain = uwcore.render_images(
        "test",
        [9],
        config=uwcore.SceneConfig(
            size=(96, 80), supersample=1, pattern_on=0.0, bubble_weights={"none": 1.0}
        ),
        frame="raw",
    )
    assert plain.frame == "raw" and np.array_equal(plain.images, plain.clean)
    bub = uwcore.render_images(
        "test",
        [10],
        config=uwcore.SceneConfig(
            size=(128, 96),
            supersample=1,
            pattern_on=1.0,
            bubble_weights={"much-far": 1.0},
            kind_weights={"board": 1.0},
        ),
        without_bubbles=True,
    )
    assert bub.no_bubbles is not None and bub.no_bubbles.shape == bub.images.shape
    a = bub.bubble_alpha[0]
    assert a.dtype == np.float32 and a.max() > 0.5 and a.min() >= 0.0
    diff = np.abs(bub.images[0].astype(int) - bub.no_bubbles[0].astype(int)).max(axis=2)
    assert diff[a > 0.5].mean() > 2 * max(1.0, diff[a == 0].mean()), (
        diff[a > 0.5].mean(),
        diff[a == 0].mean(),
    )
