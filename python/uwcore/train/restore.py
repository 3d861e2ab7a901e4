"""``python -m uwcore.train restore``: trains the multi-scale texture restoration network (bubble and
pattern removal, one model for both) on simulator renders.

Data: left rectified views of ``uwcore.SceneConfig.restoration()`` scenes (pattern on in 85 %,
bubbles in 80 %, screens and bodies, procedural textures) at 320x240 (supersample 2) and their
clean textures: the same scene rendered with the pattern off and without bubbles, same geometry,
light and noise. Training seeds: ``train`` split from index 200 000 (seeds 1 200 000+);
validation: ``validation`` split from index 200 000. Augmentation (the same transform on the
degraded image and its clean texture): rotation, scale, translation (random crops), flips,
colour gain and brightness.

``--target no-bubbles`` trains the bubble-only variant instead (output: the render without bubbles,
pattern kept; the suite matches on such "erased" images).

Loss: L1 between the output and the target image, pixels of the target weighted ``1 +
--target-weight``, pixels where the input differs from the target a further ``--change-weight``
(default 0). Validation: PSNR (8-bit) inside the target mask of the input and of the
output against the clean texture, per frame, averaged over the frames that have something to
restore (an input equal to the target inside the mask has an infinite PSNR and is left out); the
gain is the network's worth.

The exported ONNX (``export/model.onnx``): input ``image`` (1, 3, H, W) = RGB / 255 - 0.5, output
``restored`` (1, 3, H, W) in the same encoding; H, W multiples of 4. ``--ship restore`` copies it
to ``models/restore/`` with a model card.
"""

from __future__ import annotations

import argparse
import pathlib
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uwcore.train import images as im
from uwcore.train.cli import Command
from uwcore.train.config import add_config_arguments
from uwcore.train.segment import run_command


@dataclass
class RestoreConfig:
    """One restoration training run."""

    channels: int = field(default=16, metadata={"help": "channels of the full-resolution branch"})
    coarse_channels: int = field(
        default=32, metadata={"help": "channels of the 1/2 and 1/4 branches"}
    )
    layers: int = field(default=4, metadata={"help": "3x3 conv + BN + ReLU layers per branch"})
    coarse_layers: int = field(
        default=0, metadata={"help": "layers of the 1/4 branch (0: --layers)"}
    )
    train_start: int = field(
        default=200000, metadata={"help": "first training seed, index into the train split"}
    )
    train_scenes: int = 120
    val_start: int = field(
        default=200000, metadata={"help": "first validation seed, index into the validation split"}
    )
    val_scenes: int = 24
    size: tuple[int, int] = field(
        default=(320, 240), metadata={"help": "render size W H (multiples of 4)"}
    )
    crop: tuple[int, int] = field(
        default=(96, 96), metadata={"help": "training crop W H (multiples of 4)"}
    )
    batch_size: int = 8
    steps: int = 1500
    eval_every: int = 250
    lr: float = 2e-3
    lr_final_frac: float = 0.05
    weight_decay: float = 0.0
    rotate_deg: float = 10.0
    scale: tuple[float, float] = (0.8, 1.25)
    color: float = 0.2
    target_weight: float = field(default=4.0, metadata={"help": "extra L1 weight of target pixels"})
    change_weight: float = field(
        default=0.0,
        metadata={
            "help": "extra L1 weight of pixels where the input differs from the target (> 8 grey levels summed over RGB): with --target no-bubbles these are what the bubbles change (a few %% of the target under little bubbles, nearly all of it under dense plumes; the README has the figures and the outcome of a bubble-only run)"
        },
    )
    target: str = field(
        default="clean",
        metadata={
            "help": "what the network learns to output: clean (no pattern, no bubbles: the mesh texture) | no-bubbles (bubbles removed, pattern kept: 'erased' images to match on)"
        },
    )
    seed: int = 0
    threads: int = 1
    log_every: int = 25
    max_minutes: float = 0.0
    data_cache: str = ""


def psnr(a: np.ndarray, b: np.ndarray, mask: np.ndarray | None = None) -> float:
    """PSNR in dB (peak 255) of two uint8 images over ``mask`` (all pixels when None); inf if equal."""
    d = a.astype(np.float64) - b.astype(np.float64)
    if mask is not None:
        d = d[mask]
    mse = float(np.mean(d * d)) if d.size else 0.0
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


def restore_images(model: Any, images_u8: np.ndarray, chunk: int = 4) -> np.ndarray:
    """Runs the model on (B, H, W, 3) uint8 images (H, W multiples of 4); uint8 out."""
    import torch

    out = []
    for i in range(0, len(images_u8), chunk):
        out.append(im.decode(model(torch.from_numpy(im.encode(images_u8[i : i + chunk]))).numpy()))
    return np.concatenate(out)


