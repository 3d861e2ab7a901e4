"""What the image-to-image trainings (``segment``, ``restore``) share: rendered data sets cached on
disk, geometric and photometric augmentation, the input encoding, the training loop, export.

Data: left views of random simulator scenes (``uwcore.render_images``), rendered once per seed
range and cached as ``.npz`` under the run's (or a shared) data folder. Training seeds come from
the ``train`` split, validation seeds from the ``validation`` split; the evaluation split (the
suite and ``benches/``) is never touched here.

Input encoding of every exported image network (the contract the Rust stages rely on):
``[1, 3, H, W]`` float32 = RGB / 255 - 0.5.
"""

from __future__ import annotations

import json
import math
import pathlib
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from uwcore.train.checkpoint import Checkpointer
from uwcore.train.config import differences, load_config, print_config, save_config
from uwcore.train.log import MetricsLog, plot_curves
from uwcore.train.progress import Progress
from uwcore.train.seeds import seed_everything

#: Fields of a run config that may change on resume (they do not change what is trained).
RESUMABLE_CHANGES = frozenset({"threads", "log_every", "data_cache", "max_minutes"})


def say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def encode(rgb_u8: np.ndarray) -> np.ndarray:
    """(B, H, W, 3) uint8 -> (B, 3, H, W) float32 RGB / 255 - 0.5 (the networks' input)."""
    return np.ascontiguousarray(rgb_u8.transpose(0, 3, 1, 2), dtype=np.float32) / 255.0 - 0.5


def decode(x: np.ndarray) -> np.ndarray:
    """Inverse of :func:`encode` (rounded, clamped to 0..255)."""
    return np.clip(np.rint((x + 0.5) * 255.0), 0, 255).astype(np.uint8).transpose(0, 2, 3, 1)


@dataclass
class ImageSet:
    """Rendered left views: ``images`` (B,H,W,3) u8, ``clean`` (B,H,W,3) u8, ``masks`` (B,H,W)
    bool, ``alpha`` (B,H,W) f32 bubble coverage, ``specs`` (scene JSON per image), ``seeds``."""

    seeds: list[int]
    images: np.ndarray
    clean: np.ndarray
    masks: np.ndarray
    alpha: np.ndarray
    specs: list[str]
    render_s: float
    no_bubbles: np.ndarray | None = None
    right: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.seeds)

    def kinds(self) -> list[str]:
        """Scene kind (fish, head, ...) of every image."""
        return [json.loads(s).get("scene", "?") for s in self.specs]

    def bubbles(self) -> list[str]:
        """Bubble preset of every image."""
        return [json.loads(s).get("bubbles", "?") for s in self.specs]


