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

Stereo cue (``--stereo``, issue 21): the input is the rectified left view and the rectified right
view side by side as channels, ``image`` (1, 6, H, W) = [left RGB, right RGB] / 255 - 0.5, so
that the network can tell the target from what stands behind it by disparity. Both views get the
same crop, scale and photometric change; rotation (which would tilt the epipolar lines) must stay
within 3 degrees and there are no flips (a flip would turn disparities negative).
``--boundary-weight`` multiplies the cross-entropy of pixels within ``--boundary-px`` of the
true mask's edge by ``1 + weight`` (thin parts: fins, tails). ``--bubble-weights`` reweights
the bubble presets (none, little-near, little-far, much-near, much-far).
Extra validation figures: IoU over the much-* frames, over frames with bodies behind the target,
and the boundary F-score (tolerance 2 px).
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
    stereo: bool = field(
        default=False,
        metadata={"help": "stereo cue: input = rectified left + right views (6 channels)"},
    )
    boundary_weight: float = field(
        default=0.0,
        metadata={"help": "extra cross-entropy weight of pixels near the true mask's edge"},
    )
    boundary_px: int = field(
        default=2, metadata={"help": "half-width of the edge band that --boundary-weight weights"}
    )
    bubble_weights: tuple[float, float, float, float, float] = field(
        default=(2.0, 1.0, 1.0, 1.0, 1.0),
        metadata={
            "help": "weights of the bubble presets none, little-near, little-far, much-near, much-far"
        },
    )
    flip: bool = field(
        default=True, metadata={"help": "random horizontal flips (never with --stereo)"}
    )

    @property
    def in_channels(self) -> int:
        """Input channels of the network: 6 with the stereo cue, else 3."""
        return 6 if self.stereo else 3


def seeds_of(cfg: SegmentConfig) -> tuple[list[int], list[int]]:
    import uwcore

    t = list(uwcore.split_seeds("train", cfg.train_start, cfg.train_scenes))
    v = list(uwcore.split_seeds("validation", cfg.val_start, cfg.val_scenes))
    return t, v


def iou(pred: np.ndarray, truth: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1.0 when both are empty)."""
    u = np.logical_or(pred, truth).sum()
    return 1.0 if u == 0 else float(np.logical_and(pred, truth).sum() / u)


def encode_views(left_u8: np.ndarray, right_u8: np.ndarray | None) -> np.ndarray:
    """The network input (B, 3 or 6, H, W) of left views (and right views: the stereo cue)."""
    x = im.encode(left_u8)
    if right_u8 is None:
        return x
    return np.concatenate([x, im.encode(right_u8)], axis=1)


def predict(
    model: Any, images_u8: np.ndarray, chunk: int = 4, right_u8: np.ndarray | None = None
) -> np.ndarray:
    """P(target) (B, H, W) of images (with ``right_u8``: the stereo cue) with the training-form
    model (logits)."""
    import torch

    out = []
    for i in range(0, len(images_u8), chunk):
        r = None if right_u8 is None else right_u8[i : i + chunk]
        x = torch.from_numpy(encode_views(images_u8[i : i + chunk], r))
        out.append(torch.softmax(model(x), 1)[:, 1].numpy())
    return np.concatenate(out)


def _dilate(m: np.ndarray, r: int) -> np.ndarray:
    """Boolean dilation of ``m`` (H, W) by a (2r+1)^2 square."""
    out = m.copy()
    h, w = m.shape
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            ys, yd = (
                (slice(dy, h), slice(0, h - dy)) if dy >= 0 else (slice(0, h + dy), slice(-dy, h))
            )
            xs, xd = (
                (slice(dx, w), slice(0, w - dx)) if dx >= 0 else (slice(0, w + dx), slice(-dx, w))
            )
            out[yd, xd] |= m[ys, xs]
    return out


def edge(m: np.ndarray) -> np.ndarray:
    """Pixels of the mask ``m`` (H, W) with a 4-neighbour outside it (the image border counts as
    inside, so a mask that fills the view has no edge)."""
    p = np.pad(m, 1, mode="edge")
    inner = p[:-2, 1:-1] & p[2:, 1:-1] & p[1:-1, :-2] & p[1:-1, 2:]
    return m & ~inner


def boundary_f(pred: np.ndarray, truth: np.ndarray, tol_px: int = 2) -> float:
    """Boundary F-score of two boolean masks: precision = share of the predicted edge within
    ``tol_px`` (square) of the true edge, recall the other way round; 1.0 when both have no
    edge, 0.0 when only one has."""
    ep, et = edge(pred), edge(truth)
    n_p, n_t = int(ep.sum()), int(et.sum())
    if n_p == 0 and n_t == 0:
        return 1.0
    if n_p == 0 or n_t == 0:
        return 0.0
    prec = float((ep & _dilate(et, tol_px)).sum()) / n_p
    rec = float((et & _dilate(ep, tol_px)).sum()) / n_t
    return 0.0 if prec + rec == 0 else 2 * prec * rec / (prec + rec)


def boundary_band(y: Any, r: int) -> Any:
    """1 where a pixel of the (B, 1, H, W) 0/1 mask tensor ``y`` is within ``r`` px (square) of
    the mask's edge (on either side), else 0."""
    import torch.nn.functional as F

    k = 2 * r + 1
    grown = F.max_pool2d(y, k, stride=1, padding=r)
    shrunk = -F.max_pool2d(-y, k, stride=1, padding=r)
    return grown - shrunk


