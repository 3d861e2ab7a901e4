"""ONNX export of a trained network, as ``uw-gpu`` and ONNX Runtime load it, and a parity check.

:func:`export_onnx` uses PyTorch's TorchScript-based exporter (``dynamo=False``): it honours the
custom symbolics of ``uwcore.nets`` (``LpNormalization``, constant-pad ``Pad``), keeps
``BatchNormalization`` nodes by default (``uw-gpu`` folds them into the convolutions; it is
tested) and makes height and width dynamic. In torch 2.15 this exporter needs the ``onnx``
package; the dynamo exporter (not used) would need ``onnxscript`` too. :func:`check_onnx` runs the
file with ONNX Runtime on CPU and compares with PyTorch.
"""

from __future__ import annotations

import hashlib
import pathlib
from collections.abc import Sequence
from typing import Any


def export_onnx(
    model: Any,
    example: Any | tuple[Any, ...],
    path: str | pathlib.Path,
    input_names: Sequence[str] = ("image",),
    output_names: Sequence[str] = ("features",),
    dynamic_hw: bool = True,
    opset: int = 17,
    keep_batchnorm: bool = True,
) -> pathlib.Path:
    """Exports ``model`` (put in eval mode) traced on ``example`` (a tensor or a tuple) to
    ``path``; with ``dynamic_hw``, axes 2 and 3 of every input and output are dynamic
    (``height``, ``width``). Returns the path."""
    import torch

    out = pathlib.Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    args = example if isinstance(example, tuple) else (example,)
    model.eval()
    dyn = (
        {n: {2: "height", 3: "width"} for n in [*input_names, *output_names]}
        if dynamic_hw
        else None
    )
    torch.onnx.export(
        model,
        args,
        str(out),
        dynamo=False,
        input_names=list(input_names),
        output_names=list(output_names),
        dynamic_axes=dyn,
        opset_version=opset,
        training=torch.onnx.TrainingMode.PRESERVE
        if keep_batchnorm
        else torch.onnx.TrainingMode.EVAL,
        do_constant_folding=True,
    )
    return out


def check_onnx(
    path: str | pathlib.Path,
    model: Any,
    example: Any | tuple[Any, ...],
    atol: float = 1e-4,
    rtol: float = 1e-3,
) -> float:
    """Checks the file with ``onnx.checker``, runs it with ONNX Runtime (CPU) on ``example`` and
    compares every output with ``model``'s; returns the largest absolute difference and raises
    ``AssertionError`` with it when beyond ``atol + rtol·|torch|``."""
    import numpy as np
    import onnx
    import onnxruntime as ort
    import torch

    onnx.checker.check_model(onnx.load(str(path)))
    args = example if isinstance(example, tuple) else (example,)
    model.eval()
    with torch.no_grad():
        want = model(*args)
    want_list = [want] if isinstance(want, torch.Tensor) else list(want)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    feeds = {i.name: a.detach().cpu().numpy() for i, a in zip(sess.get_inputs(), args)}
    got = sess.run(None, feeds)
    worst = 0.0
    for w, g in zip(want_list, got):
        w = w.detach().cpu().numpy()
        if w.shape != g.shape:
            raise AssertionError(f"{path}: output shape {g.shape} vs PyTorch {w.shape}")
        diff = np.abs(w - g)
        worst = max(worst, float(diff.max()) if diff.size else 0.0)
        if not np.all(diff <= atol + rtol * np.abs(w)):
            raise AssertionError(
                f"{path}: ONNX Runtime differs from PyTorch by up to {float(diff.max()):.3g} (atol {atol}, rtol {rtol})"
            )
    return worst


def sha256(path: str | pathlib.Path) -> str:
    """Hex SHA-256 of a file (for model cards)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