def render_set(
    split: str,
    seeds: list[int],
    config: Any,
    cache: pathlib.Path | None,
    label: str,
    chunk: int = 8,
    without_bubbles: bool = False,
    with_right: bool = False,
    part: int = 0,
) -> ImageSet:
    """Renders (or loads from ``cache``) the left views of ``seeds`` with ``config`` (a
    ``uwcore.SceneConfig``); shows progress. The cache file's name holds the split, the seed range
    and a hash of the config, so a changed config never reads stale data. ``without_bubbles``
    also renders each scene without its bubbles (pattern kept): ``ImageSet.no_bubbles``;
    ``with_right`` keeps the degraded right views too (same frame): ``ImageSet.right``. With
    ``part`` > 0 a longer seed list is rendered and cached in parts of ``part`` seeds (each its
    own file), so that a long rendering stopped midway keeps the parts it finished."""
    import hashlib

    import uwcore

    if part > 0 and len(seeds) > part:
        sets = [
            render_set(
                split,
                seeds[i : i + part],
                config,
                cache,
                label,
                chunk,
                without_bubbles,
                with_right,
            )
            for i in range(0, len(seeds), part)
        ]

        def cat(get: Callable[[ImageSet], np.ndarray | None]) -> np.ndarray | None:
            arrs = [get(x) for x in sets]
            return None if any(a is None for a in arrs) else np.concatenate(arrs)  # type: ignore[arg-type]

        return ImageSet(
            seeds=[v for x in sets for v in x.seeds],
            images=np.concatenate([x.images for x in sets]),
            clean=np.concatenate([x.clean for x in sets]),
            masks=np.concatenate([x.masks for x in sets]),
            alpha=np.concatenate([x.alpha for x in sets]),
            specs=[v for x in sets for v in x.specs],
            render_s=sum(x.render_s for x in sets),
            no_bubbles=cat(lambda x: x.no_bubbles),
            right=cat(lambda x: x.right),
        )

    key = hashlib.sha256((config.to_json() + json.dumps(seeds)).encode()).hexdigest()[:12]
    tag = ("_nb" if without_bubbles else "") + ("_lr" if with_right else "")
    path = (
        None if cache is None else cache / f"{label}_{split}_{seeds[0]}_{len(seeds)}_{key}{tag}.npz"
    )
    if path is not None and path.is_file():
        z = np.load(path, allow_pickle=False)
        say(f"{label}: {len(seeds)} {split} scenes from {path}")
        nb = z["no_bubbles"] if "no_bubbles" in z.files else None
        rv = z["right"] if "right" in z.files else None
        return ImageSet(
            list(map(int, z["seeds"])),
            z["images"],
            z["clean"],
            z["masks"],
            z["alpha"],
            [str(s) for s in z["specs"]],
            float(z["render_s"]),
            nb,
            rv,
        )
    parts: list[Any] = []
    t0 = time.monotonic()
    with Progress(len(seeds), f"render {label} ({split})", log_every_s=30.0) as bar:
        for i in range(0, len(seeds), chunk):
            b = uwcore.render_images(
                split, seeds[i : i + chunk], config=config, without_bubbles=without_bubbles
            )
            parts.append(b)
            bar.update(len(b))
    r = time.monotonic() - t0
    s = ImageSet(
        seeds=list(seeds),
        images=np.concatenate([b.images for b in parts]),
        clean=np.concatenate([b.clean for b in parts]),
        masks=np.concatenate([b.masks for b in parts]),
        alpha=np.concatenate([b.bubble_alpha for b in parts]),
        specs=[sp for b in parts for sp in b.specs],
        render_s=r,
        no_bubbles=np.concatenate([b.no_bubbles for b in parts]) if without_bubbles else None,
        right=np.concatenate([b.right for b in parts]) if with_right else None,
    )
    say(f"{label}: rendered {len(seeds)} {split} scenes in {r:.0f} s")
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.stem + ".tmp.npz")
        extra: dict[str, Any] = {"no_bubbles": s.no_bubbles} if s.no_bubbles is not None else {}
        if s.right is not None:
            extra["right"] = s.right
        np.savez_compressed(
            tmp,
            seeds=np.array(s.seeds),
            images=s.images,
            clean=s.clean,
            masks=s.masks,
            alpha=s.alpha,
            specs=np.array(s.specs),
            render_s=r,
            **extra,
        )
        tmp.replace(path)
    return s


def scene_config(
    name: str,
    size: tuple[int, int],
    clutter: float | None = None,
    bubble_weights: tuple[float, ...] | None = None,
) -> Any:
    """``uwcore.SceneConfig.<name>()`` (``segmentation``, ``restoration``) rendered at ``size``
    (and with another probability of clutter behind the target, other weights of the bubble
    presets none, little-near, little-far, much-near, much-far)."""
    import uwcore

    c = json.loads(getattr(uwcore.SceneConfig, name)().to_json())
    c["size"] = list(size)
    if bubble_weights is not None:
        if len(bubble_weights) != 5 or min(bubble_weights) < 0 or sum(bubble_weights) <= 0:
            raise ValueError(
                f"bubble weights {bubble_weights}: five weights >= 0 (none, little-near, "
                "little-far, much-near, much-far), not all zero"
            )
        c["bubble_weights"] = list(bubble_weights)
    if clutter is not None:
        if not 0.0 <= clutter <= 1.0:
            raise ValueError(f"clutter {clutter}: a probability, 0..1")
        c["clutter"] = clutter
    return uwcore.SceneConfig.from_json(json.dumps(c))


