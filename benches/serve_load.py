"""Sustained load on `uw-recon serve` over loopback, and the check that no accepted pair is lost.

    python benches/serve_load.py --duration 600 --rate auto --matcher sgm-5 --size 640x480 --out out/load [-- STAGE FLAGS...]

Renders one fish pair (`uw-recon synth scene`), starts the server on a free loopback port,
and sends pairs open-loop at `--rate` pairs per second (`auto`: 90 % of the rate the server
sustained in a 30 s warm-up at full speed) from a bounded pool of sender threads, for
`--duration` seconds. Then it sends SIGTERM (the server drains), reads every recording with the
Python `mcap` package and checks that every acknowledged id is in a recording. Prints JSON:
requests by status (202, 429, ...), processed, lost, latency from acceptance to recorded result
(p50, p99, max, from each pair's `/metrics` message), client-side request latency, and the
server's resident memory sampled every 5 s.
"""

from __future__ import annotations

import argparse
import http.client
import json
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parent.parent


def multipart(fields: list[tuple[str, bytes]]) -> tuple[str, bytes]:
    b = "uwload" + uuid.uuid4().hex
    body = bytearray()
    for name, data in fields:
        body += f'--{b}\r\nContent-Disposition: form-data; name="{name}"; filename="{name}"\r\n\r\n'.encode()
        body += data + b"\r\n"
    body += f"--{b}--\r\n".encode()
    return f"multipart/form-data; boundary={b}", bytes(body)


def rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def percentile(v: list[float], p: float) -> float | None:
    if not v:
        return None
    s = sorted(v)
    return s[min(len(s) - 1, int(round(p * (len(s) - 1))))]


class Load:
    def __init__(self, host: str, port: int, scene: Path):
        self.host, self.port = host, port
        self.files = {
            k: (scene / f).read_bytes()
            for k, f in [
                ("left", "left.png"),
                ("right", "right.png"),
                ("left_mask", "mask.png"),
                ("right_mask", "mask_right.png"),
            ]
        }
        self.lock = threading.Lock()
        self.statuses: dict[int, int] = {}
        self.accepted: list[int] = []
        self.client_s: list[float] = []
        self.stamp = 1_767_225_600_000_000_000

    def post(self) -> None:
        with self.lock:
            self.stamp += 33_333_333
            stamp = self.stamp
        fields = list(self.files.items()) + [
            ("left_stamp_ns", str(stamp).encode()),
            ("right_stamp_ns", str(stamp + 200_000).encode()),
        ]
        ct, body = multipart(fields)
        t = time.monotonic()
        try:
            c = http.client.HTTPConnection(self.host, self.port, timeout=60)
            c.request("POST", "/v1/pairs", body=body, headers={"Content-Type": ct})
            r = c.getresponse()
            data = r.read()
            status = r.status
            c.close()
        except OSError:
            status, data = -1, b""
        dt = time.monotonic() - t
        with self.lock:
            self.statuses[status] = self.statuses.get(status, 0) + 1
            self.client_s.append(dt)
            if status == 202:
                self.accepted.append(json.loads(data)["id"])

    def run(self, rate: float, duration: float, senders: int = 4) -> None:
        """Open loop: request i is due at i / rate; at most `senders` in flight (bounded)."""
        sem = threading.Semaphore(senders)
        t0 = time.monotonic()
        i = 0
        threads = []
        while True:
            due = t0 + i / rate
            now = time.monotonic()
            if due - t0 > duration:
                break
            if due > now:
                time.sleep(due - now)
            sem.acquire()

            def one() -> None:
                try:
                    self.post()
                finally:
                    sem.release()

            th = threading.Thread(target=one, daemon=True)
            th.start()
            threads.append(th)
            threads = [x for x in threads if x.is_alive()]
            i += 1
        for th in threads:
            th.join()


def flatness(rss: list[tuple[float, int]], t_from: float) -> dict:
    """Memory over the measured run: least-squares slope (MB per minute), first and last minute."""
    pts = [(t, k / 1024) for t, k in rss if t >= t_from]
    if len(pts) < 3:
        return {}
    n = len(pts)
    mt = sum(t for t, _ in pts) / n
    mv = sum(v for _, v in pts) / n
    var = sum((t - mt) ** 2 for t, _ in pts)
    slope = sum((t - mt) * (v - mv) for t, v in pts) / var if var > 0 else 0.0
    t0, t1 = pts[0][0], pts[-1][0]
    first = [v for t, v in pts if t <= t0 + 60]
    last = [v for t, v in pts if t >= t1 - 60]
    return {
        "slope_mb_per_min": round(60 * slope, 3),
        "mean_first_minute": round(sum(first) / len(first), 1),
        "mean_last_minute": round(sum(last) / len(last), 1),
    }


