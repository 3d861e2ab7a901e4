"""Fault script for `uw-recon serve` and `process` (loopback only; every loop is bounded).

    python benches/serve_faults.py [--bin target/release/uw-recon] [--pairs 40] [--out out/faults] [--mount-tmpfs]

1. kill -9 while pairs are being recorded: the recording the killed server was writing is read
   with the Python `mcap` package as it is (a streaming read up to the cut), the server is
   restarted on the same folder, and every acknowledged id must end up in a recording that the
   `mcap` package reads completely.
2. A truncated MCAP input: `uw-recon process` on the sequence cut at 50 % reads up to the cut
   and says where.
3. A full disk (with `--mount-tmpfs`, as root): with `--out` on a 24 MB tmpfs pairs are sent until the
   journal cannot take more: those get 503 with the reason, already queued pairs go on; after
   space is freed pairs are accepted again. An unwritable journal folder (a file in its place)
   is checked the same way without a mount.

Prints a JSON report of each case.
"""

from __future__ import annotations

import argparse
import http.client
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

ROOT = Path(__file__).resolve().parent.parent


def multipart(files: dict[str, bytes], stamp: int) -> tuple[str, bytes]:
    b = "uwfault" + uuid.uuid4().hex
    body = bytearray()
    for name, data in list(files.items()) + [
        ("left_stamp_ns", str(stamp).encode()),
        ("right_stamp_ns", str(stamp + 100_000).encode()),
    ]:
        body += (
            f'--{b}\r\nContent-Disposition: form-data; name="{name}"; filename="{name}"\r\n\r\n'.encode()
            + data
            + b"\r\n"
        )
    body += f"--{b}--\r\n".encode()
    return f"multipart/form-data; boundary={b}", bytes(body)


