"""The stereo-cue segmentation training (issue 21): 6-channel input (rectified left + right
views), the boundary-weighted loss, the boundary F-score, the refusal of augmentations that break
the epipolar geometry, export of a 6-channel ONNX and bit-identical resume. Skipped without torch."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest

torch = pytest.importorskip(
    "torch", reason="training needs torch (pip install -r python/requirements-train.txt)"
)
pytest.importorskip("onnx", reason="ONNX export needs onnx (python/requirements-train.txt)")
ort = pytest.importorskip("onnxruntime", reason="the parity check needs onnxruntime")

from uwcore.imagenets import make_unet  # noqa: E402
from uwcore.train import segment  # noqa: E402
from uwcore.train.cli import main  # noqa: E402

TINY = [
    "--size",
    "128",
    "96",
    "--train-scenes",
    "3",
    "--val-scenes",
    "2",
    "--threads",
    "1",
    "--log-every",
    "2",
    "--levels",
    "3",
    "--base",
    "4",
    "--cap",
    "8",
    "--crop",
    "64",
    "64",
    "--batch-size",
    "2",
    "--eval-every",
    "4",
    "--stereo",
    "--no-flip",
    "--rotate-deg",
    "0",
    "--boundary-weight",
    "4",
    "--bubble-weights",
    "1",
    "1",
    "1",
    "2",
    "2",
]


def test_boundary_f_and_band_on_known_masks() -> None:
    # Property: a 20 px square against itself scores 1; moved 1 px it scores 1 with a 2 px
    # tolerance; moved 4 px it scores 0.5 within 0.05 (the two edges along the shift match,
    # the two across it do not); an empty prediction of a non-empty mask scores 0, two empty
    # masks 1; the band of radius 3 is 6 px wide across a straight edge (3 px on each side).
    t = np.zeros((40, 40), bool)
    t[10:30, 10:30] = True
    assert segment.boundary_f(t, t) == 1.0
    assert segment.boundary_f(np.roll(t, 1, 1), t, 2) == 1.0
    f4 = segment.boundary_f(np.roll(t, 4, 1), t, 2)
    assert abs(f4 - 0.5) <= 0.05, f4
    assert segment.boundary_f(np.zeros_like(t), t) == 0.0
    assert segment.boundary_f(np.zeros_like(t), np.zeros_like(t)) == 1.0
    y = torch.zeros(1, 1, 20, 20)
    y[..., 10:] = 1.0
    band = segment.boundary_band(y, 3)[0, 0]
    assert band[5].tolist() == [0.0] * 7 + [1.0] * 6 + [0.0] * 7


def test_bodies_behind_counts_bodies_not_walls() -> None:
    # Property: a wall (screen) or floor (seabed) behind the target is not a body; a fish is.
    wall = json.dumps({"clutter": [{"kind": "screen"}, {"kind": "seabed"}]})
    fish = json.dumps({"clutter": [{"kind": "screen"}, {"kind": "fish"}]})
    assert not segment.has_bodies_behind(wall)
    assert segment.has_bodies_behind(fish)
    assert not segment.has_bodies_behind(json.dumps({}))


def test_stereo_unet_takes_six_channels() -> None:
    # Property: the stereo form maps (1, 6, H, W) to 2 logits of the same size and its first
    # convolution sees 6 channels; other channel counts are refused.
    net = make_unet(3, 4, 8, in_channels=6)
    assert net(torch.rand(1, 6, 32, 48) - 0.5).shape == (1, 2, 32, 48)
    with pytest.raises(ValueError, match="in_channels"):
        make_unet(3, 4, 8, in_channels=4)


def test_stereo_refuses_flips_and_rotation(tmp_path: pathlib.Path) -> None:
    # Property: flips (disparities turn negative) and rotation beyond 3 degrees (tilted epipolar
    # lines) are refused with exit code 2 before any rendering.
    base = ["segment", "--out", str(tmp_path / "a"), "--stereo"]
    assert main([*base, "--rotate-deg", "0"]) == 2  # flips still on
    assert main([*base, "--no-flip"]) == 2  # rotation 20 degrees


def _weights(out: pathlib.Path) -> dict[str, object]:
    return torch.load(out / "last.pt", map_location="cpu", weights_only=True)["model"]  # type: ignore[no-any-return]


def test_stereo_training_exports_six_channels_and_resumes_bit_identically(
    tmp_path: pathlib.Path,
) -> None:
    # Property: 8 steps straight and 8 steps stopped after step 1 (time limit) then resumed
    # (the same command) end with identical weights (bit for bit); the export takes
    # (1, 6, H, W), agrees with PyTorch within 1e-4 and outputs a softmax (sums to 1 within
    # 1e-5); the summary holds the boundary F-score and the much-* IoU.
    cache = ["--data-cache", str(tmp_path / "data")]
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["segment", "--out", str(a), *TINY, *cache, "--steps", "8"]) == 0
    assert (
        main(["segment", "--out", str(b), *TINY, *cache, "--steps", "8", "--max-minutes", "1e-9"])
        == 0
    )
    assert not json.loads((b / "summary.json").read_text())["finished"]
    assert main(["segment", "--out", str(b), *TINY, *cache, "--steps", "8"]) == 0
    wa, wb = _weights(a), _weights(b)
    assert wa.keys() == wb.keys()
    assert all(torch.equal(wa[k], wb[k]) for k in wa)  # type: ignore[arg-type]
    s = json.loads((a / "summary.json").read_text())
    assert s["finished"] and s["parity"]["ort_max_abs_diff"] <= 1e-4
    assert 0.0 <= s["metrics"]["val_bf"] <= 1.0 and "val_iou_much" in s["metrics"]
    sess = ort.InferenceSession(
        str(a / "export" / "model.onnx"), providers=["CPUExecutionProvider"]
    )
    assert sess.get_inputs()[0].shape[1] == 6
    x = np.random.default_rng(1).uniform(-0.5, 0.5, (1, 6, 32, 48)).astype(np.float32)
    p = sess.run(None, {"image": x})[0]
    assert p.shape == (1, 2, 32, 48) and np.allclose(p.sum(1), 1.0, atol=1e-5)


def test_render_set_in_parts_equals_one_rendering(tmp_path: pathlib.Path) -> None:
    # Property: 3 seeds rendered in parts of 2 (two cache files) give the same images, right
    # views, masks and specs as one rendering, and a second call reads the parts back.
    from uwcore.train import images

    sc = images.scene_config("segmentation", (64, 48))
    seeds = [1_600_000, 1_600_001, 1_600_002]
    whole = images.render_set("train", seeds, sc, None, "t", with_right=True)
    parts = images.render_set("train", seeds, sc, tmp_path, "t", with_right=True, part=2)
    assert len(list(tmp_path.glob("t_train_*_lr.npz"))) == 2
    again = images.render_set("train", seeds, sc, tmp_path, "t", with_right=True, part=2)
    for s in (parts, again):
        assert s.seeds == seeds and s.specs == whole.specs
        assert s.right is not None and whole.right is not None
        assert np.array_equal(s.images, whole.images) and np.array_equal(s.right, whole.right)
        assert np.array_equal(s.masks, whole.masks)
