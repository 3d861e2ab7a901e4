"""`uw-recon serve` under a short sustained load and a kill -9, checked with the Python `mcap`
package (the binary is the one `cargo test` builds: target/debug/uw-recon, or $UW_RECON)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("UW_RECON", ROOT / "target" / "debug" / "uw-recon"))


@pytest.fixture(scope="module")
def uw_recon():
    if not BIN.exists():
        pytest.fail(f"{BIN} is missing: run `cargo build -p uw-recon` (or `cargo test`) first, or set UW_RECON")
    return str(BIN)


def test_short_sustained_load_loses_nothing(uw_recon, tmp_path):
    # Property (the short version of benches/serve_load.py's 10-minute run): 15 s of pairs at
    # 4 pairs/s on loopback: every acknowledged pair is in a recording the mcap package reads,
    # the server drains on SIGTERM (exit 0), p99 latency is finite and the resident memory
    # stays under 1 GB.
    r = subprocess.run(
        [sys.executable, str(ROOT / "benches" / "serve_load.py"), "--bin", uw_recon, "--duration", "15", "--rate", "4", "--size", "160x120", "--matcher", "sgm-5", "--out", str(tmp_path / "load")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads((tmp_path / "load" / "report.json").read_text())
    assert rep["accepted"] >= 40 and rep["lost"] == 0 and rep["server_exit_code"] == 0, rep
    assert rep["processed"] >= rep["accepted"]
    assert rep["latency_s"]["p99"] is not None and rep["latency_s"]["p99"] < 30, rep["latency_s"]
    assert rep["rss_mb"]["max"] < 1024, rep["rss_mb"]


def test_kill_9_restart_and_mcap_readability(uw_recon, tmp_path):
    # Properties (benches/serve_faults.py, smaller): after kill -9 while recording and a
    # restart, every acknowledged id is in a recording that the mcap package reads to its end;
    # a cut input is processed up to its damage; an unwritable journal gives 503.
    r = subprocess.run(
        [sys.executable, str(ROOT / "benches" / "serve_faults.py"), "--bin", uw_recon, "--pairs", "12", "--out", str(tmp_path / "faults")],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads((tmp_path / "faults" / "report.json").read_text())
    k = rep["kill9"]
    assert k["accepted"] == 12 and not k["missing_ids"] and k["recordings_readable_by_mcap"] and k["exit_code_after_sigterm"] == 0, k
    t = rep["truncated_input"]
    assert t["exit_code"] == 0 and t["damage"] and 0 < t["processed"] < 12, t
    u = rep["unwritable_journal"]
    assert (u["before"], u["while_unwritable"], u["after"]) == (202, 503, 202) and "cannot journal" in u["reason"], u
