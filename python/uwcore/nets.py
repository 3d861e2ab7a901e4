"""PyTorch definitions of the learned stereo matchers (MC-CNN-fast, ms-cnn-lin, ms-cnn-fcn).

Each feature network has two forms with the same weights:

- ``fcn=False`` (patch form, for training): valid 3x3 convolutions on a patch; the feature of a
  patch is the 1x1 output. MC-CNN-fast takes 9x9 patches (4 layers). The multi-scale network takes
  18x18 patches: the high-resolution branch sees the 9x9 centre crop, the low-resolution branch
  the 2x2/stride-2 max-pooled whole patch (9x9), both end at 1x1 and are concatenated.
- ``fcn=True`` (inference on whole images, what is exported to ONNX): padded convolutions keep the
  image size; the stride-2 pool becomes a stride-1 pool (of the image edge-padded by one row and
  column at the bottom/right, so the window of pixel p is rows/cols p..p+1) followed by dilation-2
  convolutions, so every pixel's feature
  equals the patch network's feature of the 18x18 patch [p-8, p+9] (away from the image border).

The ``uw-gpu`` crate loads the exported ONNX (Conv, BatchNormalization, Relu, Pad, MaxPool,
Concat, LpNormalization) and folds BatchNormalization into the convolutions.
torch is imported lazily so that importing ``uwcore`` does not need it.
"""

from __future__ import annotations

from typing import Any


def _torch() -> Any:
    import torch

    return torch


def _l2_normalize(x: Any) -> Any:
    """x / ||x||_2 over channels, exported as ONNX ``LpNormalization(p=2, axis=1)``."""
    torch = _torch()

    class _L2(torch.autograd.Function):  # type: ignore[name-defined]  # torch is imported lazily
        @staticmethod
        def forward(ctx: Any, t: Any) -> Any:
            n = torch.linalg.vector_norm(t, dim=1, keepdim=True)
            return torch.where(n > 0, t / n.clamp_min(1e-30), torch.zeros_like(t))

        @staticmethod
        def symbolic(g: Any, t: Any) -> Any:
            return g.op("LpNormalization", t, axis_i=1, p_i=2)

    if torch.onnx.is_in_onnx_export():
        return _L2.apply(x)
    return torch.nn.functional.normalize(x, dim=1, eps=1e-30)


def _edge_pad_bottom_right(x: Any) -> Any:
    """Replicates the last row and column once, exported as one ONNX ``Pad(mode=edge)`` with
    constant pads (PyTorch's own export computes the pads with a chain of shape ops)."""
    torch = _torch()

    class _Pad(torch.autograd.Function):  # type: ignore[name-defined]  # torch is imported lazily
        @staticmethod
        def forward(ctx: Any, t: Any) -> Any:
            return torch.nn.functional.pad(t, (0, 1, 0, 1), mode="replicate")

        @staticmethod
        def symbolic(g: Any, t: Any) -> Any:
            pads = g.op(
                "Constant", value_t=torch.tensor([0, 0, 0, 0, 0, 0, 1, 1], dtype=torch.int64)
            )
            return g.op("Pad", t, pads, mode_s="edge")

    if torch.onnx.is_in_onnx_export():
        return _Pad.apply(x)
    return torch.nn.functional.pad(x, (0, 1, 0, 1), mode="replicate")


def make_mc_cnn_fast(
    channels: int = 64, layers: int = 4, in_channels: int = 1, fcn: bool = True
) -> Any:
    """MC-CNN-fast: ``layers`` x [3x3 conv, ReLU except after the last], L2-normalised output."""
    nn = _torch().nn

    class McCnnFast(nn.Module):  # type: ignore[name-defined]  # torch is imported lazily
        def __init__(self) -> None:
            super().__init__()
            pad = 1 if fcn else 0
            self.convs = nn.ModuleList(
                nn.Conv2d(in_channels if i == 0 else channels, channels, 3, padding=pad)
                for i in range(layers)
            )

        def forward(self, x: Any) -> Any:
            for i, conv in enumerate(self.convs):
                x = conv(x)
                if i + 1 < len(self.convs):
                    x = nn.functional.relu(x)
            return _l2_normalize(x)

    return McCnnFast()


def make_ms_cnn(
    channels: int = 64,
    layers: int = 4,
    in_channels: int = 1,
    normalize: bool = True,
    fcn: bool = True,
) -> Any:
    """Multi-scale feature network: high-res branch (centre crop) and low-res branch (2x max-pool),
    each ``layers`` x [3x3 conv + BN + ReLU], concatenated (high first); L2-normalised for
    ms-cnn-lin (``normalize=True``), raw for ms-cnn-fcn."""
    nn = _torch().nn

    def branch(dilation: int) -> Any:
        mods: list[Any] = []
        for i in range(layers):
            pad = dilation if fcn else 0
            mods += [
                nn.Conv2d(
                    in_channels if i == 0 else channels, channels, 3, padding=pad, dilation=dilation
                ),
                nn.BatchNorm2d(channels),
                nn.ReLU(),
            ]
        return nn.Sequential(*mods)

    class MsCnn(nn.Module):  # type: ignore[name-defined]  # torch is imported lazily
        def __init__(self) -> None:
            super().__init__()
            self.high = branch(1)
            self.low = branch(2 if fcn else 1)

        def forward(self, x: Any) -> Any:
            if fcn:
                h = self.high(x)
                # Edge-pad one row/column at the bottom/right: pixel p pools p..p+1, size kept.
                p = nn.functional.max_pool2d(_edge_pad_bottom_right(x), 2, stride=1)
                lo = self.low(p)
            else:
                s = x.shape[-1]
                c0 = s // 4
                h = self.high(x[:, :, c0 : c0 + s // 2, c0 : c0 + s // 2])
                lo = self.low(nn.functional.max_pool2d(x, 2, stride=2))
            f = _torch().cat([h, lo], dim=1)
            return _l2_normalize(f) if normalize else f

    return MsCnn()


def make_fcn_head(feature_channels: int, hidden: int = 64, layers: int = 2) -> Any:
    """ms-cnn-fcn similarity head: 1x1 convs on ``cat([left, right], 1)`` (``2 * feature_channels``
    channels), ReLU between, one output channel (the similarity score)."""
    nn = _torch().nn
    mods: list[Any] = []
    c = 2 * feature_channels
    for _ in range(layers - 1):
        mods += [nn.Conv2d(c, hidden, 1), nn.ReLU()]
        c = hidden
    mods.append(nn.Conv2d(c, 1, 1))
    return nn.Sequential(*mods)
