"""Throughput of `uw-recon serve` against `uw-recon process` on the same pairs and stages.

    python benches/serve_vs_process.py [--bin target/release/uw-recon] [--frames 24] [--size 640x480]
        [--repeat 3] [--workers 2] [--out out/serve_vs_process] [-- STAGE FLAGS...]

Renders a sequence (`uw-recon synth sequence`, no dropped frames), then, `--repeat` times in
turn on this machine:

- `process`: `uw-recon process SEQ --no-score` (the recording's masks; its own reader, compute
  and writer threads); pairs per second as it reports them (first pair read to last written);
- `serve` over HTTP: the same pairs (their PNG images and masks, taken from the recording) posted
  by four clients as fast as the server takes them (a 429 is retried after 50 ms); pairs per
  second from the first post to the last pair recorded;
- `serve --replay SEQ --rate 0`: the recording submitted by the server itself; pairs per second
  from the address line to the last pair recorded.

Everything after `--` goes to both commands (e.g. `-- --preset fast`). Prints JSON with every
run, the medians and the ratio serve / process (the goal: at least 0.9).

Each run also reports `cores_used`: the CPU seconds of the measured command over its wall
seconds (start to exit). On a machine whose cores are taken by other work it stays near 1 on a
2-core machine and the ratio says little: `serve` overlaps two reconstructions where `process`
has one compute thread, and that is what contention takes away first. A job started with
`setsid` runs in its own scheduler autogroup, where `nice` does not lower its share against
other sessions; `echo 19 > /proc/PID/autogroup` does.
"""

from __future__ import annotations

import argparse
import http.client
import json
import os
import resource
import signal
import statistics
import struct
import subprocess
import sys
import threading
import time
import uuid
import zlib
from pathlib import Path

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parent.parent


def decoder(schema):
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def grey_png(w: int, h: int, data: bytes, step: int) -> bytes:
    def chunk(t: bytes, d: bytes) -> bytes:
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)

    rows = b"".join(b"\0" + data[y * step : y * step + w] for y in range(h))
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0))
        + chunk(b"IDAT", zlib.compress(rows, 6))
        + chunk(b"IEND", b"")
    )


def pairs_of(seq: Path) -> list[dict[str, object]]:
    """The pairs of a `synth sequence` recording: PNG bytes of both views and masks, stamps."""
    classes: dict[str, object] = {}
    frames: dict[str, dict[int, bytes]] = {
        t: {} for t in ["/left/image", "/right/image", "/left/mask", "/right/mask"]
    }
    with open(seq, "rb") as f:
        for schema, ch, m in make_reader(f).iter_messages(topics=list(frames)):
            cls = classes.setdefault(schema.name, decoder(schema))
            msg = cls.FromString(m.data)  # type: ignore[attr-defined]
            if schema.name == "foxglove.CompressedImage":
                data = bytes(msg.data)
            else:
                data = grey_png(msg.width, msg.height, bytes(msg.data), msg.step)
            frames[ch.topic][m.log_time] = data
    lefts, rights = sorted(frames["/left/image"]), sorted(frames["/right/image"])
    lm, rm = sorted(frames["/left/mask"]), sorted(frames["/right/mask"])
    assert len(lefts) == len(rights) == len(lm) == len(rm), (
        "a dropped frame: render with --drop-probability 0"
    )
    return [
        {
            "left": frames["/left/image"][ls],
            "right": frames["/right/image"][rs],
            "left_mask": frames["/left/mask"][lk],
            "right_mask": frames["/right/mask"][rk],
            "left_ns": ls,
            "right_ns": rs,
        }
        for ls, rs, lk, rk in zip(lefts, rights, lm, rm, strict=True)
    ]


def multipart(p: dict[str, object]) -> tuple[str, bytes]:
    b = "uwbench" + uuid.uuid4().hex
    body = bytearray()
    for name in ["left", "right", "left_mask", "right_mask", "left_ns", "right_ns"]:
        v = p[name]
        field = {"left_ns": "left_stamp_ns", "right_ns": "right_stamp_ns"}.get(name, name)
        data = str(v).encode() if isinstance(v, int) else v
        body += (
            f'--{b}\r\nContent-Disposition: form-data; name="{field}"; filename="{field}"\r\n\r\n'.encode()
            + data
            + b"\r\n"
        )  # type: ignore[operator]
    body += f"--{b}--\r\n".encode()
    return f"multipart/form-data; boundary={b}", bytes(body)


def status(host: str, port: int) -> dict:
    c = http.client.HTTPConnection(host, port, timeout=30)
    c.request("GET", "/v1/status")
    s = json.loads(c.getresponse().read())
    c.close()
    return s


