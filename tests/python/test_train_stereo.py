"""Stereo training (python -m uwcore.train stereo): a short real training whose loss falls, exact
resume, ONNX export with parity and uw-gpu's operator set, shipping with a model card, and the
refusal of evaluation seeds. Skipped without torch (python/requirements-train.txt)."""

from __future__ import annotations

import itertools
import json
import pathlib

import numpy as np
import pytest

torch = pytest.importorskip(
    "torch", reason="training needs torch (pip install -r python/requirements-train.txt)"
)
pytest.importorskip("onnx", reason="ONNX export needs onnx (python/requirements-train.txt)")
ort = pytest.importorskip("onnxruntime", reason="the parity check needs onnxruntime")

import uwcore  # noqa: E402
from uwcore.train import stereo  # noqa: E402
from uwcore.train.cli import main  # noqa: E402

# Small renders; validation seed 2000001 (index 1) is a quick little-far scene in the bubble set.
SMALL = [
    "--size",
    "128",
    "96",
    "--train-scenes",
    "3",
    "--val-start",
    "1",
    "--val-scenes",
    "1",
    "--val-triplets",
    "400",
    "--threads",
    "1",
]


def _train(out: pathlib.Path, *extra: str) -> int:
    return main(["stereo", "--out", str(out), *SMALL, *extra])


def _rows(out: pathlib.Path, key: str) -> list[float]:
    return [
        json.loads(line)[key]
        for line in (out / "log.jsonl").read_text().splitlines()
        if key in json.loads(line)
    ]


def test_short_training_lowers_the_loss_exports_and_ships(tmp_path: pathlib.Path) -> None:
    # Property: 60 steps of ms-cnn-fcn (16 channels) on 3 renders lower the mean hinge loss of
    # the last 10 logged steps to at most 80 % of the first 10 (measured: about 0.1 vs 0.2); the
    # exported features.onnx and head.onnx agree with PyTorch within 1e-4 (check_onnx, two sizes),
    # use only uw-gpu's operators, and a pixel's whole-image feature equals the patch network's
    # feature of the 18x18 patch around it (1e-4); --ship writes the files and a model card with
    # the data seeds and the validation accuracies.
    out = tmp_path / "run"
    models = tmp_path / "models"
    rc = _train(
        out,
        "--net",
        "ms-cnn-fcn",
        "--channels",
        "16",
        "--epochs",
        "2",
        "--steps-per-epoch",
        "30",
        "--batch-size",
        "64",
        "--log-every",
        "3",
        "--lr",
        "2e-3",
        "--ship",
        "t-fcn",
        "--models-dir",
        str(models),
    )
    assert rc == 0
    loss = _rows(out, "train_loss")
    assert len(loss) == 20
    first, last = float(np.mean(loss[:5])), float(np.mean(loss[-5:]))
    assert last <= 0.8 * first, (first, last, loss)
    assert (out / "curves.png").stat().st_size > 1000 and (out / "last.pt").is_file()
    s = json.loads((out / "summary.json").read_text())
    assert s["step"] == 60 and s["finished"]
    assert s["parity"]["features_max_abs_diff"] <= 1e-4 and s["parity"]["head_max_abs_diff"] <= 1e-4
    assert set(s["parity"]["features_ops"]) <= stereo.UW_GPU_OPS and set(
        s["parity"]["head_ops"]
    ) <= {"Conv", "Relu"}
    m = s["metrics"]
    assert 0.0 <= m["val_acc_none"] <= 1.0 and m["chance"] == 0.5 and "val_ncc9_bubbles" in m
    # Shipped files and card.
    dest = models / "t-fcn"
    card = json.loads((dest / "MODEL_CARD.card.json").read_text())
    assert (
        (dest / "features.onnx").is_file()
        and (dest / "head.onnx").is_file()
        and (dest / "MODEL_CARD.md").is_file()
    )
    assert (
        card["steps"] == 60
        and card["data"]["train"]["first"] == 1_000_000
        and card["data"]["validation"]["first"] == 2_000_001
    )
    assert (
        card["data"]["evaluation"] == "none used"
        and "val_acc_bubbles" in card["metrics"]
        and "--net ms-cnn-fcn" in card["command"]
    )
    # --export-only ships the run's last checkpoint again, with a note on the card.
    assert (
        main(
            [
                "stereo",
                "--out",
                str(out),
                "--export-only",
                "--ship",
                "t-again",
                "--models-dir",
                str(models),
                "--card-note",
                "picked by hand",
            ]
        )
        == 0
    )
    again = json.loads((models / "t-again" / "MODEL_CARD.card.json").read_text())
    assert (
        again["steps"] == 60
        and again["notes"].startswith("picked by hand")
        and (models / "t-again" / "head.onnx").is_file()
    )
    # The whole-image network is the patch network at every pixel (away from the border).
    cfg = stereo.StereoConfig(net="ms-cnn-fcn", channels=16)
    patch = stereo.build_model(cfg, fcn=False)
    patch.load_state_dict(torch.load(out / "last.pt", weights_only=True)["model"], strict=True)
    patch.eval()
    img = np.random.default_rng(0).standard_normal((1, 1, 40, 44)).astype(np.float32)
    feats = ort.InferenceSession(
        str(dest / "features.onnx"), providers=["CPUExecutionProvider"]
    ).run(None, {"image": img})[0]
    head = ort.InferenceSession(str(dest / "head.onnx"), providers=["CPUExecutionProvider"])
    assert [i.name for i in head.get_inputs()] == ["features"] and head.get_inputs()[0].shape[
        1
    ] == 64
    with torch.no_grad():
        for y, x in ((12, 15), (25, 30)):
            want = patch.features(torch.from_numpy(img[:, :, y - 8 : y + 10, x - 8 : x + 10]))[
                0, :, 0, 0
            ].numpy()
            assert np.allclose(feats[0, :, y, x], want, atol=1e-4), (y, x)


