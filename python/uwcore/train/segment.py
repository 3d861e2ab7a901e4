"""``python -m uwcore.train segment``: trains the target segmentation U-Net on simulator renders.

Data: left rectified views of ``uwcore.SceneConfig.segmentation()`` scenes (fish, heads, blobs,
boards, terrain before clutter, seabed and tank walls lit by the same pattern, every bubble
preset, turbidity, caustics) at 320x240 (supersample 2), with their true target masks.
Training seeds: ``train`` split from index ``--train-start`` (default 100 000, i.e. seeds
1 100 000+, disjoint from the stereo trainings' 1 000 000+ range start); validation seeds:
``validation`` split from index 100 000. Augmentation: rotation, log-uniform scale,
translation (random crops), horizontal flips, colour gain and brightness.

Loss: softmax cross-entropy on the two classes plus ``--dice-weight`` x soft Dice of the target.
Validation: IoU of the target (P > 0.5) per image, mean over all images and over the fish and
head scenes, at the render size.

The exported ONNX (``export/model.onnx``): input ``image`` (1, 3, H, W) = RGB / 255 - 0.5, output
``probabilities`` (1, 2, H, W) = softmax, channel 1 = target; H, W multiples of 2**(levels-1).
``--ship unet`` copies it to ``models/unet/`` with a model card.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uwcore.train import images as im
from uwcore.train.cli import Command
from uwcore.train.config import add_config_arguments, command_line, config_from_args


@dataclass
class SegmentConfig:
    """One U-Net training run."""

    levels: int = field(
        default=5,
        metadata={
            "help": "resolution levels (levels - 1 poolings; the paper: 2-3 were not enough)"
        },
    )
    base: int = field(
        default=12, metadata={"help": "channels of the first level (doubling per level)"}
    )
    cap: int = field(default=96, metadata={"help": "largest channel count"})
    train_start: int = field(
        default=100000, metadata={"help": "first training seed, index into the train split"}
    )
    train_scenes: int = field(
        default=120, metadata={"help": "training frames (rendered once; the ablation uses 30)"}
    )
    val_start: int = field(
        default=100000, metadata={"help": "first validation seed, index into the validation split"}
    )
    val_scenes: int = field(default=24, metadata={"help": "validation frames"})
    size: tuple[int, int] = field(
        default=(320, 240), metadata={"help": "render size W H (multiples of 2**(levels-1))"}
    )
    clutter: float = field(
        default=-1.0,
        metadata={
            "help": "probability of other objects behind the target (-1: the segmentation config's 0.9)"
        },
    )
    crop: tuple[int, int] = field(
        default=(160, 128), metadata={"help": "training crop W H (multiples of 2**(levels-1))"}
    )
    batch_size: int = 8
    steps: int = 1500
    eval_every: int = 250
    lr: float = 2e-3
    lr_final_frac: float = 0.05
    weight_decay: float = 1e-5
    rotate_deg: float = 20.0
    scale: tuple[float, float] = field(
        default=(0.7, 1.4), metadata={"help": "augmentation scale range (log-uniform)"}
    )
    color: float = field(
        default=0.08,
        metadata={
            "help": "photometric augmentation strength (per-channel gains of exp(+-color); 0.25 kept the U-Net from learning in short runs)"
        },
    )
    dice_weight: float = 0.5
    seed: int = 0
    threads: int = 1
    log_every: int = 25
    max_minutes: float = field(
        default=0.0,
        metadata={"help": "stop (checkpoint, export) after this much training time; 0: no limit"},
    )
    data_cache: str = field(
        default="", metadata={"help": "folder caching rendered frames (default: RUN/data)"}
    )
    init: str = field(
        default="",
        metadata={"help": "run folder whose last weights start this run (same levels/base/cap)"},
    )


def seeds_of(cfg: SegmentConfig) -> tuple[list[int], list[int]]:
    import uwcore

    t = list(uwcore.split_seeds("train", cfg.train_start, cfg.train_scenes))
    v = list(uwcore.split_seeds("validation", cfg.val_start, cfg.val_scenes))
    return t, v


def iou(pred: np.ndarray, truth: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1.0 when both are empty)."""
    u = np.logical_or(pred, truth).sum()
    return 1.0 if u == 0 else float(np.logical_and(pred, truth).sum() / u)


def predict(model: Any, images_u8: np.ndarray, chunk: int = 4) -> np.ndarray:
    """P(target) (B, H, W) of encoded images with the training-form model (logits)."""
    import torch

    out = []
    for i in range(0, len(images_u8), chunk):
        x = torch.from_numpy(im.encode(images_u8[i : i + chunk]))
        out.append(torch.softmax(model(x), 1)[:, 1].numpy())
    return np.concatenate(out)


