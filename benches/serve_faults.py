"""Fault and hostile-client script for `uw-recon serve` and `process` (loopback only; every loop
is bounded).

    python benches/serve_faults.py [--bin target/release/uw-recon] [--pairs 40] [--out out/faults]
        [--cases all|kill9,kills,truncated,unwritable,diskfull,bomb,trickle,framing] [--kills 20]
        [--trickle 200] [--trickle-s 30] [--mount-tmpfs]

1. kill9: kill -9 while pairs are being recorded: the recording the killed server was writing
   is read with the Python `mcap` package as it is (a streaming read up to the cut), the server
   is restarted on the same folder, and every acknowledged id must end up in a recording that
   the `mcap` package reads completely.
2. kills: `--kills` times, a burst of pairs from four clients and a kill -9 at a random moment
   of it, on the same folder; then a restart, a drain, and every acknowledged id must be in the
   recordings exactly once (0 lost, 0 duplicates), every recording readable.
3. truncated: `uw-recon process` on a sequence cut at 50 % reads up to the cut and says where.
4. unwritable / diskfull: an unwritable journal folder (a file in its place), and with
   `--mount-tmpfs` (as root) `--out` on a 24 MB tmpfs: pairs that cannot be journaled get 503
   with the reason, queued pairs go on, pairs are accepted again once there is room.
5. bomb: a 250 kB PNG that declares 16000 x 16000 grey pixels, posted as both views of a
   640 x 480 rig: 400 from the header, and the server's peak resident memory (VmHWM) stays
   below 3 RGB frames of the rig above its idle peak.
6. trickle: `--trickle` connections send `POST /v1/pairs HTTP/1.1` and then one byte every 2 s
   (reconnecting when cut off) for `--trickle-s` seconds, while a well-behaved client asks
   `/healthz` every 50 ms (p50, p99, max) and posts a pair every second (all acknowledged?).
7. framing: the request-smuggling set (Content-Length with Transfer-Encoding, two lengths, a
   GET with a body, pipelined requests, obs-fold, whitespace before a colon, a transfer coding
   other than chunked, no Host) on raw sockets: the answers and whether the connection closed,
   against what RFC 9112 asks.

The power cut (fsync discipline) is benches/serve_powercut.py. Prints a JSON report of each
case; exits 1 if a checked goal is missed.
"""

from __future__ import annotations

import argparse
import http.client
import json
import os
import random
import re
import shutil
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import uuid
import zlib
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
    counts, ok = read_id_counts(rec_dir)
    return set(counts), ok


def read_id_counts(rec_dir: Path) -> tuple[dict[int, int], bool]:
    """How many times each id is in the recordings (every message read), and whether all read."""
    counts: dict[int, int] = {}
    ok = True
    for rec in sorted(rec_dir.glob("*.mcap")):
        try:
            with open(rec, "rb") as f:
                for _, ch, m in make_reader(f).iter_messages():
                    if ch.topic == "/metrics":
                        i = json.loads(m.data)["index"]
                        counts[i] = counts.get(i, 0) + 1
        except Exception:
            ok = False
    return counts, ok


def peak_rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    return 0


def bomb_png(w: int, h: int) -> bytes:
    """A valid grey PNG of w x h zeros, compressed (16000 x 16000: about 250 kB)."""

    def chunk(t: bytes, d: bytes) -> bytes:
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)

    c = zlib.compressobj(9)
    row = b"\0" * (w + 1)
    idat = bytearray()
    for _ in range(h):
        idat += c.compress(row)
    idat += c.flush()
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0))
        + chunk(b"IDAT", bytes(idat))
        + chunk(b"IEND", b"")
    )


def percentile(v: list[float], p: float) -> float | None:
    if not v:
        return None
    s = sorted(v)
    return s[min(len(s) - 1, int(round(p * (len(s) - 1))))]


def exchange(host: str, port: int, data: bytes, idle: float = 1.5) -> tuple[list[int], bool]:
    """Writes `data` on a new connection; the status codes answered and whether it closed."""
    s = socket.create_connection((host, port))
    s.sendall(data)
    s.settimeout(idle)
    got, closed = b"", False
    try:
        while True:
            b = s.recv(65536)
            if not b:
                closed = True
                break
            got += b
    except TimeoutError:
        pass
    except ConnectionResetError:
        closed = True
    s.close()
    return [int(c) for c in re.findall(rb"HTTP/1\.1 (\d{3})", got)], closed