def augment_batch(
    rng: np.random.Generator,
    tensors: list[Any],
    interp: list[str],
    size: tuple[int, int],
    rotate_deg: float,
    scale: tuple[float, float],
    flip: bool = True,
) -> list[Any]:
    """Applies one random similarity transform per sample (rotation within +-``rotate_deg``,
    scale within ``scale`` (log-uniform), translation anywhere the crop stays mostly inside,
    horizontal flip) to every tensor of ``tensors`` ((B, C, H, W) float torch tensors, same
    B, H, W) and crops ``size`` = (W, H). ``interp`` gives each tensor's sampling (``bilinear``
    or ``nearest``); outside the source image the border pixel is repeated."""
    import torch
    import torch.nn.functional as F

    b, _, h, w = tensors[0].shape
    ow, oh = size
    ang = np.deg2rad(rng.uniform(-rotate_deg, rotate_deg, b))
    sc = np.exp(rng.uniform(np.log(scale[0]), np.log(scale[1]), b))
    fl = np.where(rng.random(b) < 0.5, -1.0, 1.0) if flip else np.ones(b)
    # Output normalised coords (-1..1 over the crop) -> source normalised coords. The crop covers
    # (ow/w, oh/h) of the source at scale 1; zooming in (sc > 1) covers less.
    sx, sy = ow / w / sc, oh / h / sc
    # centre of the crop in source normalised coords, within the reachable range
    cx = rng.uniform(-1, 1, b) * np.maximum(0.0, 1 - sx)
    cy = rng.uniform(-1, 1, b) * np.maximum(0.0, 1 - sy)
    c, s = np.cos(ang), np.sin(ang)
    theta = np.zeros((b, 2, 3), dtype=np.float32)
    # aspect-correct rotation: rotate in pixel units, then back to normalised units
    theta[:, 0, 0] = c * sx * fl
    theta[:, 0, 1] = -s * sy * (h / w)
    theta[:, 1, 0] = s * sx * (w / h) * fl
    theta[:, 1, 1] = c * sy
    theta[:, 0, 2] = cx
    theta[:, 1, 2] = cy
    grid = F.affine_grid(torch.from_numpy(theta), [b, 1, oh, ow], align_corners=False)
    return [
        F.grid_sample(t, grid, mode=m, padding_mode="border", align_corners=False)
        for t, m in zip(tensors, interp)
    ]


def photometric(rng: np.random.Generator, x: Any, strength: float) -> tuple[Any, Any, Any]:
    """Random per-sample colour gain (per channel, +-``strength``/2), brightness offset and
    gamma-like contrast on encoded images ``x`` (B,3,H,W, RGB/255 - 0.5). Returns the new
    ``x`` and the (gain, offset) tensors so that a target image can get the same change."""
    import torch

    b = x.shape[0]
    gain = torch.from_numpy(
        np.exp(rng.uniform(-strength, strength, (b, 3, 1, 1))).astype(np.float32)
        * np.exp(rng.uniform(-strength, strength, (b, 1, 1, 1))).astype(np.float32)
    )
    off = torch.from_numpy(
        rng.uniform(-0.1 * strength, 0.1 * strength, (b, 1, 1, 1)).astype(np.float32)
    )
    return apply_photometric(x, gain, off), gain, off


def apply_photometric(x: Any, gain: Any, off: Any) -> Any:
    """``((x + 0.5) * gain + off).clamp(0, 1) - 0.5``: the change :func:`photometric` drew."""
    return ((x + 0.5) * gain + off).clamp(0.0, 1.0) - 0.5


