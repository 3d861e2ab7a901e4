"""A device or runtime failure reaches Python as `uwcore.DeviceError`, not as a parameter or
numerical error, whatever its message says.

The failure is made without a GPU: ONNX Runtime explicitly requested (`backend="ort"`) while
`ORT_DYLIB_PATH` points at a file that is not a library (dlopen fails), or at no file at all.
ONNX Runtime is loaded once per process, so each case runs in a child interpreter.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import uwcore

CHILD = """
import json, sys
import numpy as np
import uwcore
grey = np.zeros((32, 64), np.uint8)
rgb = np.zeros((32, 64, 3), np.uint8)
out = {}
for name, call in [
    ("cnn_features", lambda: uwcore.cnn_features(grey, matcher="mc-cnn-fast", backend="ort")),
    ("segment", lambda: uwcore.segment(rgb, backend="ort")),
]:
    try:
        call()
        out[name] = ["no error", ""]
    except Exception as e:
        out[name] = [type(e).__name__, str(e), isinstance(e, uwcore.UwError)]
json.dump(out, sys.stdout)
"""


def run_child(ort_dylib_path: str) -> dict[str, list[object]]:
    env = dict(os.environ, ORT_DYLIB_PATH=ort_dylib_path)
    p = subprocess.run(
        [sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, timeout=120
    )
    assert p.returncode == 0, p.stderr
    out: dict[str, list[object]] = json.loads(p.stdout)
    return out


@pytest.mark.parametrize("library", ["not-a-library", "missing"])
def test_unloadable_onnx_runtime_is_a_device_error(tmp_path: Path, library: str) -> None:
    """Both the feature network and the U-Net, on an ONNX Runtime that cannot be loaded, raise
    DeviceError (a UwError, not InvalidParameterError or NumericalError) naming the backend."""
    path = tmp_path / "libonnxruntime.so.1"
    if library == "not-a-library":
        path.write_text("this is not a shared library\n")
    out = run_child(str(path))
    for name, (kind, message, *base) in out.items():
        assert kind == "DeviceError", (name, kind, message)
        assert base == [True], (name, "DeviceError derives from UwError")
        assert "ort" in str(message) and str(path) in str(message), (name, message)


def test_device_error_is_exported() -> None:
    """The class is public, typed in the stubs and a UwError subclass (catchable as UwError)."""
    assert issubclass(uwcore.DeviceError, uwcore.UwError)
    assert not issubclass(uwcore.DeviceError, uwcore.NumericalError)
    assert "DeviceError" in uwcore.__all__
