"""The segmentation U-Net and the texture restorer through the Python binding.

Until trained weights ship, the networks are tiny ONNX graphs written here with `onnx.helper`
(a 1x1 convolution: input RGB / 255 - 0.5, as the model contract says): the tests check shapes,
the exact pad/crop round trip, the mask's box, and the errors; not what a trained net does.
"""

from pathlib import Path

import numpy as np
import pytest

import uwcore


def conv1x1_model(path: Path, weight: np.ndarray, bias: np.ndarray) -> Path:
    """An ONNX model of one 1x1 convolution (weight (out, 3), bias (out,)) on [1, 3, H, W]."""
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper, numpy_helper

    out = weight.shape[0]
    w = numpy_helper.from_array(weight.reshape(out, 3, 1, 1).astype(np.float32), "w")
    b = numpy_helper.from_array(bias.astype(np.float32), "b")
    node = helper.make_node("Conv", ["x", "w", "b"], ["y"], kernel_shape=[1, 1])
    graph = helper.make_graph(
        [node],
        "g",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 3, None, None])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, out, None, None])],
        initializer=[w, b],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    onnx.save(model, str(path))
    return path


def red_square(h: int = 51, w: int = 73) -> np.ndarray:
    img = np.zeros((h, w, 3), np.uint8)
    img[..., 1] = 90
    img[10:30, 20:50, 0] = 255
    return img


def test_segment_finds_the_red_square_at_any_size(tmp_path: Path) -> None:
    # Property: a net with P(target) = R / 255 (softmax-shaped output) gives a bool (H, W) mask
    # equal to the red square at the native size and the same shape at the working width;
    # probabilities=True gives float32 in [0, 1].
    model = conv1x1_model(
        tmp_path / "unet.onnx", np.array([[-1.0, 0, 0], [1.0, 0, 0]]), np.array([0.5, 0.5])
    )
    img = red_square()
    m = uwcore.segment(img, model=model, backend="cpu", working_width=None)
    assert m.dtype == np.bool_ and m.shape == img.shape[:2]
    assert np.array_equal(m, img[..., 0] == 255)
    m = uwcore.segment(img, model=str(model), backend="cpu")
    assert m.shape == img.shape[:2] and m[20, 35] and not m[0, 0]
    p = uwcore.segment(img, model=model, backend="cpu", probabilities=True)
    assert p.dtype == np.float32 and p.shape == img.shape[:2] and p.min() >= 0.0 and p.max() <= 1.0


def test_restore_round_trip_is_exact_and_errors_are_clear(tmp_path: Path) -> None:
    # Property: an identity restorer returns the image unchanged (uint8 (H, W, 3)), with or
    # without a mask; a mask of another size, a 3-channel "U-Net" and (in a build without
    # weights) the missing shipped model are errors that say what to give.
    ident = conv1x1_model(tmp_path / "restore.onnx", np.eye(3), np.zeros(3))
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, size=(33, 47, 3), dtype=np.uint8)
    out = uwcore.restore(img, model=ident, backend="cpu")
    assert out.dtype == np.uint8 and np.array_equal(out, img)
    mask = np.zeros((33, 47), bool)
    mask[5:9, 30:40] = True
    assert np.array_equal(uwcore.restore(img, mask, model=ident, backend="cpu"), img)
    with pytest.raises(uwcore.MismatchError, match="mask"):
        uwcore.restore(img, np.zeros((5, 5), bool), model=ident, backend="cpu")
    with pytest.raises(uwcore.InvalidParameterError, match="outputs 3 channels"):
        uwcore.segment(img, model=ident, backend="cpu")
    with pytest.raises(uwcore.InvalidParameterError, match="cannot read"):
        uwcore.restore(img, model=tmp_path / "missing.onnx")
    try:
        uwcore.segment(img, backend="cpu")
    except uwcore.InvalidParameterError as e:
        assert "models/unet/model.onnx" in str(e)


def test_reconstruct_takes_masks_and_texture_from_the_arguments(tmp_path: Path) -> None:
    # Property: mask="truth" reports mask_iou 1 (the given masks are the truth), mask="none"
    # None; mask="unet" with a model runs the segment stage (IoU in [0, 1]); texture="raw" keeps
    # the rectified left image as the texture, texture="recovered" with an inverting restorer
    # changes it and the point colours follow it; the summary names mask and texture.
    import json

    uwcore.render_scene(
        "fish",
        depth_m=0.6,
        pattern="wave",
        seed=4,
        size=(320, 240),
        supersample=1,
        out=tmp_path / "scene",
    )
    s = uwcore.load_scene_dir(tmp_path / "scene")
    unet = conv1x1_model(
        tmp_path / "unet.onnx", np.array([[-1.0, 0, 0], [1.0, 0, 0]]), np.array([0.5, 0.5])
    )
    invert = conv1x1_model(tmp_path / "invert.onnx", -np.eye(3), np.zeros(3))
    args = (s.rig, s.left, s.right, s.left_mask, s.right_mask)
    r = uwcore.reconstruct(*args, depth_range_m=(0.4, 0.9), mask="truth", texture="raw")
    assert r.mask_iou == 1.0 and np.array_equal(r.texture, r.rectified_left)
    assert json.loads(r.summary_json)["mask"] == "given"
    r = uwcore.reconstruct(*args, depth_range_m=(0.4, 0.9), mask="none", texture="raw", mesh=False)
    assert r.mask_iou is None and r.rectified_mask is None
    assert r.truth_mask is not None and r.truth_mask.shape == s.left.shape[:2]
    assert uwcore.score(r, s.disparity).density_percent is not None  # inside the truth mask
    r = uwcore.reconstruct(
        *args,
        depth_range_m=(0.4, 0.9),
        mask="unet",
        unet_model=unet,
        texture="recovered",
        restore_model=invert,
        net_backend="cpu",
    )
    assert r.mask_iou is not None and 0.0 <= r.mask_iou <= 1.0
    assert {"segment", "texture"} <= set(r.timings)
    assert not np.array_equal(r.texture, r.rectified_left)
    assert r.colors is not None
    x, y = r.pixels[0]
    assert np.array_equal(r.colors[0], r.texture[y, x])
    summary = json.loads(r.summary_json)
    assert summary["texture"] == "recovered" and summary["restorer_details"]["backend"] == "cpu"
    with pytest.raises(uwcore.InvalidParameterError, match="mask"):
        uwcore.reconstruct(*args, mask="bogus")