def train(cfg: RestoreConfig, out: pathlib.Path) -> dict[str, Any]:
    import torch

    import uwcore
    from uwcore.imagenets import make_restore_net

    if cfg.target not in ("clean", "no-bubbles"):
        raise ValueError(f"--target {cfg.target!r}: use clean or no-bubbles")
    if cfg.crop[0] % 4 or cfg.crop[1] % 4:
        raise ValueError(f"--crop {cfg.crop}: both sides must be multiples of 4")
    tseeds = list(uwcore.split_seeds("train", cfg.train_start, cfg.train_scenes))
    vseeds = list(uwcore.split_seeds("validation", cfg.val_start, cfg.val_scenes))
    im.prepare_run(RestoreConfig, cfg, out)
    torch.set_num_threads(cfg.threads)
    cache = pathlib.Path(cfg.data_cache) if cfg.data_cache else out / "data"
    sc = im.scene_config("restoration", cfg.size)
    nb = cfg.target == "no-bubbles"
    tset = im.render_set("train", tseeds, sc, cache, "restore", without_bubbles=nb)
    vset = im.render_set("validation", vseeds, sc, cache, "restore", without_bubbles=nb)
    t_target = tset.no_bubbles if nb else tset.clean
    v_target = vset.no_bubbles if nb else vset.clean
    assert t_target is not None and v_target is not None
    vh, vw = vset.images.shape[1:3]
    torch.manual_seed(cfg.seed)
    model = make_restore_net(
        cfg.channels, cfg.layers, cfg.coarse_channels, cfg.coarse_layers or None
    )
    x_all = torch.from_numpy(im.encode(tset.images))
    c_all = torch.from_numpy(im.encode(t_target))
    m_all = torch.from_numpy(tset.masks[:, None].astype(np.float32))
    vmask = vset.masks
    psnr_in = np.array([psnr(a, c, m) for a, c, m in zip(vset.images, v_target, vmask)])
    # Frames whose input already equals the target inside the mask (no pattern, no bubbles on
    # the target) have an infinite PSNR and nothing to restore: left out of the means.
    degraded = np.isfinite(psnr_in)
    if not degraded.any():
        raise ValueError("no validation frame has anything to restore; use more --val-scenes")

    def step_fn(step: int) -> tuple[Any, dict[str, float]]:
        rng = np.random.default_rng([cfg.seed, step])
        idx = torch.from_numpy(rng.integers(0, len(tset), cfg.batch_size))
        x, c, m = im.augment_batch(
            rng,
            [x_all[idx], c_all[idx], m_all[idx]],
            ["bilinear", "bilinear", "nearest"],
            cfg.crop,
            cfg.rotate_deg,
            cfg.scale,
        )
        x, gain, off = im.photometric(rng, x, cfg.color)
        c = im.apply_photometric(c, gain, off)
        y = model(x)
        w = 1 + cfg.target_weight * m
        if cfg.change_weight > 0:
            # 8 grey levels summed over RGB, in the RGB / 255 - 0.5 encoding (gain-scaled like both).
            changed = ((x - c).abs().sum(1, keepdim=True) > 8 / 255).float()
            w = w + cfg.change_weight * changed
        l1 = ((y - c).abs() * w).sum() / (w.sum() * 3)
        return l1, {}

    def evaluate() -> dict[str, float]:
        r = restore_images(model, vset.images)
        p = np.array([psnr(a, c, mk) for a, c, mk in zip(r, v_target, vmask)])[degraded]
        pin = psnr_in[degraded]
        return {
            "val_psnr_db": float(p.mean()),
            "val_psnr_input_db": float(pin.mean()),
            "val_psnr_gain_db": float((p - pin).mean()),
            "val_frames": float(degraded.sum()),
        }

    t0 = time.monotonic()
    res = im.train_loop(
        cfg,
        out,
        model,
        step_fn,
        evaluate,
        f"restore ({out.name})",
        [["train_loss"], ["val_psnr_db", "val_psnr_input_db"]],
    )
    model.eval()
    with torch.no_grad():
        metrics = evaluate()
    parity = im.export_image_net(model, out / "export", "model.onnx", (vw, vh), "restored")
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
        "uwcore.SceneConfig.restoration() at " + "x".join(map(str, sc.size)),
    )


def ship(
    cfg: RestoreConfig,
    out: pathlib.Path,
    summary: dict[str, Any],
    name: str,
    command: str,
    models_dir: pathlib.Path,
    note: str = "",
) -> pathlib.Path:
    """Copies ``export/model.onnx`` to ``models_dir/name/`` with a model card."""
    notes = (
        "Input `image` (1, 3, H, W) = RGB / 255 - 0.5 of a rectified view as captured (pattern, bubbles); output `restored` (1, 3, H, W), same encoding: "
        + (
            "the clean texture (no pattern, no bubbles)."
            if cfg.target == "clean"
            else "the view without its bubbles (the pattern kept: 'erased' images for matching)."
        )
        + " H and W must be multiples of 4; the network runs at the image's own resolution."
        f" Validation PSNR: inside the target mask against the {'clean texture' if cfg.target == 'clean' else 'render without bubbles'}, mean over {cfg.val_scenes} frames; `val_psnr_input_db` is the degraded input's."
    )
    return im.ship_model(
        cfg,
        out,
        summary,
        name,
        command,
        models_dir,
        "texture restoration (multi-scale "
        + ("bubble and pattern" if cfg.target == "clean" else "bubble")
        + " removal CNN)",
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
    add_config_arguments(p, RestoreConfig)


def run(args: argparse.Namespace) -> int:
    return run_command("restore", RestoreConfig, train, ship, args)


COMMAND = Command(
    name="restore",
    help="train the texture restoration (bubble and pattern removal) network on simulator renders",
    add_arguments=add_arguments,
    run=run,
)
