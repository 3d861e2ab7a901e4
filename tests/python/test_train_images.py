"""Segmentation and restoration trainings (python -m uwcore.train segment | restore): short real
trainings whose loss falls, ONNX export with ONNX Runtime parity and only uw-gpu's operators,
shipping with a model card, resume, and the augmentation's geometry. Skipped without torch."""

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

from uwcore.imagenets import make_restore_net, make_unet  # noqa: E402
from uwcore.train import images, segment  # noqa: E402
from uwcore.train.cli import main  # noqa: E402

#: Operators uw-gpu's ONNX importer runs that the image networks may use.
IMAGE_OPS = {
    "Conv",
    "BatchNormalization",
    "Relu",
    "MaxPool",
    "AveragePool",
    "Resize",
    "Concat",
    "Add",
    "Softmax",
    "Constant",
}
SMALL = [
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
    "5",
]


def _rows(out: pathlib.Path, key: str) -> list[float]:
    rows = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    return [r[key] for r in rows if key in r]


def test_segment_training_lowers_the_loss_exports_and_ships(tmp_path: pathlib.Path) -> None:
    # Property: 60 steps of a 3-level U-Net (base 8) on 3 renders of 128x96 lower the mean
    # cross-entropy of the last 4 logged means (5 steps each) to at most 80 % of the first 2
    # (it starts near ln 2 = 0.69; the Dice part of the loss is too noisy on 64x64 crops, most
    # of them without target, to test in 60 steps); the export agrees with PyTorch within 1e-4 at two sizes, uses only
    # uw-gpu's operators, its output is a softmax (channels sum to 1 within 1e-5); --ship writes
    # the model and a card naming the training seeds (train split, index 100 000) and the IoU.
    out, models = tmp_path / "seg", tmp_path / "models"
    rc = main(
        [
            "segment",
            "--out",
            str(out),
            *SMALL,
            "--levels",
            "3",
            "--base",
            "8",
            "--crop",
            "64",
            "64",
            "--batch-size",
            "4",
            "--steps",
            "60",
            "--eval-every",
            "30",
            "--lr",
            "1e-2",
            "--ship",
            "t-unet",
            "--models-dir",
            str(models),
        ]
    )
    assert rc == 0
    ce = _rows(out, "train_ce")
    assert len(ce) == 12
    assert np.mean(ce[-4:]) <= 0.8 * np.mean(ce[:2]), ce
    s = json.loads((out / "summary.json").read_text())
    assert (
        s["finished"]
        and s["parity"]["ort_max_abs_diff"] <= 1e-4
        and set(s["parity"]["ops"]) <= IMAGE_OPS
    )
    assert "Softmax" in s["parity"]["ops"] and "MaxPool" in s["parity"]["ops"]
    sess = ort.InferenceSession(
        str(out / "export" / "model.onnx"), providers=["CPUExecutionProvider"]
    )
    p = sess.run(
        None,
        {"image": np.random.default_rng(1).uniform(-0.5, 0.5, (1, 3, 48, 80)).astype(np.float32)},
    )[0]
    assert p.shape == (1, 2, 48, 80) and np.allclose(p.sum(1), 1.0, atol=1e-5)
    card = json.loads((models / "t-unet" / "MODEL_CARD.card.json").read_text())
    assert card["data"]["train"]["first"] == 1_100_000 and card["data"]["evaluation"] == "none used"
    assert (
        0.0 <= card["metrics"]["val_iou"] <= 1.0
        and "python -m uwcore.train segment" in card["command"]
    )
    assert (out / "curves.png").stat().st_size > 1000


def test_restore_training_lowers_the_loss_and_exports(tmp_path: pathlib.Path) -> None:
    # Property: the restoration net starts as the identity (zero-initialised last conv: the
    # first loss is the input's L1 error) and 40 steps on 3 renders lower the mean loss of the
    # last 2 logged means to at most 80 % of the first 2; the export agrees with PyTorch within
    # 1e-4 and uses AveragePool, Resize, Concat and Add, all uw-gpu operators.
    out = tmp_path / "res"
    rc = main(
        [
            "restore",
            "--out",
            str(out),
            *SMALL,
            "--channels",
            "8",
            "--coarse-channels",
            "8",
            "--layers",
            "2",
            "--crop",
            "64",
            "64",
            "--batch-size",
            "4",
            "--steps",
            "40",
            "--eval-every",
            "20",
            "--lr",
            "3e-3",
        ]
    )
    assert rc == 0
    loss = _rows(out, "train_loss")
    assert np.mean(loss[-2:]) <= 0.8 * np.mean(loss[:2]), loss
    s = json.loads((out / "summary.json").read_text())
    assert s["parity"]["ort_max_abs_diff"] <= 1e-4 and set(s["parity"]["ops"]) <= IMAGE_OPS
    assert {"AveragePool", "Resize", "Concat", "Add"} <= set(s["parity"]["ops"])
    m = s["metrics"]
    assert np.isfinite(m["val_psnr_db"]) and np.isfinite(m["val_psnr_input_db"])