def has_bodies_behind(spec_json: str) -> bool:
    """Whether a scene spec has another body (not a wall or floor) behind its target."""
    import json

    clutter = json.loads(spec_json).get("clutter") or []
    return any(str(c.get("kind", "")).lower() not in ("screen", "seabed") for c in clutter)


def train(cfg: SegmentConfig, out: pathlib.Path) -> dict[str, Any]:
    import torch
    import torch.nn.functional as F

    from uwcore.imagenets import make_unet

    m = 2 ** (cfg.levels - 1)
    if cfg.stereo and (cfg.flip or abs(cfg.rotate_deg) > 3.0):
        raise ValueError(
            f"--stereo with --rotate-deg {cfg.rotate_deg} and flips {cfg.flip}: rotation tilts "
            "the epipolar lines and a flip makes disparities negative; give --rotate-deg 3 or "
            "less and --no-flip"
        )
    if cfg.boundary_px < 1:
        raise ValueError(f"--boundary-px {cfg.boundary_px}: at least 1")
    if cfg.crop[0] % m or cfg.crop[1] % m:
        raise ValueError(
            f"--crop {cfg.crop}: both sides must be multiples of {m} for {cfg.levels} levels"
        )
    tseeds, vseeds = seeds_of(cfg)
    im.prepare_run(SegmentConfig, cfg, out)
    torch.set_num_threads(cfg.threads)
    cache = pathlib.Path(cfg.data_cache) if cfg.data_cache else out / "data"
    sc = im.scene_config(
        "segmentation",
        cfg.size,
        None if cfg.clutter < 0 else cfg.clutter,
        None if cfg.bubble_weights == SegmentConfig.bubble_weights else cfg.bubble_weights,
    )
    tset = im.render_set("train", tseeds, sc, cache, "segment", with_right=cfg.stereo, part=200)
    vset = im.render_set("validation", vseeds, sc, cache, "segment", with_right=cfg.stereo)
    vh, vw = vset.images.shape[1:3]
    if vh % m or vw % m:
        raise ValueError(f"validation renders {vw}x{vh} are not multiples of {m}")
    torch.manual_seed(cfg.seed)
    model = make_unet(cfg.levels, cfg.base, cfg.cap, in_channels=cfg.in_channels)
    if cfg.init and not (out / "last.pt").is_file():
        state = torch.load(
            pathlib.Path(cfg.init) / "last.pt", map_location="cpu", weights_only=False
        )
        model.load_state_dict(state["model"], strict=True)
        im.say(f"initialised from {cfg.init} (step {state['step']})")
    # Kept as uint8 and encoded per batch (a large stereo set would not fit as float32).
    left_u8, right_u8 = tset.images, tset.right
    y_all = torch.from_numpy(tset.masks[:, None].astype(np.float32))
    kinds = np.array(vset.kinds())
    fh = np.isin(kinds, ["fish", "head"])
    much = np.isin(np.array(vset.bubbles()), ["much-near", "much-far"])
    behind = np.array([has_bodies_behind(s) for s in vset.specs])

    def step_fn(step: int) -> tuple[Any, dict[str, float]]:
        rng = np.random.default_rng([cfg.seed, step])
        ii = rng.integers(0, len(tset), cfg.batch_size)
        idx = torch.from_numpy(ii)
        x0 = torch.from_numpy(encode_views(left_u8[ii], None if right_u8 is None else right_u8[ii]))
        x, y = im.augment_batch(
            rng,
            [x0, y_all[idx]],
            ["bilinear", "bilinear"],
            cfg.crop,
            cfg.rotate_deg,
            cfg.scale,
            flip=cfg.flip,
        )
        if cfg.stereo:
            # The same photometric change for both views (one camera model, one water).
            left, gain, off = im.photometric(rng, x[:, :3], cfg.color)
            x = torch.cat([left, im.apply_photometric(x[:, 3:], gain, off)], 1)
        else:
            x, _, _ = im.photometric(rng, x, cfg.color)
        y = (y > 0.5).float()
        logits = model(x)
        if cfg.boundary_weight > 0:
            wpx = 1.0 + cfg.boundary_weight * boundary_band(y, cfg.boundary_px)[:, 0]
            ce_px = F.cross_entropy(logits, y[:, 0].long(), reduction="none")
            ce = (ce_px * wpx).sum() / wpx.sum()
        else:
            ce = F.cross_entropy(logits, y[:, 0].long())
        p = torch.softmax(logits, 1)[:, 1:2]
        inter = (p * y).sum((1, 2, 3))
        dice = 1 - (2 * inter + 1) / (p.sum((1, 2, 3)) + y.sum((1, 2, 3)) + 1)
        loss = ce + cfg.dice_weight * dice.mean()
        return loss, {"train_ce": float(ce.item())}

    def evaluate() -> dict[str, float]:
        prob = predict(model, vset.images, right_u8=vset.right)
        ious = np.array([iou(p > 0.5, t) for p, t in zip(prob, vset.masks)])
        bfs = np.array([boundary_f(p > 0.5, t) for p, t in zip(prob, vset.masks)])

        def part(v: np.ndarray, sel: np.ndarray) -> float:
            return float(v[sel].mean()) if sel.any() else float("nan")

        return {
            "val_iou": float(ious.mean()),
            "val_iou_fish_head": part(ious, fh),
            "val_iou_min": float(ious.min()),
            "val_iou_much": part(ious, much),
            "val_iou_behind": part(ious, behind),
            "val_bf": float(bfs.mean()),
        }

    t0 = time.monotonic()
    res = im.train_loop(
        cfg,
        out,
        model,
        step_fn,
        evaluate,
        f"unet-{cfg.levels}{'-stereo' if cfg.stereo else ''} ({out.name})",
        [
            ["train_loss", "train_ce"],
            ["val_iou", "val_iou_fish_head", "val_iou_min", "val_iou_much", "val_iou_behind"],
            ["val_bf"],
        ],
    )
    model.eval()
    with torch.no_grad():
        metrics = evaluate()
    exp = make_unet(cfg.levels, cfg.base, cfg.cap, softmax=True, in_channels=cfg.in_channels)
    exp.load_state_dict(model.state_dict())
    parity = im.export_image_net(
        exp, out / "export", "model.onnx", (vw, vh), "probabilities", channels=cfg.in_channels
    )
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
    view = (
        "(1, 6, H, W) = [left RGB, right RGB] / 255 - 0.5 of the rectified pair (the stereo cue)"
        if cfg.stereo
        else "(1, 3, H, W) = RGB / 255 - 0.5 of the rectified left or right view"
    )
    notes = (
        f"Input `image` {view}; output `probabilities` (1, 2, H, W), softmax, channel 1 = target."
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