def test_resume_is_exact_and_evaluation_seeds_are_refused(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Property: a run stopped after its first step (--max-minutes tiny) and resumed ends with the
    # same weights as an uninterrupted run (batches are drawn with seeds from the step number,
    # RNG and optimiser state are restored); evaluation seeds (the suite's, 10000+) are refused
    # for training and validation before any rendering, naming the reason; a resumed run with
    # other training settings is refused.
    args = [
        "--net",
        "mc-cnn-fast",
        "--channels",
        "8",
        "--epochs",
        "2",
        "--steps-per-epoch",
        "4",
        "--batch-size",
        "16",
        "--log-every",
        "2",
        "--val-triplets",
        "100",
    ]
    a, b = tmp_path / "a", tmp_path / "b"
    assert _train(a, *args) == 0
    assert _train(b, *args, "--max-minutes", "1e-9") == 0
    assert json.loads((b / "summary.json").read_text())["step"] == 1
    assert _train(b, *args) == 0
    wa = torch.load(a / "last.pt", weights_only=True)["model"]
    wb = torch.load(b / "last.pt", weights_only=True)["model"]
    assert json.loads((b / "summary.json").read_text())["step"] == 8
    for k in wa:
        assert torch.equal(wa[k], wb[k]), k
    assert _train(b, *args, "--lr", "0.5") == 2
    assert "other settings" in capsys.readouterr().err
    with pytest.raises(ValueError, match="evaluation"):
        stereo.check_seeds([1_000_000, 10_000], "train")
    with pytest.raises(ValueError, match="validation split"):
        stereo.check_seeds([2_000_000], "train")
    assert _train(tmp_path / "c", *args, "--train-seeds", "10000..10002") == 2
    assert "evaluation seed" in capsys.readouterr().err
    assert _train(tmp_path / "d", *args, "--val-seeds", "12345") == 2
    assert "evaluation seed" in capsys.readouterr().err
    assert (
        not (tmp_path / "c" / "last.pt").exists() and uwcore.split_of_seed(10_000) == "evaluation"
    )


def test_diff_head_init_is_a_distance() -> None:
    # Property: with --head-init diff the ms-cnn-fcn head starts as minus an L1 distance of
    # projections: 0 for a patch against itself, negative against another patch, and it keeps
    # the 1x1-conv form the export needs.
    cfg = stereo.StereoConfig(net="ms-cnn-fcn", channels=8, head_hidden=16)
    m = stereo.build_model(cfg, fcn=False)
    stereo.diff_init_head(m.head, 0)
    m.eval()
    g = torch.Generator().manual_seed(0)
    a, b = torch.randn(6, 1, 18, 18, generator=g), torch.randn(6, 1, 18, 18, generator=g)
    with torch.no_grad():
        same, other = m(a, a, b)
    assert torch.allclose(same, torch.zeros(6), atol=1e-6) and bool((other < 0).all())


def test_uw_gpu_ops_accept_the_segmentation_and_restoration_exports(tmp_path: pathlib.Path) -> None:
    """``check_uw_gpu_ops`` accepts the PyTorch exports of the tiny U-Net and restoration net
    (crates/uw-gpu/tests/data, scripts/export_onnx_op_fixtures.py: AveragePool, Softmax, Add,
    Resize besides the stereo operators), still refuses them as a head, and refuses a Softmax
    over another axis and an Add of a constant (forms uw-gpu does not load)."""
    import onnx

    data = pathlib.Path(__file__).resolve().parents[2] / "crates/uw-gpu/tests/data"
    assert stereo.check_uw_gpu_ops(data / "unet-tiny.onnx") == [
        "Add",
        "BatchNormalization",
        "Concat",
        "Constant",
        "Conv",
        "MaxPool",
        "Relu",
        "Resize",
        "Softmax",
    ]
    assert stereo.check_uw_gpu_ops(data / "restore-tiny.onnx") == [
        "Add",
        "AveragePool",
        "Concat",
        "Constant",
        "Conv",
        "Relu",
        "Resize",
    ]
    with pytest.raises(AssertionError, match="heads"):
        stereo.check_uw_gpu_ops(data / "unet-tiny.onnx", head=True)
    h = onnx.helper
    x = h.make_tensor_value_info("x", onnx.TensorProto.FLOAT, [1, 3, None, None])
    y = h.make_tensor_value_info("y", onnx.TensorProto.FLOAT, [1, 3, None, None])
    c = h.make_tensor("c", onnx.TensorProto.FLOAT, [1], [1.0])
    for node, inits, msg in [
        (h.make_node("Softmax", ["x"], ["y"], axis=2), [], "axis 1"),
        (h.make_node("Add", ["x", "c"], ["y"]), [c], "no constant"),
    ]:
        path = tmp_path / f"bad-{node.op_type}.onnx"
        onnx.save(h.make_model(h.make_graph([node], "g", [x], [y], inits)), str(path))
        with pytest.raises(AssertionError, match=msg):
            stereo.check_uw_gpu_ops(path)


def test_cached_mined_run_resumes_on_its_curve(tmp_path: pathlib.Path) -> None:
    # Properties: (1) a run over a scene cache trains on the same numbers as one that renders
    # (same final weights, bit for bit), the first run rendering the 3 scenes and the next
    # loading them; (2) a run with hard-negative mining (3 negatives, from step 2), warm-up and
    # cosine decay, stopped after its first step and resumed, ends with the weights and the
    # logged curve (every train and validation value at every logged step) of an uninterrupted
    # run; (3) best.pt holds a validation check's weights and --best ships them.
    args = [
        "--net",
        "mc-cnn-fast",
        "--channels",
        "8",
        "--epochs",
        "2",
        "--steps-per-epoch",
        "4",
        "--batch-size",
        "16",
        "--log-every",
        "1",
        "--val-triplets",
        "100",
    ]
    mined = [*args, "--hard-negatives", "3", "--hard-start", "0.25", "--warmup-steps", "2"]
    cache = tmp_path / "cache"
    plain, cached = tmp_path / "plain", tmp_path / "cached"
    assert _train(plain, *args) == 0
    assert _train(cached, *args, "--cache", str(cache)) == 0
    s = json.loads((cached / "summary.json").read_text())
    assert s["cache"]["rendered"] == 3 and s["cache"]["loaded"] == 0 and s["cpu_s"] > 0
    wp = torch.load(plain / "last.pt", weights_only=True)["model"]
    wc = torch.load(cached / "last.pt", weights_only=True)["model"]
    assert all(torch.equal(wp[k], wc[k]) for k in wp)
    a, b = tmp_path / "a", tmp_path / "b"
    assert _train(a, *mined, "--cache", str(cache)) == 0
    assert json.loads((a / "summary.json").read_text())["cache"]["loaded"] == 3
    assert _train(b, *mined, "--cache", str(cache), "--max-minutes", "1e-9") == 0
    assert json.loads((b / "summary.json").read_text())["step"] == 1
    assert _train(b, *mined, "--cache", str(cache)) == 0
    wa = torch.load(a / "last.pt", weights_only=True)["model"]
    wb = torch.load(b / "last.pt", weights_only=True)["model"]
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    la = [json.loads(x) for x in (a / "log.jsonl").read_text().splitlines()]
    lb = [json.loads(x) for x in (b / "log.jsonl").read_text().splitlines()]

    def strip(rows: list[dict[str, float]]) -> list[dict[str, float]]:
        return [{k: v for k, v in r.items() if k != "cpu_h"} for r in rows]

    assert strip(la) == strip(lb) and len([r for r in la if "val_acc_none" in r]) >= 2
    # Mining changed what was trained on: the mined run's weights differ from the plain one's.
    assert not all(torch.equal(wa[k], wp[k]) for k in wa)
    best = torch.load(a / "best.pt", weights_only=True)
    assert 1 <= best["step"] <= 8 and set(best["model"]) == set(wa)
    models = tmp_path / "models"
    assert (
        main(
            [
                "stereo",
                "--out",
                str(a),
                "--export-only",
                "--best",
                "--ship",
                "t-best",
                "--models-dir",
                str(models),
            ]
        )
        == 0
    )
    card = json.loads((models / "t-best" / "MODEL_CARD.card.json").read_text())
    assert (
        card["steps"] == best["step"]
        and (models / "t-best" / "validation.png").stat().st_size > 1000
    )
    assert "CPU time" in (models / "t-best" / "MODEL_CARD.md").read_text()


def test_learning_rate_schedule_and_hardest_negative() -> None:
    # Properties: the schedule warms up linearly (lr / w at step 0, lr at step w - 1), then
    # falls monotonically to lr * lr_final_frac at the last step (1e-12); hardest_negatives picks,
    # per triplet, the negative with the highest score (the model's own score, recomputed) and
    # leaves the model's training mode as it was.
    cfg = stereo.StereoConfig(
        lr=1e-3, lr_final_frac=0.1, warmup_steps=10, epochs=2, steps_per_epoch=50
    )
    lrs = [stereo.lr_at(cfg, s) for s in range(100)]
    assert abs(lrs[0] - 1e-4) < 1e-12 and abs(lrs[9] - 1e-3) < 1e-12
    assert (
        all(x >= y for x, y in itertools.pairwise(lrs[9:]))
        and abs(stereo.lr_at(cfg, 100) - 1e-4) < 1e-12
    )
    m = stereo.build_model(stereo.StereoConfig(net="ms-cnn-lin", channels=8), fcn=False)
    m.train()
    g = torch.Generator().manual_seed(1)
    left, negs = torch.randn(5, 1, 18, 18, generator=g), torch.randn(15, 1, 18, 18, generator=g)
    picked, idx = stereo.hardest_negatives(m, left, negs, 3)
    assert m.training and picked.shape == (5, 1, 18, 18)
    m.eval()
    with torch.no_grad():
        s = (
            m.score(m.features(left).repeat_interleave(3, 0), m.features(negs))
            .flatten(1)
            .mean(1)
            .view(5, 3)
        )
    assert torch.equal(idx, s.argmax(1)) and torch.equal(picked, negs[torch.arange(5) * 3 + idx])


def test_a_deeper_multi_scale_net_trains_on_larger_patches(tmp_path: pathlib.Path) -> None:
    # Properties: with 5 conv layers per branch (the paper's "4 layers + 1") the multi-scale net
    # sees 22x22 patches (its validation triplets too, with NCC on their 9x9 and 18x18 centres);
    # a short run exports a whole-image network whose feature at a pixel equals the patch
    # network's feature of the 22x22 patch [p-10, p+11] around it (1e-4).
    cfg = stereo.StereoConfig(net="ms-cnn-lin", layers=5)
    assert stereo.patch_size(cfg) == 22 and stereo.val_patch(cfg) == 22
    assert stereo.patch_size(stereo.StereoConfig(net="mc-cnn-fast")) == 9 and stereo.centre(
        18, 22
    ) == slice(2, 20)
    out = tmp_path / "deep"
    args = [
        "--net",
        "ms-cnn-lin",
        "--layers",
        "5",
        "--channels",
        "8",
        "--epochs",
        "1",
        "--steps-per-epoch",
        "3",
        "--batch-size",
        "16",
        "--val-triplets",
        "100",
    ]
    assert _train(out, *args) == 0
    s = json.loads((out / "summary.json").read_text())
    assert (
        s["parity"]["features_max_abs_diff"] <= 1e-4
        and 0.0 <= s["metrics"]["val_ncc18_none"] <= 1.0
    )
    patch = stereo.build_model(
        stereo.StereoConfig(net="ms-cnn-lin", layers=5, channels=8), fcn=False
    )
    patch.load_state_dict(torch.load(out / "last.pt", weights_only=True)["model"], strict=True)
    patch.eval()
    img = np.random.default_rng(1).standard_normal((1, 1, 44, 48)).astype(np.float32)
    feats = ort.InferenceSession(
        str(out / "export" / "features.onnx"), providers=["CPUExecutionProvider"]
    ).run(None, {"image": img})[0]
    with torch.no_grad():
        for y, x in ((15, 17), (25, 30)):
            want = patch.features(torch.from_numpy(img[:, :, y - 10 : y + 12, x - 10 : x + 12]))[
                0, :, 0, 0
            ].numpy()
            assert np.allclose(feats[0, :, y, x], want, atol=1e-4), (y, x)