SMUGGLED = "GET /nope HTTP/1.1\r\nHost: x\r\n\r\n"
FRAMING = [
    # name, request, the answers RFC 9112 allows, closed afterwards
    (
        "cl_and_te",
        f"POST /v1/pairs HTTP/1.1\r\nHost: x\r\nContent-Length: 40\r\nTransfer-Encoding: chunked\r\n\r\n0\r\n\r\n{SMUGGLED}",
        "framed by chunked, connection closed after the answer (6.1, 6.3)",
        [415],
        True,
    ),
    (
        "two_lengths",
        f"POST /v1/pairs HTTP/1.1\r\nHost: x\r\nContent-Length: 4\r\nContent-Length: 5\r\n\r\nabcde{SMUGGLED}",
        "400, closed (6.3)",
        [400],
        True,
    ),
    (
        "get_with_body",
        f"GET /healthz HTTP/1.1\r\nHost: x\r\nContent-Length: {len(SMUGGLED)}\r\n\r\n{SMUGGLED}",
        "one answer, the body never parsed as a request (6.3)",
        [200],
        False,
    ),
    (
        "pipelined",
        f"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\nGET /v1/pairs/abc HTTP/1.1\r\nHost: x\r\n\r\n{SMUGGLED}",
        "answered in order (9.3.2)",
        [200, 400, 404],
        False,
    ),
    (
        "obs_fold",
        f"GET /healthz HTTP/1.1\r\nHost: x\r\nX-A: a\r\n b\r\n\r\n{SMUGGLED}",
        "400 (5.2), closed",
        [400],
        True,
    ),
    (
        "space_before_colon",
        f"GET /healthz HTTP/1.1\r\nHost : x\r\n\r\n{SMUGGLED}",
        "400 (5.1), closed",
        [400],
        True,
    ),
    (
        "te_not_chunked",
        f"POST /v1/pairs HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: gzip\r\n\r\n{SMUGGLED}",
        "400, closed (6.3)",
        [400],
        True,
    ),
    ("no_host", f"GET /healthz HTTP/1.1\r\n\r\n{SMUGGLED}", "400 (3.2), closed", [400], True),
]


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
    p.add_argument("--cases", default="all")
    p.add_argument("--kills", type=int, default=20, help="kill -9 moments of the kills case")
    p.add_argument("--trickle", type=int, default=200, help="trickling connections")
    p.add_argument("--trickle-s", type=float, default=30.0)
    p.add_argument("--seed", type=int, default=1)
    a = p.parse_args()
    cases = (
        set(a.cases.split(","))
        if a.cases != "all"
        else {"kill9", "kills", "truncated", "unwritable", "diskfull", "bomb", "trickle", "framing"}
    )
    rng = random.Random(a.seed)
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

    if "kill9" in cases:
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

    # 2. kill -9 at random moments of bursts, on one folder; then drain and count.
    if "kills" in cases:
        out = a.out / "kills"
        acked: list[int] = []
        cycles = []
        stamp = [1_767_225_600_000_000_000]
        lock = threading.Lock()
        for _ in range(a.kills):
            s = Srv(a.bin, rig, out, "--queue", "64")
            mine: list[int] = []
            stop = threading.Event()

            def client() -> None:
                while not stop.is_set():
                    with lock:
                        stamp[0] += 33_333_333
                        st0 = stamp[0]
                    try:
                        st, j = s.post(files, st0)
                    except (OSError, http.client.HTTPException, ValueError):
                        return
                    if st == 202:
                        with lock:
                            mine.append(j["id"])
                    elif st in (429, 503):
                        time.sleep(0.05)

            ts = [threading.Thread(target=client, daemon=True) for _ in range(4)]
            for t in ts:
                t.start()
            wait = rng.uniform(0.2, 4.0)
            time.sleep(wait)
            s.p.send_signal(signal.SIGKILL)
            s.p.wait()
            stop.set()
            for t in ts:
                t.join(timeout=30)
            acked += mine
            cycles.append({"killed_after_s": round(wait, 2), "acknowledged": len(mine)})
        s = Srv(a.bin, rig, out)
        ok = s.wait_done(acked)
        code = s.term()
        counts, readable = read_id_counts(out / "recordings")
        report["kills"] = {
            "kills": a.kills,
            "acknowledged": len(acked),
            "cycles": cycles,
            "all_done_after_restart": ok,
            "lost": sorted(set(acked) - set(counts)),
            "duplicates": sorted(i for i, n in counts.items() if n > 1),
            "recordings_readable_by_mcap": readable,
            "exit_code_after_sigterm": code,
        }

    if "truncated" in cases:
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

    if "unwritable" in cases:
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

    if "diskfull" in cases:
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

    # 5. A PNG bomb against a 640 x 480 rig: refused from its header, memory flat.
    if "bomb" in cases:
        big = a.out / "scene640"
        subprocess.run(
            [a.bin, "synth", "scene", "--scene", "fish", "--size", "640x480", "--out", str(big)],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        s = Srv(a.bin, big / "rig.json", a.out / "bomb")
        s.req("GET", "/healthz")
        idle = peak_rss_kb(s.p.pid)
        bomb = bomb_png(16000, 16000)
        ct, body = multipart({"left": bomb, "right": bomb}, 1)
        t = time.monotonic()
        st, j = s.req("POST", "/v1/pairs", body, ct)
        dt = time.monotonic() - t
        peak = peak_rss_kb(s.p.pid)
        frame_kb = 640 * 480 * 3 / 1024
        s.term()
        report["bomb"] = {
            "bomb_bytes": len(bomb),
            "status": st,
            "error": j.get("error"),
            "answer_s": round(dt, 3),
            "idle_peak_rss_kb": idle,
            "peak_rss_kb": peak,
            "growth_kb": peak - idle,
            "goal_kb": round(3 * frame_kb),
            "within_goal": peak - idle < 3 * frame_kb,
        }

    # 6. Trickling connections and a well-behaved client.
    if "trickle" in cases:
        s = Srv(a.bin, rig, a.out / "trickle", "--max-connections", str(a.trickle + 64))
        host, port = s.host, s.port
        stop_at = time.monotonic() + a.trickle_s
        socks: list[socket.socket] = []
        reconnects = [0]

        def open_one() -> None:
            try:
                c = socket.create_connection((host, port))
                c.sendall(b"POST /v1/pairs HTTP/1.1\r\n")
                socks.append(c)
            except OSError:
                pass

        for _ in range(a.trickle):
            open_one()

        def trickle() -> None:
            while time.monotonic() < stop_at:
                for c in list(socks):
                    try:
                        c.sendall(b"X")
                    except OSError:
                        socks.remove(c)
                        c.close()
                        reconnects[0] += 1
                        open_one()
                time.sleep(2.0)

        th = threading.Thread(target=trickle, daemon=True)
        th.start()
        lat: list[float] = []
        codes: dict[str, int] = {}
        posts: dict[int, int] = {}
        next_post = time.monotonic()
        n = 0
        while time.monotonic() < stop_at:
            t = time.monotonic()
            try:
                code = s.req("GET", "/healthz")[0]
            except OSError as e:
                code = type(e).__name__
            lat.append(time.monotonic() - t)
            codes[str(code)] = codes.get(str(code), 0) + 1
            if time.monotonic() >= next_post:
                n += 1
                st, _ = s.post(files, 1_767_225_600_000_000_000 + n * 33_333_333)
                posts[st] = posts.get(st, 0) + 1
                next_post += 1.0
            time.sleep(0.05)
        th.join()
        open_at_end = len(socks)
        for c in socks:
            c.close()
        s.term()
        report["trickle"] = {
            "trickling_connections": a.trickle,
            "seconds": a.trickle_s,
            "reconnects_after_being_cut_off": reconnects[0],
            "open_at_end": open_at_end,
            "healthz": {
                "requests": len(lat),
                "codes": codes,
                "p50_ms": round(1000 * percentile(lat, 0.5), 2),
                "p99_ms": round(1000 * percentile(lat, 0.99), 2),
                "max_ms": round(1000 * max(lat), 2),
            },
            "posts_by_status": {str(k): v for k, v in sorted(posts.items())},
            "within_goal": percentile(lat, 0.99) < 0.1 and set(posts) == {202},
        }

    # 7. The request-smuggling set.
    if "framing" in cases:
        s = Srv(a.bin, rig, a.out / "framing")
        rows = {}
        for name, req, rfc, want, want_closed in FRAMING:
            codes_got, closed = exchange(s.host, s.port, req.encode())
            rows[name] = {
                "answers": codes_got,
                "closed": closed,
                "rfc_9112": rfc,
                "as_rfc_says": codes_got == want and closed == want_closed,
            }
        s.term()
        report["framing"] = rows

    print(json.dumps(report, indent=1))
    (a.out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    ok = True
    if "kill9" in report:
        k = report["kill9"]
        ok &= not k["missing_ids"] and k["recordings_readable_by_mcap"]
    if "kills" in report:
        k = report["kills"]
        ok &= (
            not k["lost"]
            and not k["duplicates"]
            and k["recordings_readable_by_mcap"]
            and k["all_done_after_restart"]
        )
    for c in ("bomb", "trickle"):
        if c in report:
            ok &= report[c]["within_goal"]
    if "framing" in report:
        ok &= all(r["as_rfc_says"] for r in report["framing"].values())
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
