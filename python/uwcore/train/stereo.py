"""``python -m uwcore.train stereo``: trains a learned stereo matching cost on simulator renders.

Networks (``uwcore.nets``): ``mc-cnn-fast`` (Zbontar & LeCun's fast architecture, 9x9 patches,
the paper's baseline), ``ms-cnn-lin`` (multi-scale, L2-normalised features, dot product) and
``ms-cnn-fcn`` (multi-scale, raw features, a 1x1-conv head on ``cat(left, right)``; 18x18
patches). One module holds the features and the head (one ``state_dict``); the patch form trains,
the whole-image form (same keys, strict load) is exported to ONNX.

A run:

1. renders one training pool (``--train-scenes`` random scenes of the ``train`` split, rendered
   once) and the validation sets (``validation`` split: scenes without bubbles and scenes with
   every bubble preset; fixed triplets, optionally cached in ``--val-cache``). Every seed is
   checked with ``uwcore.split_of_seed``: evaluation seeds (the suite's) are refused;
2. draws a fresh batch of MC-CNN triplets every step (``StereoSet.sample_triplets`` with a seed
   made from the step number, so a resumed run draws what an uninterrupted one would) with
   ``uwcore.Augment`` (rotation, scale, brightness/contrast), and minimises the hinge loss
   ``max(0, m - s+ + s-)`` (m = 0.2) with Adam (cosine learning-rate decay);
3. measures the validation patch accuracy (``s+ > s-``) every epoch, next to chance (0.5) and
   normalised cross-correlation of the same patches (9x9 and 18x18);
4. exports ``features.onnx`` (+ ``head.onnx`` for ms-cnn-fcn: input ``(1, 2C, H, W)``, 1x1 convs),
   checks them against PyTorch with ONNX Runtime and checks that only operators ``uw-gpu``
   loads are used; ``--ship NAME`` copies them to ``models/NAME/`` with a model card.

Transfer (the paper's bubble step): ``--init RUN_DIR`` starts from another run's weights (fresh
optimiser; give a lower ``--lr``, other ``--train-start`` seeds and ``--bubbles all``).

Input convention of the shipped networks: grey = ITU-R BT.709 luma / 255 of the rectified image,
then zero mean and unit variance over the image (``StereoSet(normalize="image")``).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import pathlib
import shutil
import signal
import sys
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uwcore.train.checkpoint import Checkpointer
from uwcore.train.cli import Command
from uwcore.train.config import (
    add_config_arguments,
    config_dict,
    config_from_args,
    differences,
    load_config,
    print_config,
    save_config,
)
from uwcore.train.config import command_line as shared_command_line
from uwcore.train.log import MetricsLog, plot_curves
from uwcore.train.model_card import ModelCard, write_model_card
from uwcore.train.progress import Progress
from uwcore.train.seeds import seed_everything

NETS = ("mc-cnn-fast", "ms-cnn-lin", "ms-cnn-fcn")
#: Training patch size of each network with the default 4 layers (the multi-scale nets see 18x18:
#: a 9x9 centre crop and the 2x-pooled whole patch); other depths: :func:`patch_size`.
PATCH = {"mc-cnn-fast": 9, "ms-cnn-lin": 18, "ms-cnn-fcn": 18}
BUBBLE_PRESETS = ("little-near", "little-far", "much-near", "much-far")
#: Validation triplets are 18x18 (the mc-cnn-fast one uses the 9x9 centre), so every network of
#: the default depth is scored on the same triplets; deeper nets need larger patches
#: (:func:`val_patch`), drawn with the same seed.
VAL_PATCH = 18


def patch_size(cfg: StereoConfig) -> int:
    """The patch a network of ``cfg.layers`` valid 3x3 convs sees: ``2 L + 1`` for
    mc-cnn-fast, twice that for the multi-scale nets (the high branch's centre crop is half the
    patch, the low branch sees the 2x-pooled whole patch)."""
    one = 2 * cfg.layers + 1
    return one if cfg.net == "mc-cnn-fast" else 2 * one


def val_patch(cfg: StereoConfig) -> int:
    """Side of the validation triplets: 18, or the network's patch when larger."""
    return max(VAL_PATCH, patch_size(cfg))


def centre(size: int, within: int) -> slice:
    """The ``size``-patch inside a ``within``-patch with the same centre pixel (a patch of side
    P covers offsets ``-(P-1)//2 .. P//2``)."""
    a = (within - 1) // 2 - (size - 1) // 2
    return slice(a, a + size)


VAL_TRIPLET_SEED = 777
#: Operators the uw-gpu loader handles that our exports may use (crates/uw-gpu/src/net.rs).
UW_GPU_OPS = frozenset(
    {
        "Conv",
        "BatchNormalization",
        "Relu",
        "Pad",
        "MaxPool",
        "Concat",
        "LpNormalization",
        "Constant",
    }
    # The segmentation U-Net and the restoration net: ``F.avg_pool2d(x, k)``, ``torch.softmax(x, 1)``,
    # ``torch.sigmoid``, ``a + b`` and ``a * b`` of two computed values (a residual, a gate times a
    # fill), ``F.interpolate(scale_factor=k)``.
    | {"AveragePool", "Softmax", "Sigmoid", "Add", "Mul", "Resize"}
)
#: Fields that may change when a run is resumed (they do not change what is trained: a cached
#: scene is bit-identical to a rendered one).
RESUMABLE_CHANGES = frozenset({"threads", "log_every", "val_cache", "max_minutes", "cache"})
#: Version of the training-scene cache key (bump with the render settings it covers).
CACHE_KEY_VERSION = 1