def lr_cosine(lr: float, final_frac: float, step: int, total: int, warmup: int = 50) -> float:
    """Linear warm-up over ``warmup`` steps (at most a tenth of the run), then cosine decay to
    ``final_frac * lr``."""
    warmup = min(warmup, total // 10)
    if step < warmup:
        return lr * (step + 1) / warmup
    t = min(1.0, (step - warmup) / max(1, total - warmup))
    return lr * (final_frac + (1 - final_frac) * 0.5 * (1 + math.cos(math.pi * t)))


def describe(seeds: list[int], split: str) -> dict[str, Any]:
    s = sorted(seeds)
    return {"split": split, "count": len(s), "first": s[0], "last": s[-1]}


def prepare_run(cls: type, cfg: Any, out: pathlib.Path) -> None:
    """Refuses to continue a run folder holding other settings; saves and prints the config."""
    if (out / "config.json").is_file():
        old: Any = load_config(cls, out)
        diff = {k: v for k, v in differences(old, cfg).items() if k not in RESUMABLE_CHANGES}
        if diff:
            raise ValueError(
                f"{out}: holds a run with other settings {diff} (old, new); pick another --out"
            )
    save_config(cfg, out)
    print_config(cfg)


def train_loop(
    cfg: Any,
    out: pathlib.Path,
    model: Any,
    step_fn: Callable[[int], tuple[Any, dict[str, float]]],
    evaluate: Callable[[], dict[str, float]],
    label: str,
    groups: list[list[str]],
) -> dict[str, Any]:
    """Adam + warm-up/cosine schedule, checkpoints at every evaluation, resume, SIGINT/SIGTERM and
    ``cfg.max_minutes`` stop cleanly (checkpoint first). ``step_fn(step)`` returns the loss tensor
    of a fresh batch and scalars to log. Returns ``{"step", "wall_s", "finished"}``."""
    import torch

    seed_everything(cfg.seed)
    torch.set_num_threads(cfg.threads)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    ck = Checkpointer(out)
    log = MetricsLog(out)
    step, wall = 0, 0.0
    state = ck.load()
    if state is not None:
        model.load_state_dict(state["model"], strict=True)
        opt.load_state_dict(state["optimizer"])
        step, wall = int(state["step"]), float(state["wall_s"])
        ck.restore_rng(state)
        log.truncate(step)
        say(f"resumed {out} at step {step}")
    total = cfg.steps
    stop = {"flag": False}

    def _stop(signum: int, frame: Any) -> None:
        stop["flag"] = True

    old = [signal.signal(s, _stop) for s in (signal.SIGTERM, signal.SIGINT)]
    try:
        run_t0, wall0 = time.monotonic(), wall
        acc: dict[str, float] = {}
        n = 0
        with Progress(total, label, start=step, log_every_s=20.0) as bar:
            while step < total:
                model.train()
                for g in opt.param_groups:
                    g["lr"] = lr_cosine(cfg.lr, cfg.lr_final_frac, step, total)
                loss, scalars = step_fn(step)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                step += 1
                n += 1
                for k, v in {"train_loss": float(loss.item()), **scalars}.items():
                    acc[k] = acc.get(k, 0.0) + v
                wall = wall0 + (time.monotonic() - run_t0)
                if step % cfg.log_every == 0 or step == total:
                    means = {k: v / n for k, v in acc.items()}
                    log.append(
                        step, **means, lr=lr_cosine(cfg.lr, cfg.lr_final_frac, step - 1, total)
                    )
                    bar.update(0, loss=means["train_loss"])
                    acc, n = {}, 0
                bar.update(1)
                over = cfg.max_minutes > 0 and wall >= 60 * cfg.max_minutes
                if step % cfg.eval_every == 0 or step == total or stop["flag"] or over:
                    model.eval()
                    with torch.no_grad():
                        m = evaluate()
                    log.append(step, **m)
                    bar.update(
                        0, **{k: v for k, v in m.items() if k in ("val_iou", "val_psnr_gain_db")}
                    )
                    ck.save(
                        {
                            "step": step,
                            "model": model.state_dict(),
                            "optimizer": opt.state_dict(),
                            "wall_s": wall,
                        }
                    )
                    plot_curves(log, title=label, groups=groups)
                if stop["flag"] or over:
                    say(
                        f"stopped at step {step} ({'signal' if stop['flag'] else 'time limit'}); checkpoint saved"
                    )
                    break
    finally:
        for s, h in zip((signal.SIGTERM, signal.SIGINT), old):
            signal.signal(s, h)
    return {
        "step": step,
        "wall_s": wall,
        "finished": step >= total,
        "curves": str(out / "curves.png"),
    }


def export_image_net(
    model: Any,
    out_dir: pathlib.Path,
    file: str,
    size: tuple[int, int],
    output_name: str,
    channels: int = 3,
) -> dict[str, Any]:
    """Exports ``model`` (input ``image`` (1,``channels``,H,W), dynamic H, W) to ``out_dir/file``
    and checks ONNX Runtime against PyTorch at ``size`` and at a second size; returns the worst
    differences and the operators used."""
    import warnings

    import onnx
    import torch

    from uwcore.train.export import check_onnx, export_onnx

    w, h = size
    gen = torch.Generator().manual_seed(5)
    ex = torch.rand(1, channels, h, w, generator=gen) - 0.5
    model.eval()
    with warnings.catch_warnings():
        # The legacy exporter is deliberate (as for the stereo nets): silence its deprecation
        # notice and its constant-folding advice (the model is in eval mode).
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", UserWarning)
        path = export_onnx(
            model, ex, out_dir / file, input_names=("image",), output_names=(output_name,)
        )
    d1 = check_onnx(path, model, ex)
    ex2 = torch.rand(1, channels, h + 32, w + 48, generator=gen) - 0.5
    d2 = check_onnx(path, model, ex2)
    ops = sorted({n.op_type for n in onnx.load(str(path)).graph.node})
    return {
        "file": str(path),
        "ort_max_abs_diff": max(d1, d2),
        "sizes": [[w, h], [w + 48, h + 32]],
        "ops": ops,
    }


def finish_run(
    out: pathlib.Path,
    cfg: Any,
    res: dict[str, Any],
    tset: ImageSet,
    vset: ImageSet,
    tseeds: list[int],
    vseeds: list[int],
    run_s: float,
    metrics: dict[str, float],
    parity: dict[str, Any],
    scenes: str,
) -> dict[str, Any]:
    """The run's summary (also ``out/summary.json``): steps and times, metrics, export parity,
    the data seeds (evaluation seeds are never used here)."""
    summary = {
        **res,
        "total_steps": cfg.steps,
        "train_render_s": tset.render_s,
        "val_render_s": vset.render_s,
        "run_s": run_s,
        "metrics": metrics,
        "parity": parity,
        "data": {
            "train": describe(tseeds, "train"),
            "validation": describe(vseeds, "validation"),
            "evaluation": "none used",
            "scenes": scenes,
        },
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    say(
        json.dumps(
            {
                "step": res["step"],
                "wall_s": res["wall_s"],
                "metrics": metrics,
                "ort_diff": parity["ort_max_abs_diff"],
            }
        )
    )
    return summary


def ship_model(
    cfg: Any,
    out: pathlib.Path,
    summary: dict[str, Any],
    name: str,
    command: str,
    models_dir: pathlib.Path,
    task: str,
    notes: str,
    note: str = "",
) -> pathlib.Path:
    """Copies ``out/export/model.onnx`` to ``models_dir/name/`` and writes ``MODEL_CARD.md`` /
    ``MODEL_CARD.card.json`` (data seeds, command, steps, wall time = training + rendering,
    metrics, config; ``notes`` describe the model's I/O, ``note`` is the user's)."""
    import shutil

    from uwcore.train.config import config_dict
    from uwcore.train.export import sha256
    from uwcore.train.model_card import ModelCard, write_model_card

    dest = models_dir / name
    dest.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(out / "export" / "model.onnx", dest / "model.onnx")
    notes += f" Wall time = training {summary['wall_s']:.0f} s + rendering {summary['train_render_s']:.0f} s."
    if not summary["finished"]:
        notes += f" NOTE: stopped at step {summary['step']} of {summary['total_steps']}."
    card = ModelCard(
        name=name,
        task=task,
        command=command,
        data=summary["data"],
        epochs=summary["step"] * cfg.batch_size / cfg.train_scenes,
        steps=int(summary["step"]),
        wall_time_s=float(summary["wall_s"] + summary["train_render_s"]),
        metrics={**summary["metrics"], "ort_max_abs_diff": summary["parity"]["ort_max_abs_diff"]},
        config=config_dict(cfg),
        files={"model.onnx": sha256(dest / "model.onnx")},
        notes=(note.strip() + "\n\n" if note.strip() else "") + notes,
    )
    write_model_card(card, dest, stem="MODEL_CARD")
    say(f"shipped {dest}")
    return dest
