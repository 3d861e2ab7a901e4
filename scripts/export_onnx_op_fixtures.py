"""Writes the tiny segmentation U-Net and multi-scale restoration fixtures of
crates/uw-gpu/tests/data/ (seeded, random weights): ``unet-tiny.onnx`` and ``restore-tiny.onnx``,
each with an input and PyTorch's output on it (``<name>.in.bin``, ``<name>.out.bin``: four
little-endian u32 dims ``[1, C, H, W]``, then the ``f32`` values in NCHW order). Needs torch and
onnx (not test dependencies: the files are committed); `tests/onnx_ops.rs` loads them.

    .venv/bin/python scripts/export_onnx_op_fixtures.py

The networks use the operators the two training nets need and that PyTorch's TorchScript
exporter (``dynamo=False``, opset 17, dynamic height and width, as
``python/uwcore/train/export.py``) writes for them:

* U-Net (3 levels): Conv 3x3 pad 1 + BatchNorm + ReLU, MaxPool 2x2 stride 2, a residual Add of
  two values, ``F.interpolate(scale_factor=2)`` bilinear (``align_corners=False``) and nearest,
  Concat, Conv 1x1 and ``torch.softmax(x, 1)``.
* restoration net (3 scales): ``F.avg_pool2d(x, 2)`` pyramid, a stride-2 conv, convs, the two
  upsamplings, Concat, and the residual ``x + net(x)`` (an Add with the graph input).
"""

from __future__ import annotations

import argparse
import pathlib
import struct

import torch
import torch.nn.functional as F
from torch import nn

ROOT = pathlib.Path(__file__).resolve().parents[1]


def cbr(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, padding=1), nn.BatchNorm2d(cout), nn.ReLU())


class TinyUNet(nn.Module):
    def __init__(self, cin: int = 1, classes: int = 3) -> None:
        super().__init__()
        self.e1 = nn.Sequential(cbr(cin, 4), cbr(4, 4))
        self.e2 = cbr(4, 8)
        self.b1 = cbr(8, 8)
        self.b2 = cbr(8, 8)
        self.d2 = cbr(16, 8)
        self.d1 = cbr(12, 4)
        self.head = nn.Conv2d(4, classes, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s1 = self.e1(x)
        s2 = self.e2(F.max_pool2d(s1, 2))
        b = self.b1(F.max_pool2d(s2, 2))
        b = b + self.b2(b)
        u2 = F.interpolate(b, scale_factor=2, mode="bilinear", align_corners=False)
        d2 = self.d2(torch.cat([u2, s2], 1))
        u1 = F.interpolate(d2, scale_factor=2, mode="nearest")
        d1 = self.d1(torch.cat([u1, s1], 1))
        return torch.softmax(self.head(d1), 1)


class TinyRestore(nn.Module):
    def __init__(self, c: int = 3) -> None:
        super().__init__()
        self.c2 = nn.Sequential(nn.Conv2d(c, 6, 3, padding=1), nn.ReLU())
        self.down = nn.Sequential(nn.Conv2d(c, 4, 3, stride=2, padding=1), nn.ReLU())
        self.c1 = nn.Sequential(nn.Conv2d(c + 6 + 4, 6, 3, padding=1), nn.ReLU())
        self.c0 = nn.Sequential(
            nn.Conv2d(c + 6, 6, 3, padding=1), nn.ReLU(), nn.Conv2d(6, c, 3, padding=1)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x1 = F.avg_pool2d(x, 2)
        x2 = F.avg_pool2d(x1, 2)
        u2 = F.interpolate(self.c2(x2), scale_factor=2, mode="bilinear", align_corners=False)
        f1 = self.c1(torch.cat([x1, u2, self.down(x)], 1))
        u1 = F.interpolate(f1, scale_factor=2, mode="nearest")
        return x + self.c0(torch.cat([x, u1], 1))


def randomize_bn(model: nn.Module, gen: torch.Generator) -> None:
    """Non-trivial BatchNorm statistics, so that folding them is tested."""
    for m in model.modules():
        if isinstance(m, nn.BatchNorm2d):
            c = m.num_features
            with torch.no_grad():
                m.weight.copy_(0.5 + torch.rand(c, generator=gen))
                m.bias.copy_(0.1 * torch.randn(c, generator=gen))
                m.running_mean.copy_(0.1 * torch.randn(c, generator=gen))
                m.running_var.copy_(0.5 + torch.rand(c, generator=gen))


def write_tensor(path: pathlib.Path, t: torch.Tensor) -> None:
    a = t.detach().to(torch.float32).contiguous()
    path.write_bytes(struct.pack("<4I", *a.shape) + a.numpy().astype("<f4").tobytes())


def export(
    model: nn.Module, x: torch.Tensor, out: pathlib.Path, name: str, gen: torch.Generator
) -> None:
    randomize_bn(model, gen)
    model.eval()
    path = out / f"{name}.onnx"
    torch.onnx.export(
        model,
        (x,),
        str(path),
        dynamo=False,
        input_names=["image"],
        output_names=["out"],
        dynamic_axes={"image": {2: "height", 3: "width"}, "out": {2: "height", 3: "width"}},
        opset_version=17,
        training=torch.onnx.TrainingMode.PRESERVE,
        do_constant_folding=True,
    )
    with torch.no_grad():
        y = model(x)
    write_tensor(out / f"{name}.in.bin", x)
    write_tensor(out / f"{name}.out.bin", y)
    import onnx

    ops = sorted({n.op_type for n in onnx.load(str(path)).graph.node})
    print(f"{path}: {path.stat().st_size} bytes, ops {ops}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=pathlib.Path, default=ROOT / "crates/uw-gpu/tests/data")
    args = ap.parse_args()
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(20261218)
    # 20 x 28: divisible by 4 (two poolings), not square.
    export(TinyUNet(), torch.rand(1, 1, 20, 28, generator=gen), args.out, "unet-tiny", gen)
    export(TinyRestore(), torch.rand(1, 3, 20, 28, generator=gen), args.out, "restore-tiny", gen)


if __name__ == "__main__":
    main()