@dataclass
class StereoConfig:
    """One stereo training run (flags: ``--net``, ``--train-scenes``, ...)."""

    net: str = field(
        default="ms-cnn-fcn", metadata={"help": "mc-cnn-fast | ms-cnn-lin | ms-cnn-fcn"}
    )
    channels: int = field(default=64, metadata={"help": "channels of every conv (per branch)"})
    layers: int = field(default=4, metadata={"help": "conv layers (per branch)"})
    head_hidden: int = field(default=64, metadata={"help": "ms-cnn-fcn head: hidden channels"})
    head_layers: int = field(default=2, metadata={"help": "ms-cnn-fcn head: 1x1 conv layers"})
    head_init: str = field(
        default="random",
        metadata={
            "help": "ms-cnn-fcn head start: random | diff (hidden units in +/- pairs on left - right: an L1 distance of random projections)"
        },
    )
    init: str = field(
        default="", metadata={"help": "run folder whose last weights start this run (transfer)"}
    )
    bubbles: str = field(
        default="none",
        metadata={
            "help": "training scenes: none (no bubbles) | all (the four presets) | mixed (none and the presets)"
        },
    )
    bubble_weights: str = field(
        default="",
        metadata={
            "help": "training scenes' preset weights 'much-far=0.25,...' (instead of --bubbles' equal weights)"
        },
    )
    train_start: int = field(
        default=0, metadata={"help": "first training seed, as an index into the train split"}
    )
    train_scenes: int = field(
        default=32, metadata={"help": "training scenes (rendered once per run)"}
    )
    train_seeds: str = field(
        default="",
        metadata={
            "help": "explicit training seeds 'a,b,c' or 'a..b' (instead of --train-start/--train-scenes)"
        },
    )
    cache: str = field(
        default="",
        metadata={
            "help": "folder keeping the rendered training scenes (one subfolder per render settings, keyed by them; seeds already there are read back bit-identical); '': render every run"
        },
    )
    val_start: int = field(
        default=0, metadata={"help": "first validation seed, as an index into the validation split"}
    )
    val_scenes: int = field(
        default=12, metadata={"help": "validation scenes per condition (no bubbles; bubbles)"}
    )
    val_seeds: str = field(
        default="",
        metadata={"help": "explicit validation seeds (instead of --val-start/--val-scenes)"},
    )
    val_triplets: int = field(default=4000, metadata={"help": "validation triplets per condition"})
    val_cache: str = field(
        default="", metadata={"help": "folder caching the validation triplets (shared by runs)"}
    )
    size: tuple[int, int] = field(default=(320, 240), metadata={"help": "render size W H"})
    supersample: int = field(default=1, metadata={"help": "render supersampling"})
    pattern_on: float = field(
        default=0.7, metadata={"help": "fraction of scenes with the projected pattern"}
    )
    epochs: int = 10
    steps_per_epoch: int = 300
    batch_size: int = 128
    lr: float = field(
        default=1e-3,
        metadata={
            "help": "Adam learning rate (linear warm-up over --warmup-steps, then cosine decay to lr_final_frac * lr at the last planned step)"
        },
    )
    lr_final_frac: float = 0.05
    warmup_steps: int = field(
        default=0, metadata={"help": "steps of linear learning-rate warm-up from lr / warmup_steps"}
    )
    weight_decay: float = 0.0
    margin: float = field(default=0.2, metadata={"help": "hinge loss margin m"})
    augment: bool = field(default=True, metadata={"help": "uwcore.Augment on training triplets"})
    rotate_deg: float = 15.0
    scale_min: float = 0.8
    brightness: float = 0.5
    contrast: float = 1.2
    d_rotate_deg: float = 3.0
    d_brightness: float = 0.3
    d_contrast: float = 1.1
    neg_low: float = 1.5
    neg_high: float = 6.0
    pos_max: float = 0.5
    hard_negatives: int = field(
        default=1,
        metadata={
            "help": "hard-negative mining: draw k negatives per triplet (neg_low..neg_high px off, same warp) and train on the one the network scores highest; 1: no mining"
        },
    )
    hard_start: float = field(
        default=0.0,
        metadata={
            "help": "fraction of the planned steps trained on random negatives before mining starts"
        },
    )
    seed: int = 0
    threads: int = field(
        default=1,
        metadata={
            "help": "torch threads (1 is fastest on our 2 shared cores: 2 threads ran 3-9x slower under load)"
        },
    )
    log_every: int = 20
    max_minutes: float = field(
        default=0.0,
        metadata={"help": "stop (checkpoint, export) after this much training time; 0: no limit"},
    )


# ---------------------------------------------------------------------------------------- seeds


def parse_seeds(text: str) -> list[int]:
    """``'a,b,c'`` or ``'a..b'`` (inclusive) or a mix: ``'1000000..1000009,1000020'``."""
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        if ".." in part:
            a, b = part.split("..", 1)
            out += list(range(int(a), int(b) + 1))
        else:
            out.append(int(part))
    return out


def check_seeds(seeds: list[int], split: str) -> list[int]:
    """Every seed must belong to ``split`` (``uwcore.split_of_seed``); evaluation seeds and any
    other foreign seed raise ``ValueError`` naming the split they belong to."""
    import uwcore

    if not seeds:
        raise ValueError(f"no {split} seeds")
    for s in seeds:
        got = uwcore.split_of_seed(int(s))
        if got != split:
            if got == "evaluation":
                raise ValueError(
                    f"seed {s} is an evaluation seed (the suite's): never train or tune on it"
                )
            raise ValueError(f"seed {s} belongs to the {got} split, not {split}")
    return [int(s) for s in seeds]


def train_seeds(cfg: StereoConfig) -> list[int]:
    import uwcore

    s = (
        parse_seeds(cfg.train_seeds)
        if cfg.train_seeds
        else list(uwcore.split_seeds("train", cfg.train_start, cfg.train_scenes))
    )
    return check_seeds(s, "train")


def val_seeds(cfg: StereoConfig) -> list[int]:
    import uwcore

    s = (
        parse_seeds(cfg.val_seeds)
        if cfg.val_seeds
        else list(uwcore.split_seeds("validation", cfg.val_start, cfg.val_scenes))
    )
    return check_seeds(s, "validation")


def bubble_weights(kind: str) -> dict[str, float]:
    if kind == "none":
        return {"none": 1.0}
    if kind == "all":
        return {p: 1.0 for p in BUBBLE_PRESETS}
    if kind == "mixed":
        return {"none": 1.0, **{p: 1.0 for p in BUBBLE_PRESETS}}
    raise ValueError(f"--bubbles {kind!r}: use none, all or mixed")


def parse_weights(text: str) -> dict[str, float]:
    """``'little-near=1,much-far=0.25'`` -> weights (unknown presets raise ``ValueError``)."""
    out: dict[str, float] = {}
    for part in text.split(","):
        if part.strip():
            k, _, v = part.partition("=")
            k = k.strip()
            if k not in ("none", *BUBBLE_PRESETS):
                raise ValueError(
                    f"--bubble-weights: unknown preset {k!r} (none, {', '.join(BUBBLE_PRESETS)})"
                )
            out[k] = float(v)
    if not out or sum(out.values()) <= 0:
        raise ValueError(f"--bubble-weights {text!r}: no positive weight")
    return out


def scene_config(cfg: StereoConfig, bubbles: str, weights: str = "") -> Any:
    import uwcore

    w = parse_weights(weights) if weights else bubble_weights(bubbles)
    return uwcore.SceneConfig(
        size=(int(cfg.size[0]), int(cfg.size[1])),
        supersample=cfg.supersample,
        pattern_on=cfg.pattern_on,
        bubble_weights=w,
    )