class Srv:
    def __init__(self, bin_: str, rig: Path, out: Path, *extra: str):
        self.p = subprocess.Popen(
            [
                bin_,
                "serve",
                "--listen",
                "127.0.0.1:0",
                "--no-live",
                "--rig",
                str(rig),
                "--out",
                str(out),
                *extra,
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        first = json.loads(self.p.stdout.readline())
        self.host, port = first["listening"].rsplit(":", 1)
        self.port = int(port)

    def req(
        self, method: str, path: str, body: bytes = b"", ct: str | None = None
    ) -> tuple[int, dict]:
        c = http.client.HTTPConnection(self.host, self.port, timeout=60)
        c.request(method, path, body=body, headers={"Content-Type": ct} if ct else {})
        r = c.getresponse()
        data = r.read()
        c.close()
        try:
            return r.status, json.loads(data)
        except ValueError:
            return r.status, {}

    def post(self, files: dict[str, bytes], stamp: int) -> tuple[int, dict]:
        ct, body = multipart(files, stamp)
        return self.req("POST", "/v1/pairs", body, ct)

    def wait_done(self, ids: list[int], timeout: float = 600) -> bool:
        t = time.monotonic()
        for i in ids:
            while self.req("GET", f"/v1/pairs/{i}")[1].get("status") != "done":
                if time.monotonic() - t > timeout:
                    return False
                time.sleep(0.1)
        return True

    def term(self) -> int:
        self.p.send_signal(signal.SIGTERM)
        return self.p.wait(timeout=600)


def read_ids(rec_dir: Path) -> tuple[set[int], bool]:
    ids, ok = set(), True
    for rec in sorted(rec_dir.glob("*.mcap")):
        try:
            with open(rec, "rb") as f:
                for _, _, m in make_reader(f).iter_messages(topics=["/metrics"]):
                    ids.add(json.loads(m.data)["index"])
        except Exception:
            ok = False
    return ids, ok


def stream_count(path: Path) -> tuple[int, str | None]:
    """Messages a streaming read gets from a (possibly cut) recording, and how it ended."""
    n, end = 0, None
    try:
        with open(path, "rb") as f:
            for rec in StreamReader(f, skip_magic=False).records:
                if type(rec).__name__ == "Message":
                    n += 1
    except Exception as e:
        end = f"{type(e).__name__}: {e}"
    return n, end


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--bin", default=str(ROOT / "target" / "release" / "uw-recon"))
    p.add_argument("--pairs", type=int, default=40)
    p.add_argument("--out", type=Path, default=ROOT / "out" / "faults")
    p.add_argument(
        "--mount-tmpfs", action="store_true", help="also fill a 24 MB tmpfs (needs root)"
    )
    a = p.parse_args()
    shutil.rmtree(a.out, ignore_errors=True)
    a.out.mkdir(parents=True)
    scene = a.out / "scene"
    subprocess.run(
        [a.bin, "synth", "scene", "--scene", "fish", "--size", "320x240", "--out", str(scene)],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    files = {
        k: (scene / f).read_bytes()
        for k, f in [
            ("left", "left.png"),
            ("right", "right.png"),
            ("left_mask", "mask.png"),
            ("right_mask", "mask_right.png"),
        ]
    }
    rig = scene / "rig.json"
    report: dict = {}

    # 1. kill -9 during recording, restart.
    out = a.out / "kill"
    s = Srv(a.bin, rig, out, "--queue", str(a.pairs), "--workers", "1")
    ids = []
    for i in range(a.pairs):
        st, j = s.post(files, 1_767_225_600_000_000_000 + i * 33_333_333)
        if st == 202:
            ids.append(j["id"])
    time.sleep(1.0)
    done_before = s.req("GET", "/v1/status")[1]["processed"]
    s.p.send_signal(signal.SIGKILL)
    s.p.wait()
    cut = sorted((out / "recordings").glob("*.mcap"))
    as_is = {c.name: stream_count(c) for c in cut}
    s = Srv(a.bin, rig, out)
    ok = s.wait_done(ids)
    code = s.term()
    got, readable = read_ids(out / "recordings")
    report["kill9"] = {
        "accepted": len(ids),
        "processed_before_kill": done_before,
        "cut_recording_streamed_as_is": as_is,
        "all_done_after_restart": ok,
        "missing_ids": sorted(set(ids) - got),
        "recordings_readable_by_mcap": readable,
        "exit_code_after_sigterm": code,
    }

    # 2. A truncated MCAP input to `process`.
    seq = a.out / "seq.mcap"
    subprocess.run(
        [
            a.bin,
            "synth",
            "sequence",
            "--frames",
            "12",
            "--size",
            "320x240",
            "--supersample",
            "1",
            "--out",
            str(seq),
        ],
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    data = seq.read_bytes()
    cutp = a.out / "seq_cut.mcap"
    cutp.write_bytes(data[: len(data) // 2])
    r = subprocess.run(
        [a.bin, "process", str(cutp), "--out", str(a.out / "cut_result.mcap"), "--json"],
        capture_output=True,
        text=True,
    )
    j = json.loads(r.stdout) if r.returncode == 0 else {}
    report["truncated_input"] = {
        "exit_code": r.returncode,
        "processed": j.get("processed"),
        "pairs": j.get("pairs"),
        "damage": j.get("damage"),
    }

    # 3a. An unwritable journal folder.
    out = a.out / "unwritable"
    s = Srv(a.bin, rig, out)
    st1, j1 = s.post(files, 1)
    pending = out / "journal" / "pending"
    shutil.rmtree(pending)
    pending.write_text("in the way")
    st2, j2 = s.post(files, 2)
    pending.unlink()
    pending.mkdir()
    st3, j3 = s.post(files, 3)
    ok = s.wait_done([j["id"] for j in (j1, j3) if "id" in j])
    s.term()
    report["unwritable_journal"] = {
        "before": st1,
        "while_unwritable": st2,
        "reason": j2.get("error"),
        "after": st3,
        "accepted_pairs_done": ok,
    }

    # 3b. A full disk (tmpfs), where mounting is allowed.
    mnt = a.out / "tmpfs"
    mnt.mkdir()
    if (
        a.mount_tmpfs
        and os.geteuid() == 0
        and subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=24m", "tmpfs", str(mnt)], capture_output=True
        ).returncode
        == 0
    ):
        try:
            s = Srv(a.bin, rig, mnt / "srv", "--queue", "64", "--workers", "1")
            codes: dict[int, int] = {}
            reasons = set()
            accepted = []
            for i in range(200):
                st, j = s.post(files, 10 + i)
                codes[st] = codes.get(st, 0) + 1
                if st == 202:
                    accepted.append(j["id"])
                elif st == 503:
                    reasons.add(j.get("error", "")[:160])
                    if codes[st] >= 5:
                        break
            # Free space: drop the recordings written so far (a user moving them away).
            status_full = s.req("GET", "/v1/status")[1]
            for f in (mnt / "srv" / "recordings").glob("*.mcap"):
                f.unlink()
            time.sleep(2.0)
            st_after, j_after = s.post(files, 99_999)
            s.term()
            report["disk_full"] = {
                "codes": codes,
                "reasons": sorted(reasons),
                "accepted": len(accepted),
                "status_when_full": {
                    k: status_full.get(k)
                    for k in ["queue_depth", "accepted", "processed", "last_error"]
                },
                "after_freeing": st_after,
            }
        finally:
            subprocess.run(["umount", str(mnt)], check=False)
    else:
        report["disk_full"] = "skipped (give --mount-tmpfs, as root)"
    print(json.dumps(report, indent=1))
    (a.out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    k = report["kill9"]
    return 0 if not k["missing_ids"] and k["recordings_readable_by_mcap"] else 1


if __name__ == "__main__":
    sys.exit(main())