def test_a_run_folder_refuses_other_settings(tmp_path: pathlib.Path) -> None:
    # Property: an existing run folder only resumes the same run; other settings are refused
    # with exit code 2 before any rendering.
    out = tmp_path / "seg"
    images.prepare_run(segment.SegmentConfig, segment.SegmentConfig(), out)
    assert main(["segment", "--out", str(out), "--levels", "4"]) == 2


def test_augmentation_moves_image_and_mask_together() -> None:
    # Property: the same random similarity transform is applied to every tensor: a mask made
    # from the image (pixels > 0.5) and transformed with nearest sampling equals the transformed
    # image thresholded, except within 1 px of edges (<= 3 % of pixels differ).
    rng = np.random.default_rng(3)
    img = torch.zeros(4, 1, 96, 128)
    img[:, :, 30:70, 40:90] = 1.0
    mask = (img > 0.5).float()
    a, b = images.augment_batch(
        rng, [img, mask], ["bilinear", "nearest"], (64, 64), 30.0, (0.7, 1.4)
    )
    diff = ((a > 0.5).float() != b).float().mean().item()
    assert a.shape == (4, 1, 64, 64) and diff <= 0.03, diff


def test_networks_keep_the_size_and_restore_starts_as_identity() -> None:
    # Property: a 5-level U-Net maps (1,3,96,160) to 2 logits of the same size; the untrained
    # restoration network returns its input exactly (zero last conv).
    x = torch.rand(1, 3, 96, 160) - 0.5
    assert make_unet(5, 4, 16)(x).shape == (1, 2, 96, 160)
    r = make_restore_net(8, 2, 8).eval()
    with torch.no_grad():
        assert torch.equal(r(x), x)


#: Every uw-gpu backend: the CPU reference, ONNX Runtime (the onnxruntime wheel of
#: requirements.txt) and the wgpu kernels (lavapipe, which scripts/setup.sh installs).
BACKENDS = ("cpu", "ort", "wgpu")


def test_trained_exports_run_on_every_uw_gpu_backend_as_in_pytorch(tmp_path: pathlib.Path) -> None:
    # Property: the exports of short real trainings, run through uw-gpu (cpu reference, ONNX
    # Runtime and the wgpu kernels) by uwcore.segment / uwcore.restore, reproduce PyTorch: the
    # U-Net's P(target) within 1e-4 (native size: no resizing), the restored image within 1
    # grey level (uint8 rounding of the same float output), on a 72x104 image (not the
    # training size).
    import uwcore
    from uwcore.train.checkpoint import Checkpointer

    seg, res = tmp_path / "seg", tmp_path / "res"
    assert (
        main(
            [
                "segment",
                "--out",
                str(seg),
                *SMALL,
                "--levels",
                "3",
                "--base",
                "8",
                "--crop",
                "64",
                "64",
                "--batch-size",
                "2",
                "--steps",
                "10",
                "--eval-every",
                "10",
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "restore",
                "--out",
                str(res),
                *SMALL,
                "--channels",
                "8",
                "--coarse-channels",
                "8",
                "--layers",
                "2",
                "--crop",
                "64",
                "64",
                "--batch-size",
                "2",
                "--steps",
                "10",
                "--eval-every",
                "10",
            ]
        )
        == 0
    )
    img = np.random.default_rng(4).integers(0, 256, (72, 104, 3), dtype=np.uint8)
    x = torch.from_numpy(images.encode(img[None]))
    unet = make_unet(3, 8, 96, softmax=True).eval()
    unet.load_state_dict(Checkpointer(seg).load()["model"])
    rnet = make_restore_net(8, 2, 8).eval()
    rnet.load_state_dict(Checkpointer(res).load()["model"])
    with torch.no_grad():
        p_torch = unet(x)[0, 1].numpy()
        r_torch = images.decode(rnet(x).numpy())[0]
    for b in BACKENDS:
        p = uwcore.segment(
            img,
            model=seg / "export" / "model.onnx",
            backend=b,
            working_width=None,
            probabilities=True,
        )
        assert np.abs(p - p_torch).max() <= 1e-4, (b, np.abs(p - p_torch).max())
        r = uwcore.restore(img, model=res / "export" / "model.onnx", backend=b)
        assert np.abs(r.astype(int) - r_torch.astype(int)).max() <= 1, b