def augment(cfg: StereoConfig) -> Any:
    import uwcore

    if not cfg.augment:
        return None
    return uwcore.Augment(
        rotate_deg=cfg.rotate_deg,
        scale=(cfg.scale_min, 1.0),
        brightness=cfg.brightness,
        contrast=cfg.contrast,
        d_rotate_deg=cfg.d_rotate_deg,
        d_brightness=cfg.d_brightness,
        d_contrast=cfg.d_contrast,
    )


def triplet_seed(cfg: StereoConfig, step: int) -> int:
    """The seed of step ``step``'s batch (a function of the run seed and the step only)."""
    return (cfg.seed + 1) * 1_000_000_007 + step


# ---------------------------------------------------------------------------------------- model


def build_model(cfg: StereoConfig, fcn: bool) -> Any:
    """Features + (ms-cnn-fcn) head in one module; ``fcn=False`` patch form, ``True`` whole-image
    form, with the same state_dict keys."""
    import torch

    from uwcore import nets

    if cfg.net not in NETS:
        raise ValueError(f"--net {cfg.net!r}: use one of {', '.join(NETS)}")

    class StereoNet(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            if cfg.net == "mc-cnn-fast":
                self.features = nets.make_mc_cnn_fast(cfg.channels, cfg.layers, 1, fcn=fcn)
                self.feature_channels = cfg.channels
            else:
                self.features = nets.make_ms_cnn(
                    cfg.channels, cfg.layers, 1, normalize=cfg.net == "ms-cnn-lin", fcn=fcn
                )
                self.feature_channels = 2 * cfg.channels
            self.head = (
                nets.make_fcn_head(self.feature_channels, cfg.head_hidden, cfg.head_layers)
                if cfg.net == "ms-cnn-fcn"
                else None
            )

        def score(self, fl: Any, fr: Any) -> Any:
            """Similarity per pixel (B, H, W): dot product or the head on cat(left, right)."""
            if self.head is None:
                return (fl * fr).sum(1)
            return self.head(torch.cat([fl, fr], 1))[:, 0]

        def forward(self, left: Any, pos: Any, neg: Any) -> tuple[Any, Any]:
            """Patch form: scores (B,) of the positive and the negative pairs (one feature pass
            over all 3B patches, so BatchNorm sees them together)."""
            b = left.shape[0]
            f = self.features(torch.cat([left, pos, neg], 0))
            fl, fp, fn = f[:b], f[b : 2 * b], f[2 * b :]
            return self.score(fl, fp).flatten(1).mean(1), self.score(fl, fn).flatten(1).mean(1)

    return StereoNet()


def diff_init_head(head: Any, seed: int) -> None:
    """Starts the head as a similarity: hidden units in pairs ``relu(A (l - r))``,
    ``relu(A (r - l))`` and a last layer averaging them with weight -1 (so the score is minus
    the L1 distance of ``k`` random projections of the two features). Later layers of a deeper
    head keep their random start."""
    import torch

    first, last = head[0], head[-1]
    hidden, two_c = first.weight.shape[:2]
    c, k = two_c // 2, hidden // 2
    g = torch.Generator().manual_seed(seed)
    a = torch.randn(k, c, generator=g) / math.sqrt(c)
    w = torch.zeros(hidden, two_c)
    w[:k, :c], w[:k, c:], w[k : 2 * k, :c], w[k : 2 * k, c:] = a, -a, -a, a
    with torch.no_grad():
        first.weight.copy_(w.view(hidden, two_c, 1, 1))
        first.bias.zero_()
        if len(head) == 3:
            last.weight.fill_(-1.0 / max(1, k))
            last.bias.zero_()


def hinge_loss(s_pos: Any, s_neg: Any, margin: float) -> Any:
    """``mean(max(0, m - s+ + s-))``."""
    import torch

    return torch.clamp(margin - s_pos + s_neg, min=0).mean()


def lr_at(cfg: StereoConfig, step: int) -> float:
    """The learning rate of step ``step`` (0-based): a pure function of the step and the
    planned total, so a resumed run follows the curve of an uninterrupted one. Linear warm-up
    over ``warmup_steps``, then cosine from ``lr`` to ``lr * lr_final_frac`` at the last step."""
    total = max(1, cfg.epochs * cfg.steps_per_epoch)
    w = max(0, min(cfg.warmup_steps, total - 1))
    if step < w:
        return cfg.lr * (step + 1) / w
    t = min(1.0, (step - w) / max(1, total - w))
    lo = cfg.lr * cfg.lr_final_frac
    return lo + 0.5 * (cfg.lr - lo) * (1 + math.cos(math.pi * t))


def mining_starts(cfg: StereoConfig) -> int:
    """The first step that mines hard negatives (``total + 1``: never)."""
    total = cfg.epochs * cfg.steps_per_epoch
    return math.ceil(cfg.hard_start * total) if cfg.hard_negatives > 1 else total + 1


def hardest_negatives(model: Any, left: Any, negatives: Any, k: int) -> tuple[Any, Any]:
    """Of the ``k`` negatives per triplet (``negatives`` ``(B*k, 1, P, P)``, triplet-major), the
    one the network scores highest against its reference (``left`` ``(B, 1, P, P)``), scored
    in evaluation mode without gradients (BatchNorm's running statistics; the model's mode is
    restored). Returns the picked patches ``(B, 1, P, P)`` and their index ``0..k`` per triplet."""
    import torch

    b = left.shape[0]
    was = model.training
    model.eval()
    with torch.no_grad():
        fl = model.features(left).repeat_interleave(k, 0)
        fn = model.features(negatives)
        s = model.score(fl, fn).flatten(1).mean(1).view(b, k)
        pick = s.argmax(1)
    model.train(was)
    return negatives[torch.arange(b) * k + pick], pick


def cache_dir(
    cfg: StereoConfig, bubbles: str, weights: str, split: str = "train"
) -> pathlib.Path | None:
    """The cache subfolder of the training scenes' render settings (``None`` without
    ``--cache``): a digest of the scene config, the rig and the normalisation; the folder's
    ``key.json`` (written and checked by ``uwcore.StereoSet(cache=)``) holds them in full."""
    if not cfg.cache:
        return None
    key = {
        "v": CACHE_KEY_VERSION,
        "scene": json.loads(scene_config(cfg, bubbles, weights).to_json()),
        "rig": "housing",
        "normalize": "image",
    }
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
    return pathlib.Path(cfg.cache) / f"{split}-{digest}"


# ----------------------------------------------------------------------------------- validation


def ncc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Normalised cross-correlation of patch pairs (N, 1, P, P) -> (N,)."""
    a = a.reshape(len(a), -1).astype(np.float64)
    b = b.reshape(len(b), -1).astype(np.float64)
    a = a - a.mean(1, keepdims=True)
    b = b - b.mean(1, keepdims=True)
    return (a * b).sum(1) / np.sqrt((a * a).sum(1) * (b * b).sum(1) + 1e-12)


def _val_key(cfg: StereoConfig, cond: str, seeds: list[int]) -> str:
    d = {
        "cond": cond,
        "seeds": seeds,
        "scene": json.loads(scene_config(cfg, cond).to_json()),
        "n": cfg.val_triplets,
        "neg": [cfg.neg_low, cfg.neg_high],
        "patch": val_patch(cfg),
        "seed": VAL_TRIPLET_SEED,
        "v": 1,
    }
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def validation_sets(cfg: StereoConfig, log: Any = print) -> dict[str, dict[str, Any]]:
    """The fixed validation triplets: ``none`` (scenes without bubbles) and ``bubbles`` (every
    preset), each ``{"left", "positive", "negative", "preset"}`` (18x18 patches; ``preset`` per
    triplet), rendered from validation seeds (cached in ``cfg.val_cache`` when set)."""
    import uwcore

    seeds = val_seeds(cfg)
    out: dict[str, dict[str, Any]] = {}
    for cond in ("none", "all"):
        name = "none" if cond == "none" else "bubbles"
        path = (
            pathlib.Path(cfg.val_cache) / f"val_{name}_{_val_key(cfg, cond, seeds)}.npz"
            if cfg.val_cache
            else None
        )
        if path is not None and path.is_file():
            z = np.load(path)
            out[name] = {k: z[k] for k in z.files}
            log(f"validation {name}: {len(out[name]['left'])} triplets from {path}")
            continue
        t0 = time.monotonic()
        vs = uwcore.StereoSet("validation", seeds, config=scene_config(cfg, cond))
        presets = [json.loads(vs.pair(i).spec_json)["bubbles"] for i in range(len(vs))]
        t = vs.sample_triplets(
            cfg.val_triplets,
            seed=VAL_TRIPLET_SEED,
            patch_size=val_patch(cfg),
            neg_low=cfg.neg_low,
            neg_high=cfg.neg_high,
            pos_max=0.0,
        )
        d = {
            "left": t.left,
            "positive": t.positive,
            "negative": t.negative,
            "preset": np.array([presets[int(s)] for s in t.scene]),
            "seed": np.array([seeds[int(s)] for s in t.scene]),
        }
        log(
            f"validation {name}: rendered {len(seeds)} scenes in {time.monotonic() - t0:.0f} s, {len(t)} triplets"
        )
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(".tmp.npz")
            np.savez_compressed(tmp, **d)  # type: ignore[arg-type]
            tmp.replace(path)
        out[name] = d
    return out


def reference_accuracies(val: dict[str, dict[str, Any]]) -> dict[str, float]:
    """Chance and NCC (9x9 centre, 18x18) on the validation triplets."""
    m: dict[str, float] = {"chance": 0.5}
    for name, d in val.items():
        within = d["left"].shape[-1]
        for tag, sl in (("ncc9", centre(9, within)), ("ncc18", centre(18, within))):
            a, p, n = (d[k][:, :, sl, sl] for k in ("left", "positive", "negative"))
            m[f"val_{tag}_{name}"] = float((ncc(a, p) > ncc(a, n)).mean())
    return m


def evaluate(
    model: Any, cfg: StereoConfig, val: dict[str, dict[str, Any]], chunk: int = 1000
) -> dict[str, float]:
    """Patch accuracy (``s+ > s-``) and hinge loss of the model on every validation set, and per
    bubble preset."""
    import torch

    crop = centre(patch_size(cfg), next(iter(val.values()))["left"].shape[-1])
    was = model.training
    model.eval()
    m: dict[str, float] = {}
    with torch.no_grad():
        for name, d in val.items():
            sp_all, sn_all = [], []
            for i in range(0, len(d["left"]), chunk):
                a, p, n = (
                    torch.from_numpy(np.ascontiguousarray(d[k][i : i + chunk, :, crop, crop]))
                    for k in ("left", "positive", "negative")
                )
                sp, sn = model(a, p, n)
                sp_all.append(sp)
                sn_all.append(sn)
            sp, sn = torch.cat(sp_all), torch.cat(sn_all)
            ok = (sp > sn).numpy()
            m[f"val_acc_{name}"] = float(ok.mean())
            m[f"val_loss_{name}"] = float(hinge_loss(sp, sn, cfg.margin))
            if name == "bubbles":
                for pr in BUBBLE_PRESETS:
                    sel = d["preset"] == pr
                    if sel.any():
                        m[f"val_acc_{pr}"] = float(ok[sel].mean())
    model.train(was)
    return m


VALIDATION_CURVE = "validation.png"


def plot_validation(
    log: MetricsLog, refs: dict[str, float], path: pathlib.Path, title: str = ""
) -> pathlib.Path:
    """The validation patch accuracy against the step (no bubbles; every preset), with the
    references of the same triplets: 18x18 NCC and the goal 18x18 NCC + 2 points (dashed and
    dotted, one colour per condition)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    for name, colour in (("none", "tab:blue"), ("bubbles", "tab:orange")):
        xs, ys = log.series(f"val_acc_{name}")
        ax.plot(
            xs,
            ys,
            color=colour,
            label=f"val. accuracy, {name}",
            marker="." if len(xs) < 30 else None,
        )
        ref = refs.get(f"val_ncc18_{name}")
        if ref is not None:
            ax.axhline(ref, color=colour, ls="--", lw=0.8, label=f"18x18 NCC, {name} ({ref:.3f})")
            ax.axhline(
                ref + 0.02, color=colour, ls=":", lw=0.8, label=f"goal, {name} ({ref + 0.02:.3f})"
            )
    ax.set_xlabel("step")
    ax.set_ylabel("patch accuracy")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------------------- export


def check_uw_gpu_ops(path: str | pathlib.Path, head: bool = False) -> list[str]:
    """Raises ``AssertionError`` unless the file uses only what ``uw-gpu`` loads: Conv,
    BatchNormalization (inference mode), Relu, Pad (edge or constant, constant pads), MaxPool,
    Concat, LpNormalization, and for the segmentation / restoration nets AveragePool (no pads,
    ``ceil_mode=0``), Softmax over channels (axis 1), Sigmoid, Add of two computed values and
    Resize by a constant integer scale (and Constant feeding them); a head only 1x1, stride-1,
    unpadded Conv and Relu. Returns the sorted operator names."""
    import onnx

    m = onnx.load(str(path))
    g = m.graph
    consts = {i.name for i in g.initializer} | {
        o for n in g.node if n.op_type == "Constant" for o in n.output
    }
    ops = sorted({n.op_type for n in g.node})
    allowed = {"Conv", "Relu", "Constant"} if head else UW_GPU_OPS
    bad = sorted(set(ops) - allowed)
    if bad:
        raise AssertionError(
            f"{path}: operators {bad} are not loaded by uw-gpu{' heads' if head else ''} (allowed: {sorted(allowed)})"
        )
    data_inputs = [i for i in g.input if i.name not in consts]
    if len(data_inputs) != 1 or len(g.output) != 1:
        raise AssertionError(f"{path}: needs one image input and one output")
    for n in g.node:
        attrs = {a.name: onnx.helper.get_attribute_value(a) for a in n.attribute}
        if n.op_type == "Pad":
            mode = attrs.get("mode", b"constant")
            mode = mode.decode() if isinstance(mode, bytes) else mode
            if (
                mode not in ("edge", "constant")
                or len(n.input) < 2
                or n.input[1] not in consts
                or (len(n.input) > 3 and n.input[3])
            ):
                raise AssertionError(
                    f"{path}: Pad {n.name}: mode {mode}, pads must be a constant over all axes"
                )
        if n.op_type == "AveragePool" and (
            any(attrs.get("pads", [0])) or attrs.get("ceil_mode", 0) != 0
        ):
            raise AssertionError(f"{path}: AveragePool {n.name}: pads and ceil_mode must be 0")
        if n.op_type == "Softmax" and attrs.get("axis", -1) not in (1, -3):
            raise AssertionError(f"{path}: Softmax {n.name}: only over channels (axis 1)")
        if n.op_type in ("Add", "Mul") and any(i in consts for i in n.input):
            raise AssertionError(
                f"{path}: {n.op_type} {n.name}: only two computed values (no constant)"
            )
        if n.op_type == "Resize" and (len(n.input) < 3 or n.input[2] not in consts):
            raise AssertionError(
                f"{path}: Resize {n.name}: scales must be a constant (scale_factor=, not size=)"
            )
        if n.op_type == "BatchNormalization" and (
            attrs.get("training_mode", 0) != 0 or any(o for o in n.output[1:])
        ):
            raise AssertionError(f"{path}: BatchNormalization {n.name} in training mode")
        if n.op_type == "Conv" and head:
            w = next(i for i in g.initializer if i.name == n.input[1])
            if (
                list(w.dims[2:]) != [1, 1]
                or any(attrs.get("pads", [0]))
                or any(s != 1 for s in attrs.get("strides", [1]))
            ):
                raise AssertionError(f"{path}: head Conv {n.name} is not 1x1, unpadded, stride 1")
    return ops


def export_model(
    patch_model: Any, cfg: StereoConfig, out_dir: pathlib.Path, size: tuple[int, int] = (40, 48)
) -> dict[str, Any]:
    """Exports ``features.onnx`` (and ``head.onnx``) of the whole-image form into ``out_dir``;
    checks parity with ONNX Runtime and the operator set. Returns the parity numbers."""

    whole = build_model(cfg, fcn=True)
    whole.load_state_dict(patch_model.state_dict(), strict=True)
    whole.eval()
    out_dir.mkdir(parents=True, exist_ok=True)
    res: dict[str, Any] = {}
    with warnings.catch_warnings():
        # The legacy exporter is deliberate (it keeps our symbolics): silence its deprecation
        # notice and its constant-folding advice (the model is in eval mode).
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", UserWarning)
        res.update(_export(whole, cfg, out_dir, size))
    return res


def _export(
    whole: Any, cfg: StereoConfig, out_dir: pathlib.Path, size: tuple[int, int]
) -> dict[str, Any]:
    import torch

    from uwcore.train.export import check_onnx, export_onnx

    g = torch.Generator().manual_seed(1234)
    img = torch.randn(1, 1, size[1], size[0], generator=g)
    res: dict[str, Any] = {}
    fpath = export_onnx(
        whole.features,
        img,
        out_dir / "features.onnx",
        input_names=("image",),
        output_names=("features",),
    )
    res["features_max_abs_diff"] = check_onnx(fpath, whole.features, img, atol=1e-4, rtol=1e-3)
    res["features_ops"] = check_uw_gpu_ops(fpath)
    # A second size: the height and width are dynamic.
    img2 = torch.randn(1, 1, size[1] + 13, size[0] + 7, generator=g)
    res["features_max_abs_diff"] = max(
        res["features_max_abs_diff"], check_onnx(fpath, whole.features, img2, atol=1e-4, rtol=1e-3)
    )
    if whole.head is not None:
        with torch.no_grad():
            f = whole.features(img)
            pair = torch.cat([f, torch.roll(f, 3, dims=3)], 1)
        hpath = export_onnx(
            whole.head,
            pair,
            out_dir / "head.onnx",
            input_names=("features",),
            output_names=("score",),
        )
        res["head_max_abs_diff"] = check_onnx(hpath, whole.head, pair, atol=1e-4, rtol=1e-3)
        res["head_ops"] = check_uw_gpu_ops(hpath, head=True)
    return res


# ------------------------------------------------------------------------------------------ run


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _load_init(cfg: StereoConfig, model: Any, tseeds: list[int]) -> dict[str, Any]:
    """Loads the last weights of the run ``cfg.init`` (same network) into ``model``; refuses a
    base run that trained on any of this run's training seeds. Returns the base's description."""
    import torch

    base = load_config(StereoConfig, pathlib.Path(cfg.init))
    for k in (
        "net",
        "channels",
        "layers",
        "head_hidden",
        "head_layers",
    ):  # head_init: overwritten by the weights
        if getattr(base, k) != getattr(cfg, k):
            raise ValueError(
                f"--init {cfg.init}: its {k} is {getattr(base, k)!r}, this run's {getattr(cfg, k)!r}"
            )
    overlap = sorted(set(train_seeds(base)) & set(tseeds))
    if overlap:
        raise ValueError(
            f"--init {cfg.init}: trained on {len(overlap)} of this run's training seeds (e.g. {overlap[0]}); pick another --train-start"
        )
    state = Checkpointer(cfg.init).load()
    if state is None:
        raise ValueError(f"--init {cfg.init}: no checkpoint there")
    model.load_state_dict(state["model"], strict=True)
    _ = torch
    summ = pathlib.Path(cfg.init) / "summary.json"
    info = json.loads(summ.read_text()) if summ.is_file() else {}
    return {
        "run": str(cfg.init),
        "step": int(state["step"]),
        "train_seeds": _describe(train_seeds(base), "train"),
        "bubbles": base.bubbles,
        "summary": info,
    }


def _describe(seeds: list[int], split: str) -> dict[str, Any]:
    s = sorted(seeds)
    contiguous = s == list(range(s[0], s[-1] + 1))
    return {
        "split": split,
        "count": len(s),
        "first": s[0],
        "last": s[-1],
        **({} if contiguous else {"seeds": s}),
    }


def train(
    cfg: StereoConfig, out: pathlib.Path, export_only: bool = False, use_best: bool = False
) -> dict[str, Any]:
    """Trains (or resumes) the run in ``out``; exports (the last weights, or with ``use_best``
    those of the best validation check); returns the summary (also written to
    ``out/summary.json``)."""
    import torch

    import uwcore

    torch.set_num_threads(cfg.threads)
    if cfg.net not in NETS:
        raise ValueError(f"--net {cfg.net!r}: use one of {', '.join(NETS)}")
    scene_config(cfg, cfg.bubbles, cfg.bubble_weights)  # bad bubble options fail before any work
    if cfg.head_init not in ("random", "diff"):
        raise ValueError(f"--head-init {cfg.head_init!r}: use random or diff")
    if not 1 <= cfg.hard_negatives <= 64:
        raise ValueError(f"--hard-negatives {cfg.hard_negatives}: use 1 (no mining) .. 64")
    if not 0.0 <= cfg.hard_start <= 1.0:
        raise ValueError(f"--hard-start {cfg.hard_start}: a fraction of the planned steps, 0..1")
    if cfg.warmup_steps < 0:
        raise ValueError(f"--warmup-steps {cfg.warmup_steps}: must be >= 0")
    tseeds, vseeds = train_seeds(cfg), val_seeds(cfg)  # refuse foreign seeds before any work
    if set(tseeds) & set(vseeds):
        raise ValueError("training and validation seeds overlap")
    ck = Checkpointer(out)
    if (out / "config.json").is_file():
        old = load_config(StereoConfig, out)
        diff = {k: v for k, v in differences(old, cfg).items() if k not in RESUMABLE_CHANGES}
        if diff:
            raise ValueError(
                f"{out}: holds a run with other settings {diff} (old, new); pick another --out"
            )
    save_config(cfg, out)
    print_config(cfg)
    rec = seed_everything(cfg.seed)
    torch.set_num_threads(cfg.threads)
    model = build_model(cfg, fcn=False)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    log = MetricsLog(out)
    state = ck.load()
    step, wall, render_s, cpu_s = 0, 0.0, 0.0, 0.0
    best: dict[str, Any] = {}
    init_info: dict[str, Any] | None = None
    if state is not None:
        model.load_state_dict(state["model"], strict=True)
        opt.load_state_dict(state["optimizer"])
        step, wall, render_s = (
            int(state["step"]),
            float(state["wall_s"]),
            float(state.get("render_s", 0.0)),
        )
        cpu_s = float(state.get("cpu_s", 0.0))
        best = json.loads(state.get("best_json") or "{}")
        init_info = state.get("init_info_json") and json.loads(state["init_info_json"])
        ck.restore_rng(state)
        log.truncate(step)
        _say(f"resumed {out} at step {step}")
    elif cfg.init:
        init_info = _load_init(cfg, model, tseeds)
        _say(f"initialised from {cfg.init} (step {init_info['step']})")
    elif cfg.head_init == "diff" and model.head is not None:
        diff_init_head(model.head, cfg.seed)
    elif export_only:
        raise ValueError(f"{out}: no checkpoint to export")
    total = cfg.epochs * cfg.steps_per_epoch

    t0 = time.monotonic()
    val = validation_sets(cfg, log=_say)
    refs = reference_accuracies(val)
    _say("references: " + json.dumps(refs))
    val_render_s = time.monotonic() - t0

    stop = {"flag": False}

    def _stop(signum: int, frame: Any) -> None:
        stop["flag"] = True

    old_handlers = [signal.signal(s, _stop) for s in (signal.SIGTERM, signal.SIGINT)]

    def save() -> None:
        ck.save(
            {
                "step": step,
                "model": model.state_dict(),
                "optimizer": opt.state_dict(),
                "wall_s": wall,
                "render_s": render_s,
                "cpu_s": cpu_s,
                "best_json": json.dumps(best),
                "init_info_json": json.dumps(init_info) if init_info else "",
            }
        )

    def keep_best(m: dict[str, float]) -> None:
        """``best.pt``: the weights of the validation check with the highest mean of the two
        conditions' patch accuracies (model selection on validation seeds only)."""
        score = 0.5 * (m["val_acc_none"] + m["val_acc_bubbles"])
        if best and score <= best["score"]:
            return
        best.clear()
        best.update(
            {
                "step": step,
                "score": score,
                "val_acc_none": m["val_acc_none"],
                "val_acc_bubbles": m["val_acc_bubbles"],
            }
        )
        tmp = out / "best.pt.tmp"
        torch.save({"step": step, "model": model.state_dict(), "best": dict(best)}, tmp)
        tmp.replace(out / "best.pt")

    cache_info: dict[str, Any] | None = None

    try:
        if step < total and not export_only:
            t1, c1 = time.monotonic(), time.process_time()
            cdir = cache_dir(cfg, cfg.bubbles, cfg.bubble_weights)
            tset = uwcore.StereoSet(
                "train",
                tseeds,
                config=scene_config(cfg, cfg.bubbles, cfg.bubble_weights),
                cache=cdir,
            )
            r = time.monotonic() - t1
            render_s += r
            cpu_s += time.process_time() - c1
            if cdir is not None:
                cache_info = {"dir": str(cdir), **(tset.cache_stats or {})}
                _say(
                    f"training pool: {len(tseeds)} scenes ({cfg.bubbles} bubbles) in {r:.0f} s from {cdir}: {cache_info}"
                )
            else:
                _say(
                    f"training pool: {len(tseeds)} scenes ({cfg.bubbles} bubbles) rendered in {r:.0f} s"
                )
            aug = augment(cfg)
            p = patch_size(cfg)
            model.train()
            run_t0, run_wall0, run_cpu0 = time.monotonic(), wall, time.process_time() - cpu_s
            acc_loss, acc_ok, acc_n, acc_off = 0.0, 0.0, 0, 0.0
            mine_from = mining_starts(cfg)
            with Progress(total, f"{cfg.net}", start=step, log_every_s=15.0) as bar:
                while step < total:
                    k = cfg.hard_negatives if step >= mine_from else 1
                    b = tset.sample_triplets(
                        cfg.batch_size,
                        seed=triplet_seed(cfg, step),
                        patch_size=p,
                        neg_low=cfg.neg_low,
                        neg_high=cfg.neg_high,
                        pos_max=cfg.pos_max,
                        augment=aug,
                        negatives=k,
                    )
                    left, neg = torch.from_numpy(b.left), torch.from_numpy(b.negative)
                    offs = torch.from_numpy(b.neg_offset)
                    if k > 1:
                        neg, pick = hardest_negatives(model, left, neg, k)
                        offs = offs[torch.arange(len(pick)) * k + pick]
                    for gp in opt.param_groups:
                        gp["lr"] = lr_at(cfg, step)
                    sp, sn = model(left, torch.from_numpy(b.positive), neg)
                    loss = hinge_loss(sp, sn, cfg.margin)
                    opt.zero_grad(set_to_none=True)
                    loss.backward()
                    opt.step()
                    step += 1
                    acc_loss += loss.item()
                    acc_ok += (sp > sn).float().mean().item()
                    acc_off += offs.abs().mean().item()
                    acc_n += 1
                    wall = run_wall0 + (time.monotonic() - run_t0)
                    cpu_s = time.process_time() - run_cpu0
                    if step % cfg.log_every == 0 or step == total:
                        log.append(
                            step,
                            train_loss=acc_loss / acc_n,
                            train_acc=acc_ok / acc_n,
                            lr=lr_at(cfg, step - 1),
                            neg_offset_px=acc_off / acc_n,
                            cpu_h=cpu_s / 3600,
                        )
                        bar.update(0, loss=acc_loss / acc_n, acc=acc_ok / acc_n)
                        acc_loss, acc_ok, acc_n, acc_off = 0.0, 0.0, 0, 0.0
                    bar.update(1)
                    over_time = cfg.max_minutes > 0 and wall >= 60 * cfg.max_minutes
                    if step % cfg.steps_per_epoch == 0 or step == total:
                        m = evaluate(model, cfg, val)
                        log.append(
                            step,
                            **{
                                k: v
                                for k, v in m.items()
                                if k.startswith("val_acc_none")
                                or k.startswith("val_acc_bubbles")
                                or k.startswith("val_loss")
                            },
                        )
                        bar.update(0, val_none=m["val_acc_none"], val_bub=m["val_acc_bubbles"])
                        keep_best(m)
                        save()
                        plot_curves(
                            log,
                            title=f"{cfg.net} ({out.name})",
                            groups=[
                                ["train_loss", "val_loss_none", "val_loss_bubbles"],
                                ["train_acc", "val_acc_none", "val_acc_bubbles"],
                                ["lr"],
                            ],
                        )
                        plot_validation(
                            log, refs, out / VALIDATION_CURVE, title=f"{cfg.net} ({out.name})"
                        )
                    if stop["flag"] or over_time:
                        # No validation row here: the log of a stopped and resumed run stays
                        # that of an uninterrupted one (validation at epoch ends only).
                        save()
                        _say(
                            f"stopped at step {step} ({'signal' if stop['flag'] else 'time limit'}); checkpoint saved"
                        )
                        break
    finally:
        for s, h in zip((signal.SIGTERM, signal.SIGINT), old_handlers):
            signal.signal(s, h)

    exported_step = step
    if use_best:
        if not (out / "best.pt").is_file():
            raise ValueError(f"{out}: no best.pt (it is written at every validation check)")
        model.load_state_dict(torch.load(out / "best.pt", weights_only=True)["model"], strict=True)
        exported_step = int(best["step"])
        _say(
            f"exporting the best validation check (step {exported_step}) instead of the last (step {step})"
        )
    metrics = evaluate(model, cfg, val)
    parity = export_model(model, cfg, out / "export")
    curves = (
        plot_curves(
            log,
            title=f"{cfg.net} ({out.name})",
            groups=[
                ["train_loss", "val_loss_none", "val_loss_bubbles"],
                ["train_acc", "val_acc_none", "val_acc_bubbles"],
                ["lr"],
            ],
        )
        if log.rows
        else None
    )
    vcurve = (
        plot_validation(log, refs, out / VALIDATION_CURVE, title=f"{cfg.net} ({out.name})")
        if log.series("val_acc_none")[0]
        else None
    )
    summary = {
        "net": cfg.net,
        "step": step,
        "total_steps": total,
        "finished": step >= total,
        "epochs": step / cfg.steps_per_epoch,
        "wall_s": wall,
        "cpu_s": cpu_s,
        "train_render_s": render_s,
        "val_render_s": val_render_s,
        "cache": cache_info,
        "best": best or None,
        "metrics": {**metrics, **refs},
        "parity": parity,
        "data": {
            "train": {
                **_describe(tseeds, "train"),
                "bubbles": cfg.bubbles,
                "bubble_weights": parse_weights(cfg.bubble_weights)
                if cfg.bubble_weights
                else bubble_weights(cfg.bubbles),
            },
            "validation": {
                **_describe(vseeds, "validation"),
                "conditions": ["none", "all presets"],
            },
            "evaluation": "none used",
        },
        "init": init_info,
        "curves": str(curves) if curves else None,
        "validation_curve": str(vcurve) if vcurve else None,
        "exported_step": exported_step,
        "seeding": rec,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    _say(
        json.dumps(
            {k: summary[k] for k in ("net", "step", "epochs", "wall_s")}
            | {
                "metrics": summary["metrics"],
                "parity": {k: v for k, v in parity.items() if "diff" in k},
            }
        )
    )
    return summary


def prepare(cfg: StereoConfig) -> dict[str, Any]:
    """Renders (or finds) what a run needs before its first step, without training: the
    validation triplets (``--val-cache``) and the training scenes (``--cache``). Runs that
    share them can then start side by side without rendering the same scenes twice."""
    import uwcore

    if not cfg.cache:
        raise ValueError("--prepare-only needs --cache (where the training scenes are kept)")
    tseeds, vseeds = train_seeds(cfg), val_seeds(cfg)
    if set(tseeds) & set(vseeds):
        raise ValueError("training and validation seeds overlap")
    t0 = time.monotonic()
    val = validation_sets(cfg, log=_say)
    refs = reference_accuracies(val)
    cdir = cache_dir(cfg, cfg.bubbles, cfg.bubble_weights)
    tset = uwcore.StereoSet(
        "train", tseeds, config=scene_config(cfg, cfg.bubbles, cfg.bubble_weights), cache=cdir
    )
    info = {
        "cache": str(cdir),
        **(tset.cache_stats or {}),
        "scenes": len(tset),
        "seconds": round(time.monotonic() - t0, 1),
        "references": refs,
    }
    _say(json.dumps(info))
    return info


def repo_root() -> pathlib.Path:
    here = pathlib.Path(__file__).resolve()
    for p in here.parents:
        if (p / "Cargo.toml").is_file() and (p / "python").is_dir():
            return p
    return pathlib.Path.cwd()


def ship(
    cfg: StereoConfig,
    out: pathlib.Path,
    summary: dict[str, Any],
    name: str,
    command: str,
    models_dir: pathlib.Path,
    note: str = "",
) -> pathlib.Path:
    """Copies the exported files to ``models_dir/name/`` and writes ``MODEL_CARD.md`` /
    ``MODEL_CARD.card.json``."""
    from uwcore.train.export import sha256

    dest = models_dir / name
    dest.mkdir(parents=True, exist_ok=True)
    files = ["features.onnx"] + (["head.onnx"] if cfg.net == "ms-cnn-fcn" else [])
    for f in files:
        shutil.copyfile(out / "export" / f, dest / f)
    stale = dest / "head.onnx"
    if cfg.net != "ms-cnn-fcn" and stale.exists():
        stale.unlink()
    if summary.get("validation_curve"):
        shutil.copyfile(summary["validation_curve"], dest / VALIDATION_CURVE)
    data = dict(summary["data"])
    if summary.get("init"):
        data["train_init"] = {
            **summary["init"]["train_seeds"],
            "bubbles": summary["init"]["bubbles"],
            "note": f"the base weights ({summary['init']['run']}) trained on these",
        }
    m = summary["metrics"]
    metrics = {
        k: m[k]
        for k in sorted(m)
        if k.startswith("val_acc") or k.startswith("val_ncc") or k == "chance"
    }
    metrics.update({k: v for k, v in summary["parity"].items() if "diff" in k})
    head_note = (
        " `head.onnx` is the similarity head: input `features` (1, 2C, H, W) = cat(left features, right features shifted by the disparity), output `score` (1, 1, H, W), higher = more similar; 1x1 convs only (`MlpHead::from_network`)."
        if cfg.net == "ms-cnn-fcn"
        else " Similarity: dot product of the L2-normalised features."
    )
    notes = (
        f"Input `image` (1, 1, H, W): grey = BT.709 luma / 255 of the rectified image, then zero mean and unit variance over the image. Output `features` (1, C, H, W), C = {2 * cfg.channels if cfg.net != 'mc-cnn-fast' else cfg.channels}; every pixel's feature is the patch network's feature of the {patch_size(cfg)}x{patch_size(cfg)} patch around it ({cfg.layers} conv layers{' per branch' if cfg.net != 'mc-cnn-fast' else ''})."
        + head_note
        + f" Validation patch accuracy: fraction of {cfg.val_triplets} fixed validation triplets per condition (negative {cfg.neg_low}-{cfg.neg_high} px from the true match along the epipolar line) where the positive scores higher; `none` = scenes without bubbles, `bubbles` = every preset; references: chance 0.5 and NCC on the same 9x9 / 18x18 patches."
        f" Training renders: {cfg.size[0]}x{cfg.size[1]}, supersample {cfg.supersample}."
        + (
            ""
            if summary["finished"]
            else f" NOTE: stopped before the planned {summary['total_steps']} steps (at {summary['step']}); these are its last checkpoint's weights."
        )
    )
    card = ModelCard(
        name=name,
        task=f"stereo matching cost ({cfg.net})",
        command=command,
        data=data,
        epochs=round(summary.get("exported_step", summary["step"]) / cfg.steps_per_epoch, 3),
        steps=int(summary.get("exported_step", summary["step"])),
        cpu_time_s=summary.get("cpu_s"),
        figures={VALIDATION_CURVE: "validation curve"} if summary.get("validation_curve") else {},
        wall_time_s=float(summary["wall_s"] + summary["train_render_s"]),
        metrics=metrics,
        config=config_dict(cfg),
        files={f: sha256(dest / f) for f in files},
        notes=(note.strip() + "\n\n" if note.strip() else "")
        + notes
        + f" Wall time = training {summary['wall_s']:.0f} s + rendering the training pool {summary['train_render_s']:.0f} s (validation sets: {summary['val_render_s']:.0f} s, cached across runs).",
    )
    write_model_card(card, dest, stem="MODEL_CARD")
    _say(f"shipped {dest}")
    return dest


def command_line(cfg: StereoConfig, out: pathlib.Path, ship_name: str = "") -> str:
    """The command that makes this run: ``--out``, ``--net``, the fields that differ from the defaults."""
    return shared_command_line(
        "python -m uwcore.train stereo", cfg, out, ship_name, always=("net",)
    )


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--out",
        required=True,
        type=pathlib.Path,
        help="run folder (checkpoints, log, curves, exports); an existing run resumes",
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
    p.add_argument(
        "--export-only",
        action="store_true",
        help="no training: export (and ship) the run's last checkpoint",
    )
    p.add_argument(
        "--prepare-only",
        action="store_true",
        help="no training: render (or find) the validation triplets and the cached training scenes, then stop",
    )
    p.add_argument(
        "--best",
        action="store_true",
        help="export (and ship) the weights of the best validation check (best.pt) instead of the last",
    )
    p.add_argument(
        "--card-note",
        default="",
        metavar="TEXT",
        help="a note for the model card (e.g. why this run was picked)",
    )
    add_config_arguments(p, StereoConfig)


def run(args: argparse.Namespace) -> int:
    cfg = config_from_args(StereoConfig, args)
    out: pathlib.Path = args.out
    try:
        if args.export_only and (out / "config.json").is_file():
            saved = load_config(StereoConfig, out)
            cfg = dataclasses.replace(saved, **{k: getattr(cfg, k) for k in RESUMABLE_CHANGES})
        if args.prepare_only:
            prepare(cfg)
            return 0
        summary = train(cfg, out, export_only=args.export_only, use_best=args.best)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.ship:
        command = command_line(cfg, out, args.ship)
        ship(
            cfg,
            out,
            summary,
            args.ship,
            command,
            args.models_dir or (repo_root() / "models"),
            note=args.card_note,
        )
    return 0


COMMAND = Command(
    name="stereo",
    help="train a stereo matching cost (mc-cnn-fast, ms-cnn-lin, ms-cnn-fcn) on simulator renders",
    add_arguments=add_arguments,
    run=run,
)