def status(host: str, port: int) -> dict:
    c = http.client.HTTPConnection(host, port, timeout=30)
    c.request("GET", "/v1/status")
    s = json.loads(c.getresponse().read())
    c.close()
    return s


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=600.0)
    p.add_argument("--rate", default="auto", help="pairs per second, or auto")
    p.add_argument("--matcher", default="sgm-5")
    p.add_argument("--size", default="640x480")
    p.add_argument("--queue", type=int, default=16)
    p.add_argument("--bin", default=str(ROOT / "target" / "release" / "uw-recon"))
    p.add_argument("--out", type=Path, default=ROOT / "out" / "load")
    argv = sys.argv[1:]
    stage = argv[argv.index("--") + 1 :] if "--" in argv else []
    a = p.parse_args(argv[: argv.index("--")] if "--" in argv else argv)
    out = a.out
    subprocess.run(["rm", "-rf", str(out)], check=True)
    out.mkdir(parents=True)
    scene = out / "scene"
    subprocess.run(
        [a.bin, "synth", "scene", "--scene", "fish", "--size", a.size, "--out", str(scene)],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    srv = subprocess.Popen(
        [
            a.bin,
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--no-live",
            "--rig",
            str(scene / "rig.json"),
            "--out",
            str(out / "srv"),
            "--matcher",
            a.matcher,
            "--queue",
            str(a.queue),
            *stage,
        ],
        stdout=subprocess.PIPE,
        stderr=open(out / "serve.log", "w"),
        text=True,
    )
    first = json.loads(srv.stdout.readline())
    host, port = first["listening"].rsplit(":", 1)
    port = int(port)
    load = Load(host, port, scene)
    rss: list[tuple[float, int]] = []
    stop = threading.Event()
    t_start = time.monotonic()

    def sample() -> None:
        while not stop.is_set():
            rss.append((round(time.monotonic() - t_start, 1), rss_kb(srv.pid)))
            stop.wait(5.0)

    threading.Thread(target=sample, daemon=True).start()
    if a.rate == "auto":
        warm = Load(host, port, scene)
        before = status(host, port)["processed"]
        t = time.monotonic()
        warm.run(rate=100.0, duration=30.0)
        rate = 0.9 * (status(host, port)["processed"] - before) / (time.monotonic() - t)
        # Let the warm-up's queue drain before the measured run.
        while status(host, port)["queue_depth"] > 0:
            time.sleep(0.2)
    else:
        warm = None
        rate = float(a.rate)
    t_run = time.monotonic()
    load.run(rate=rate, duration=a.duration)
    run_s = time.monotonic() - t_run
    srv.send_signal(signal.SIGTERM)
    code = srv.wait(timeout=600)
    stop.set()
    recorded: dict[int, float] = {}
    for rec in sorted((out / "srv" / "recordings").glob("*.mcap")):
        with open(rec, "rb") as f:
            for _, _ch, m in make_reader(f).iter_messages(topics=["/metrics"]):
                d = json.loads(m.data)
                recorded[d["index"]] = d.get("latency_s")
    warm_ids = warm.accepted if warm else []
    lost = sorted(set(load.accepted + warm_ids) - set(recorded))
    # Latency of the measured run only: the warm-up fills the queue on purpose.
    lat = [recorded[i] for i in load.accepted if recorded.get(i) is not None]
    warm_lat = [recorded[i] for i in warm_ids if recorded.get(i) is not None]
    report = {
        "matcher": a.matcher,
        "stage_flags": stage,
        "size": a.size,
        "rate_sent_pairs_per_s": rate,
        "duration_s": run_s,
        "requests_by_status": {str(k): v for k, v in sorted(load.statuses.items())},
        "accepted": len(load.accepted),
        "warmup": {
            "requests_by_status": {str(k): v for k, v in sorted(warm.statuses.items())}
            if warm
            else {},
            "accepted": len(warm_ids),
            "latency_s": {"p50": percentile(warm_lat, 0.5), "p99": percentile(warm_lat, 0.99)},
        },
        "rejected_429": load.statuses.get(429, 0),
        "processed": len(recorded),
        "lost": len(lost),
        "lost_ids": lost[:20],
        "latency_s": {
            "p50": percentile(lat, 0.5),
            "p99": percentile(lat, 0.99),
            "max": max(lat) if lat else None,
        },
        "client_request_s": {
            "p50": percentile(load.client_s, 0.5),
            "p99": percentile(load.client_s, 0.99),
        },
        "rss_mb": {
            "samples": [(t, round(k / 1024, 1)) for t, k in rss],
            "max": round(max(k for _, k in rss) / 1024, 1) if rss else None,
            **flatness(rss, t_run - t_start),
        },
        "server_exit_code": code,
        "recordings": len(list((out / "srv" / "recordings").glob("*.mcap"))),
    }
    print(json.dumps(report, indent=1))
    (out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    return 0 if not lost and code == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