def children_cpu() -> float:
    """CPU seconds (user + system) of the waited-for children so far."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def start_server(cmd: list[str]) -> tuple[subprocess.Popen, str, int, float]:
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    first = json.loads(p.stdout.readline())
    t = time.monotonic()
    host, port = first["listening"].rsplit(":", 1)
    return p, host, int(port), t


def wait_processed(host: str, port: int, n: int) -> float:
    while True:
        s = status(host, port)
        if s["processed"] + s["failed"] >= n:
            return time.monotonic()
        time.sleep(0.02)


def run_serve_http(
    a: argparse.Namespace, rig: Path, out: Path, bodies: list[tuple[str, bytes]]
) -> dict:
    cpu0, w0 = children_cpu(), time.monotonic()
    p, host, port, _ = start_server(
        [
            a.bin,
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--no-live",
            "--rig",
            str(rig),
            "--out",
            str(out),
            "--queue",
            "64",
            "--workers",
            str(a.workers),
            *a.stage,
        ]
    )
    todo = list(range(len(bodies)))
    lock = threading.Lock()
    refused = [0]

    def client() -> None:
        c = http.client.HTTPConnection(host, port, timeout=120)
        while True:
            with lock:
                if not todo:
                    break
                i = todo.pop(0)
            ct, body = bodies[i]
            while True:
                c.request("POST", "/v1/pairs", body=body, headers={"Content-Type": ct})
                r = c.getresponse()
                r.read()
                if r.status == 202:
                    break
                with lock:
                    refused[0] += 1
                time.sleep(0.05)
        c.close()

    t0 = time.monotonic()
    ts = [threading.Thread(target=client) for _ in range(4)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    t1 = wait_processed(host, port, len(bodies))
    s = status(host, port)
    p.send_signal(signal.SIGTERM)
    p.wait(timeout=300)
    return {
        "pairs": len(bodies),
        "seconds": t1 - t0,
        "pairs_per_second": len(bodies) / (t1 - t0),
        "retried_429": refused[0],
        "failed": s["failed"],
        "cores_used": (children_cpu() - cpu0) / (time.monotonic() - w0),
    }


def run_serve_replay(a: argparse.Namespace, seq: Path, out: Path, n: int) -> dict:
    cpu0, w0 = children_cpu(), time.monotonic()
    p, host, port, t0 = start_server(
        [
            a.bin,
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--no-live",
            "--out",
            str(out),
            "--replay",
            str(seq),
            "--rate",
            "0",
            "--queue",
            "64",
            "--workers",
            str(a.workers),
            *a.stage,
        ]
    )
    t1 = wait_processed(host, port, n)
    s = status(host, port)
    p.send_signal(signal.SIGTERM)
    p.wait(timeout=300)
    return {
        "pairs": n,
        "seconds": t1 - t0,
        "pairs_per_second": n / (t1 - t0),
        "failed": s["failed"],
        "cores_used": (children_cpu() - cpu0) / (time.monotonic() - w0),
    }


def run_process(a: argparse.Namespace, seq: Path, out: Path) -> dict:
    cpu0, w0 = children_cpu(), time.monotonic()
    r = subprocess.run(
        [a.bin, "process", str(seq), "--out", str(out), "--no-score", "--json", *a.stage],
        capture_output=True,
        text=True,
        check=True,
    )
    j = json.loads(r.stdout)
    return {
        "pairs": j["processed"],
        "seconds": j["seconds"],
        "pairs_per_second": j["pairs_per_second"],
        "failed": j["failed"],
        "cores_used": (children_cpu() - cpu0) / (time.monotonic() - w0),
    }


def main() -> int:
    argv = sys.argv[1:]
    stage = argv[argv.index("--") + 1 :] if "--" in argv else []
    argv = argv[: argv.index("--")] if "--" in argv else argv
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--bin", default=str(ROOT / "target" / "release" / "uw-recon"))
    p.add_argument("--frames", type=int, default=24)
    p.add_argument("--size", default="640x480")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, default=ROOT / "out" / "serve_vs_process")
    a = p.parse_args(argv)
    a.stage = stage
    subprocess.run(["rm", "-rf", str(a.out)], check=True)
    a.out.mkdir(parents=True)
    seq = a.out / "seq.mcap"
    subprocess.run(
        [
            a.bin,
            "synth",
            "sequence",
            "--frames",
            str(a.frames),
            "--size",
            a.size,
            "--supersample",
            "1",
            "--seed",
            "5",
            "--drop-probability",
            "0",
            "--out",
            str(seq),
        ],
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    rig = a.out / "rig.json"
    with open(seq, "rb") as f:
        rig.write_bytes(
            next(x.data for x in make_reader(f).iter_attachments() if x.name == "rig.json")
        )
    pairs = pairs_of(seq)
    load0 = os.getloadavg()[0]
    bodies = [multipart(x) for x in pairs]
    runs: dict[str, list[dict]] = {"process": [], "serve_http": [], "serve_replay": []}
    for k in range(a.repeat):
        runs["process"].append(run_process(a, seq, a.out / f"process-{k}.mcap"))
        runs["serve_http"].append(run_serve_http(a, rig, a.out / f"serve-{k}", bodies))
        runs["serve_replay"].append(run_serve_replay(a, seq, a.out / f"replay-{k}", len(pairs)))
    med = {k: statistics.median(r["pairs_per_second"] for r in v) for k, v in runs.items()}
    report = {
        "load_average_at_start": load0,
        "cores": os.cpu_count(),
        "median_cores_used": {
            k: statistics.median(r["cores_used"] for r in v) for k, v in runs.items()
        },
        "frames": a.frames,
        "size": a.size,
        "workers": a.workers,
        "stage_flags": stage,
        "runs": runs,
        "median_pairs_per_second": med,
        "ratio_serve_http_to_process": med["serve_http"] / med["process"],
        "ratio_serve_replay_to_process": med["serve_replay"] / med["process"],
    }
    print(json.dumps(report, indent=1))
    (a.out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