def train(cfg: SegmentConfig, out: pathlib.Path) -> dict[str, Any]:
    import torch
    import torch.nn.functional as F

    from uwcore.imagenets import make_unet

    m = 2 ** (cfg.levels - 1)
    if cfg.crop[0] % m or cfg.crop[1] % m:
        raise ValueError(
            f"--crop {cfg.crop}: both sides must be multiples of {m} for {cfg.levels} levels"
        )
    tseeds, vseeds = seeds_of(cfg)
    im.prepare_run(SegmentConfig, cfg, out)
    torch.set_num_threads(cfg.threads)
    cache = pathlib.Path(cfg.data_cache) if cfg.data_cache else out / "data"
    sc = im.scene_config("segmentation", cfg.size, None if cfg.clutter < 0 else cfg.clutter)
    tset = im.render_set("train", tseeds, sc, cache, "segment")
    vset = im.render_set("validation", vseeds, sc, cache, "segment")
    vh, vw = vset.images.shape[1:3]
    if vh % m or vw % m:
        raise ValueError(f"validation renders {vw}x{vh} are not multiples of {m}")
    torch.manual_seed(cfg.seed)
    model = make_unet(cfg.levels, cfg.base, cfg.cap)
    if cfg.init and not (out / "last.pt").is_file():
        state = torch.load(
            pathlib.Path(cfg.init) / "last.pt", map_location="cpu", weights_only=False
        )
        model.load_state_dict(state["model"], strict=True)
        im.say(f"initialised from {cfg.init} (step {state['step']})")
    x_all = torch.from_numpy(im.encode(tset.images))
    y_all = torch.from_numpy(tset.masks[:, None].astype(np.float32))
    kinds = np.array(vset.kinds())
    fh = np.isin(kinds, ["fish", "head"])

    def step_fn(step: int) -> tuple[Any, dict[str, float]]:
        rng = np.random.default_rng([cfg.seed, step])
        idx = torch.from_numpy(rng.integers(0, len(tset), cfg.batch_size))
        x, y = im.augment_batch(
            rng,
            [x_all[idx], y_all[idx]],
            ["bilinear", "bilinear"],
            cfg.crop,
            cfg.rotate_deg,
            cfg.scale,
        )
        x, _, _ = im.photometric(rng, x, cfg.color)
        y = (y > 0.5).float()
        logits = model(x)
        ce = F.cross_entropy(logits, y[:, 0].long())
        p = torch.softmax(logits, 1)[:, 1:2]
        inter = (p * y).sum((1, 2, 3))
        dice = 1 - (2 * inter + 1) / (p.sum((1, 2, 3)) + y.sum((1, 2, 3)) + 1)
        loss = ce + cfg.dice_weight * dice.mean()
        return loss, {"train_ce": float(ce.item())}

    def evaluate() -> dict[str, float]:
        prob = predict(model, vset.images)
        ious = np.array([iou(p > 0.5, t) for p, t in zip(prob, vset.masks)])
        return {
            "val_iou": float(ious.mean()),
            "val_iou_fish_head": float(ious[fh].mean()) if fh.any() else float("nan"),
            "val_iou_min": float(ious.min()),
        }

    t0 = time.monotonic()
    res = im.train_loop(
        cfg,
        out,
        model,
        step_fn,
        evaluate,
        f"unet-{cfg.levels} ({out.name})",
        [["train_loss", "train_ce"], ["val_iou", "val_iou_fish_head", "val_iou_min"]],
    )
    model.eval()
    with torch.no_grad():
        metrics = evaluate()
    exp = make_unet(cfg.levels, cfg.base, cfg.cap, softmax=True)
    exp.load_state_dict(model.state_dict())
    parity = im.export_image_net(exp, out / "export", "model.onnx", (vw, vh), "probabilities")
    return im.finish_run(
        out,
        cfg,
        res,
        tset,
        vset,
        tseeds,
        vseeds,
        time.monotonic() - t0,
        metrics,
        parity,
        "uwcore.SceneConfig.segmentation() at " + "x".join(map(str, sc.size)),
    )


def ship(
    cfg: SegmentConfig,
    out: pathlib.Path,
    summary: dict[str, Any],
    name: str,
    command: str,
    models_dir: pathlib.Path,
    note: str = "",
) -> pathlib.Path:
    """Copies ``export/model.onnx`` to ``models_dir/name/`` with a model card."""
    notes = (
        f"Input `image` (1, 3, H, W) = RGB / 255 - 0.5 of the rectified left or right view; output `probabilities` (1, 2, H, W), softmax, channel 1 = target."
        f" H and W must be multiples of {2 ** (cfg.levels - 1)}; trained on {summary['data']['scenes']} renders, so the pipeline runs it at 320 px width and upsamples the probabilities."
        f" Validation IoU: target (P > 0.5) vs the true mask per validation frame, mean ({cfg.val_scenes} frames) and over the fish and head frames."
    )
    return im.ship_model(
        cfg,
        out,
        summary,
        name,
        command,
        models_dir,
        f"target segmentation (U-Net, {cfg.levels} levels)",
        notes,
        note,
    )


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--out",
        required=True,
        type=pathlib.Path,
        help="run folder (checkpoints, log, curves, export); an existing run resumes",
    )
    p.add_argument(
        "--ship",
        default="",
        metavar="NAME",
        help="copy the exported ONNX to models/NAME/ with a model card",
    )
    p.add_argument(
        "--models-dir",
        type=pathlib.Path,
        default=None,
        help="where --ship writes (default: the repository's models/)",
    )
    p.add_argument("--card-note", default="", metavar="TEXT", help="a note for the model card")
    add_config_arguments(p, SegmentConfig)


def run_command(name: str, cls: type, train_fn: Any, ship_fn: Any, args: argparse.Namespace) -> int:
    """Shared ``run`` of the image trainings: build the config, train, ship."""
    from uwcore.train.stereo import repo_root

    cfg: Any = config_from_args(cls, args)
    out: pathlib.Path = args.out
    try:
        summary = train_fn(cfg, out)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.ship:
        command = command_line(
            f"python -m uwcore.train {name}",
            cfg,
            out,
            args.ship,
            skip=("threads", "log_every", "data_cache"),
        )
        ship_fn(
            cfg,
            out,
            summary,
            args.ship,
            command,
            args.models_dir or (repo_root() / "models"),
            note=args.card_note,
        )
    return 0


def run(args: argparse.Namespace) -> int:
    return run_command("segment", SegmentConfig, train, ship, args)


COMMAND = Command(
    name="segment",
    help="train the target segmentation U-Net on simulator renders",
    add_arguments=add_arguments,
    run=run,
)
