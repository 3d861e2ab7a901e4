"""Writes the small random-weight ONNX fixtures of crates/uw-gpu/tests/data/ (seeded, so a re-run
gives the same networks). Needs torch (not a test dependency: the fixtures are committed).

    .venv/bin/pip install torch onnx && .venv/bin/python scripts/export_onnx_fixtures.py

The model definitions are python/uwcore/nets.py, loaded by path so that the compiled uwcore
extension need not be built for this.
"""

from __future__ import annotations

import argparse
import importlib.util
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("uwcore_nets", ROOT / "python/uwcore/nets.py")
assert _spec is not None and _spec.loader is not None
nets = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(nets)


def _randomize_bn(model: object, gen: object) -> None:
    """Gives every BatchNorm non-trivial statistics so that folding it is actually tested."""
    torch = nets._torch()
    for m in model.modules():  # type: ignore[attr-defined]
        if isinstance(m, torch.nn.BatchNorm2d):
            c = m.num_features
            with torch.no_grad():
                m.weight.copy_(0.5 + torch.rand(c, generator=gen))
                m.bias.copy_(0.1 * torch.randn(c, generator=gen))
                m.running_mean.copy_(0.1 * torch.randn(c, generator=gen))
                m.running_var.copy_(0.5 + torch.rand(c, generator=gen))


def export(model: object, in_channels: int, path: pathlib.Path, gen: object) -> None:
    torch = nets._torch()
    _randomize_bn(model, gen)
    model.eval()  # type: ignore[attr-defined]
    x = torch.rand(1, in_channels, 24, 20, generator=gen)
    path.parent.mkdir(parents=True, exist_ok=True)
    # Legacy exporter: it honours the LpNormalization symbolic; PRESERVE keeps BatchNormalization
    # nodes (EVAL would fold them into the convs itself, and we want to test our folding).
    torch.onnx.export(
        model,
        (x,),
        str(path),
        dynamo=False,
        input_names=["image"],
        output_names=["features"],
        dynamic_axes={"image": {2: "height", 3: "width"}, "features": {2: "height", 3: "width"}},
        opset_version=17,
        training=torch.onnx.TrainingMode.PRESERVE,
        do_constant_folding=True,
    )
    print(f"{path.relative_to(ROOT)}: {path.stat().st_size} bytes")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=pathlib.Path, default=ROOT / "crates/uw-gpu/tests/data")
    args = ap.parse_args()
    torch = nets._torch()
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(20261214)
    # MC-CNN-fast at full width (64 channels, 4 layers: 445 kB); multi-scale at 32 channels to keep
    # the files small (the code paths do not depend on the channel count).
    export(nets.make_mc_cnn_fast(64, 4), 1, args.out / "mc-cnn-fast.onnx", gen)
    export(nets.make_ms_cnn(32, 4, normalize=True), 1, args.out / "ms-cnn-lin.onnx", gen)
    export(nets.make_ms_cnn(32, 4, normalize=False), 1, args.out / "ms-cnn-fcn.onnx", gen)
    export(nets.make_fcn_head(64, 64, 3), 128, args.out / "ms-cnn-fcn-head.onnx", gen)


if __name__ == "__main__":
    main()
