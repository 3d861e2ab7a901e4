"""The type stubs (`python/uwcore/_uwcore.pyi`) match the compiled module.

`mypy.stubtest` imports `uwcore._uwcore` and compares every public name, signature (parameter
names, kinds, defaults) and class member with the stub. The second test shows the check bites: a
copy of the stubs with one function and one record attribute removed must fail, naming both.
"""

import os
import subprocess
import sys
from pathlib import Path

STUBS = Path(__file__).resolve().parents[2] / "python" / "uwcore"
ALLOWLIST = Path(__file__).with_name("stubtest_allowlist.txt")


def stubtest(mypy_path: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    # One cache for all runs (numpy's stubs dominate the time); outside the source tree.
    env["MYPY_CACHE_DIR"] = str(Path(sys.prefix) / ".mypy_cache")
    if mypy_path is not None:
        env["MYPYPATH"] = str(mypy_path)
    return subprocess.run(
        # Every pyo3 class is a "disjoint base" (PEP 800): a layout fact, not API; not checked.
        [
            sys.executable,
            "-m",
            "mypy.stubtest",
            "uwcore._uwcore",
            "--mypy-config-file",
            os.devnull,
            "--ignore-disjoint-bases",
            "--allowlist",
            str(ALLOWLIST),
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )


def test_stubs_match_the_compiled_module() -> None:
    # Property: stubtest finds no difference between _uwcore.pyi and uwcore._uwcore.
    r = stubtest()
    assert r.returncode == 0, r.stdout + r.stderr


def test_stubtest_catches_a_missing_stub(tmp_path: Path) -> None:
    # Property: with `def score(` and the `Reconstruction.points` property removed from a copy of
    # the stubs, stubtest fails and names both (so a function or attribute added to the module
    # without its stub fails the suite).
    pkg = tmp_path / "uwcore"
    pkg.mkdir()
    for name in ("__init__.py", "py.typed"):
        (pkg / name).write_text((STUBS / name).read_text())
    text = (STUBS / "_uwcore.pyi").read_text()
    start = text.index("\ndef score(")
    cut = text[:start] + text[text.index("\n\n", start) :]
    cut = cut.replace(
        '    @property\n    def points(self) -> _F64:\n        """(N, 3) metres, raw left camera frame."""\n',
        "",
        1,
    )
    assert cut.count("def score(") == 0 and len(cut) < len(text) - 200
    (pkg / "_uwcore.pyi").write_text(cut)
    r = stubtest(tmp_path)
    out = r.stdout + r.stderr
    assert r.returncode != 0, out
    assert "uwcore._uwcore.score" in out, out
    assert "uwcore._uwcore.Reconstruction.points" in out, out
