"""`uw-recon serve` under a short sustained load and a kill -9, checked with the Python `mcap`
package (the binary is the one `cargo test` builds: target/debug/uw-recon, or $UW_RECON)."""

import http.client
import json
import os
import signal
import struct
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("UW_RECON", ROOT / "target" / "debug" / "uw-recon"))


@pytest.fixture(scope="module")
def uw_recon():
    if not BIN.exists():
        pytest.fail(
            f"{BIN} is missing: run `cargo build -p uw-recon` (or `cargo test`) first, or set UW_RECON"
        )
    return str(BIN)


def test_short_sustained_load_loses_nothing(uw_recon, tmp_path):
    # Property (the short version of benches/serve_load.py's 10-minute run): 15 s of pairs at
    # 4 pairs/s on loopback: every acknowledged pair is in a recording the mcap package reads,
    # the server drains on SIGTERM (exit 0), p99 latency is finite and the resident memory
    # stays under 1 GB.
    r = subprocess.run(
        [
            sys.executable,
            str(ROOT / "benches" / "serve_load.py"),
            "--bin",
            uw_recon,
            "--duration",
            "15",
            "--rate",
            "4",
            "--size",
            "160x120",
            "--matcher",
            "sgm-5",
            "--out",
            str(tmp_path / "load"),
        ],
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
    # after kill -9 at 3 random moments of bursts on one folder, every acknowledged id is
    # recorded exactly once; a cut input is processed up to its damage; an unwritable journal
    # gives 503; a PNG claiming 16000x16000 pixels is refused from its header with the peak
    # memory below 3 RGB frames above idle; 40 trickling connections do not slow /healthz past
    # 100 ms (p99) nor stop a pair a second being acknowledged; the request-smuggling set is
    # answered as RFC 9112 says.
    r = subprocess.run(
        [
            sys.executable,
            str(ROOT / "benches" / "serve_faults.py"),
            "--bin",
            uw_recon,
            "--pairs",
            "12",
            "--kills",
            "3",
            "--trickle",
            "40",
            "--trickle-s",
            "4",
            "--out",
            str(tmp_path / "faults"),
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads((tmp_path / "faults" / "report.json").read_text())
    k = rep["kill9"]
    assert (
        k["accepted"] == 12
        and not k["missing_ids"]
        and k["recordings_readable_by_mcap"]
        and k["exit_code_after_sigterm"] == 0
    ), k
    k = rep["kills"]
    assert (
        k["acknowledged"] > 0
        and not k["lost"]
        and not k["duplicates"]
        and k["recordings_readable_by_mcap"]
        and k["exit_code_after_sigterm"] == 0
    ), k
    t = rep["truncated_input"]
    assert t["exit_code"] == 0 and t["damage"] and 0 < t["processed"] < 12, t
    u = rep["unwritable_journal"]
    assert (u["before"], u["while_unwritable"], u["after"]) == (
        202,
        503,
        202,
    ) and "cannot journal" in u["reason"], u
    b = rep["bomb"]
    assert b["status"] == 400 and "16000x16000" in b["error"] and b["within_goal"], b
    tr = rep["trickle"]
    assert tr["within_goal"] and tr["healthz"]["codes"] == {"200": tr["healthz"]["requests"]}, tr
    assert all(row["as_rfc_says"] for row in rep["framing"].values()), rep["framing"]


def test_power_cut_loses_no_acknowledged_pair(uw_recon, tmp_path):
    # Property (benches/serve_powercut.py, smaller): the server's file calls, recorded by
    # strace over two runs and cut at 10 points, leave in each of the three states (only what
    # was fsynced; the names but only fsynced bytes; everything written) a folder on which a
    # restarted server finishes every pair acknowledged before the cut, records each exactly
    # once and leaves every recording readable by the mcap package.
    r = subprocess.run(
        [
            sys.executable,
            str(ROOT / "benches" / "serve_powercut.py"),
            "--bin",
            uw_recon,
            "--pairs",
            "6",
            "--cuts",
            "10",
            "--out",
            str(tmp_path / "cut"),
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    rep = json.loads((tmp_path / "cut" / "report.json").read_text())
    assert r.returncode == 0, rep
    assert rep["cut_points"] >= 10 and rep["states_checked"] == 3 * rep["cut_points"], rep
    assert (
        rep["lost_total"] == 0 and rep["duplicates_total"] == 0 and rep["unreadable_total"] == 0
    ), rep
    assert all(
        run["acked"] == 6 and not run["acks_not_in_trace"] and not run["not_modelled"]
        for run in rep["runs"]
    ), rep["runs"]
    assert rep["acknowledged_at_cuts"]["max"] > rep["acknowledged_at_cuts"]["min"], rep


def test_live_view_speaks_the_foxglove_websocket_protocol(uw_recon, tmp_path):
    # Property: what the Foxglove app sees. A client that offers the Foxglove SDK subprotocol is
    # accepted with it, is told the server's name, is advertised the recording's topics
    # (/rectified/left, /disparity, /cloud, /metrics, ...) with their schemas once pairs flow,
    # and after subscribing receives each processed pair's messages as binary MessageData
    # frames (opcode 1, subscription id, log time): the /metrics payload is the JSON of a pair
    # the server acknowledged, and its log time is that pair's left stamp.
    from websockets.sync.client import connect

    scene = tmp_path / "scene"
    subprocess.run(
        [uw_recon, "synth", "scene", "--scene", "fish", "--size", "160x120", "--out", str(scene)],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    srv = subprocess.Popen(
        [
            uw_recon,
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--live",
            "127.0.0.1:0",
            "--rig",
            str(scene / "rig.json"),
            "--out",
            str(tmp_path / "srv"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        first = json.loads(srv.stdout.readline())
        host, port = first["listening"].rsplit(":", 1)
        files = {
            k: (scene / f).read_bytes()
            for k, f in [
                ("left", "left.png"),
                ("right", "right.png"),
                ("left_mask", "mask.png"),
                ("right_mask", "mask_right.png"),
            ]
        }

        def post(stamp: int) -> int:
            b = "uwlive" + uuid.uuid4().hex
            body = bytearray()
            for name, data in list(files.items()) + [
                ("left_stamp_ns", str(stamp).encode()),
                ("right_stamp_ns", str(stamp).encode()),
            ]:
                body += (
                    f'--{b}\r\nContent-Disposition: form-data; name="{name}"; filename="{name}"\r\n\r\n'.encode()
                    + data
                    + b"\r\n"
                )
            body += f"--{b}--\r\n".encode()
            c = http.client.HTTPConnection(host, int(port), timeout=60)
            c.request(
                "POST",
                "/v1/pairs",
                body=bytes(body),
                headers={"Content-Type": f"multipart/form-data; boundary={b}"},
            )
            r = c.getresponse()
            status, data = r.status, r.read()
            c.close()
            assert status == 202, data
            return json.loads(data)["id"]

        with connect(
            f"ws://{first['live']}/", subprotocols=["foxglove.sdk.v1"], open_timeout=30
        ) as ws:
            assert ws.subprotocol == "foxglove.sdk.v1"
            info = json.loads(ws.recv(timeout=30))
            assert info["op"] == "serverInfo" and info["name"] == "uw-recon serve", info
            # Channels appear with the first pair processed while a client is connected.
            channels: dict[str, dict] = {}
            stamp = 1_767_225_600_000_000_000
            deadline = time.monotonic() + 120
            post(stamp)
            while "/metrics" not in channels:
                assert time.monotonic() < deadline, (
                    f"no /metrics channel advertised; got {sorted(channels)}"
                )
                m = ws.recv(timeout=120)
                if isinstance(m, str) and json.loads(m)["op"] == "advertise":
                    for ch in json.loads(m)["channels"]:
                        channels[ch["topic"]] = ch
            for topic in [
                "/rectified/left",
                "/rectified/right",
                "/disparity",
                "/cloud",
                "/mesh",
                "/tf",
            ]:
                assert topic in channels, (topic, sorted(channels))
            assert (
                channels["/cloud"]["schemaName"] == "foxglove.PointCloud"
                and channels["/disparity"]["schemaName"] == "foxglove.RawImage"
            ), channels
            subs = {i: ch["topic"] for i, ch in enumerate(channels.values(), start=1)}
            ws.send(
                json.dumps(
                    {
                        "op": "subscribe",
                        "subscriptions": [
                            {"id": i, "channelId": channels[t]["id"]} for i, t in subs.items()
                        ],
                    }
                )
            )
            time.sleep(0.5)
            stamp2 = stamp + 33_333_333
            pid = post(stamp2)
            got: dict[str, int] = {}
            while "/metrics" not in got or "/cloud" not in got:
                assert time.monotonic() < deadline, f"no messages on /metrics and /cloud; got {got}"
                m = ws.recv(timeout=120)
                if isinstance(m, bytes):
                    op, sub, log_time = struct.unpack_from("<BIQ", m)
                    assert op == 1, op
                    topic = subs[sub]
                    got[topic] = len(m) - 13
                    if topic == "/metrics":
                        d = json.loads(m[13:])
                        assert d["index"] == pid and log_time == stamp2, (d, log_time)
            assert got["/cloud"] > 1000, got
    finally:
        srv.send_signal(signal.SIGTERM)
        srv.wait(timeout=300)
        srv.stdout.close()
