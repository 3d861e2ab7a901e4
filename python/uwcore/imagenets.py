"""PyTorch definitions of the image networks: the segmentation U-Net and the multi-scale texture
restoration network (the paper's bubble and pattern removal CNN).

Both take ``[B, 3, H, W]`` float32 = RGB / 255 - 0.5 and use only operators that ``uw-gpu`` runs
(Conv, BatchNormalization (folded at load), Relu, MaxPool 2x2/2, AveragePool 2x2/2, Resize x2,
Concat, Add, Softmax over channels).

- :func:`make_unet`: ``levels`` resolution levels (``levels - 1`` 2x2 max-pools), two 3x3
  conv + BN + ReLU per level, bilinear x2 upsampling and concatenation with the skip in the
  decoder, a 1x1 conv to 2 logits (background, target). ``softmax=True`` (the exported form)
  appends a softmax over the two channels; H and W must be multiples of ``2**(levels-1)``.
  ``in_channels=6`` is the stereo-cue form: the rectified left view's 3 channels, then the
  rectified right view's (same encoding), so that depth can separate the target from what
  stands behind it.
- :func:`make_restore_net`: the image at three resolutions (full, 1/2, 1/4 by 2x2 average
  pooling), each through its own small CNN; each coarse branch's output features are upsampled
  x2 (bilinear) and concatenated with the next finer image; the finest branch predicts a
  correction added to the input (``out = x + r``). H and W must be multiples of 4.

torch is imported lazily so that importing ``uwcore`` does not need it.
"""

from __future__ import annotations

from typing import Any


def _block(nn: Any, c_in: int, c_out: int, n: int = 2) -> Any:
    layers: list[Any] = []
    for i in range(n):
        layers += [
            nn.Conv2d(c_in if i == 0 else c_out, c_out, 3, padding=1, bias=False),
            nn.BatchNorm2d(c_out),
            nn.ReLU(inplace=True),
        ]
    return nn.Sequential(*layers)


def unet_channels(levels: int, base: int, cap: int) -> list[int]:
    """Channels per level: ``base * 2**l`` capped at ``cap``."""
    return [min(cap, base * 2**i) for i in range(levels)]


def make_unet(
    levels: int = 5, base: int = 12, cap: int = 96, softmax: bool = False, in_channels: int = 3
) -> Any:
    """The segmentation U-Net (see the module doc); ``in_channels`` 3 (left view) or 6 (left and
    right views)."""
    import torch
    import torch.nn.functional as F
    from torch import nn

    if not 2 <= levels <= 6:
        raise ValueError(f"levels {levels}: use 2..6")
    if in_channels not in (3, 6):
        raise ValueError(f"in_channels {in_channels}: use 3 (left view) or 6 (left + right)")
    ch = unet_channels(levels, base, cap)

    class UNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.levels = levels
            self.softmax = softmax
            self.down = nn.ModuleList(
                [_block(nn, in_channels if i == 0 else ch[i - 1], ch[i]) for i in range(levels)]
            )
            self.up = nn.ModuleList(
                [_block(nn, ch[i + 1] + ch[i], ch[i]) for i in range(levels - 1)]
            )
            self.out = nn.Conv2d(ch[0], 2, 1)

        def forward(self, x: Any) -> Any:
            skips = []
            for i, blk in enumerate(self.down):
                if i > 0:
                    x = F.max_pool2d(x, 2)
                x = blk(x)
                skips.append(x)
            for i in reversed(range(self.levels - 1)):
                x = F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)
                x = self.up[i](torch.cat([x, skips[i]], 1))
            y = self.out(x)
            return torch.softmax(y, 1) if self.softmax else y

    return UNet()


def make_restore_net(
    channels: int = 24, layers: int = 4, coarse_channels: int = 24, coarse_layers: int | None = None
) -> Any:
    """The multi-scale restoration network (see the module doc); ``coarse_layers`` (default
    ``layers``) is the depth of the 1/4 branch, whose receptive field sees the context (is the
    pattern on, how much light did it add)."""
    import torch
    import torch.nn.functional as F
    from torch import nn

    def branch(c_in: int, c: int, n: int = layers) -> Any:
        return _block(nn, c_in, c, n)

    class RestoreNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.b4 = branch(3, coarse_channels, layers if coarse_layers is None else coarse_layers)
            self.b2 = branch(3 + coarse_channels, coarse_channels)
            self.b1 = branch(3 + coarse_channels, channels)
            self.out = nn.Conv2d(channels, 3, 3, padding=1)
            nn.init.zeros_(self.out.weight)
            assert self.out.bias is not None
            nn.init.zeros_(self.out.bias)

        def forward(self, x: Any) -> Any:
            x2 = F.avg_pool2d(x, 2)
            x4 = F.avg_pool2d(x2, 2)
            f = self.b4(x4)
            f = F.interpolate(f, scale_factor=2, mode="bilinear", align_corners=False)
            f = self.b2(torch.cat([x2, f], 1))
            f = F.interpolate(f, scale_factor=2, mode="bilinear", align_corners=False)
            f = self.b1(torch.cat([x, f], 1))
            return x + self.out(f)

    return RestoreNet()
