"""CPU seconds per thread name of `uw-recon process` and `uw-recon serve --replay` on one recording.

    python benches/thread_cpu.py SEQ.mcap PAIRS [--bin target/release/uw-recon] [--workers 2]
        [--out out/thread_cpu]

Each command runs once while every thread's user + system time is read from
`/proc/PID/task/*/stat` every 50 ms (the largest value seen per thread counts). Prints, per
command, the wall seconds (`process`: from start to exit; `serve`: from its address line to the
last pair processed), pairs per second, the CPU seconds per thread name (digits at the end
merged) and `cores_used` = CPU seconds / wall seconds. Linux only.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TICK = os.sysconf("SC_CLK_TCK")


def sample(pid: int, stop: threading.Event, seen: dict[tuple[str, str], float]) -> None:
    while not stop.is_set():
        try:
            tids = os.listdir(f"/proc/{pid}/task")
        except OSError:
            tids = []
        for tid in tids:
            try:
                st = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
            except OSError:
                continue
            comm = st[st.index("(") + 1 : st.rindex(")")]
            f = st[st.rindex(")") + 2 :].split()
            cpu = (int(f[11]) + int(f[12])) / TICK
            seen[(tid, comm)] = max(seen.get((tid, comm), 0.0), cpu)
        time.sleep(0.05)


def summary(seen: dict[tuple[str, str], float], wall: float, pairs: int) -> dict[str, object]:
    by: collections.Counter[str] = collections.Counter()
    for (_, comm), c in seen.items():
        by[re.sub(r"[0-9]+$", "#", comm)] += c
    total = sum(by.values())
    return {
        "wall_s": wall,
        "pairs_per_second": pairs / wall,
        "cpu_s": total,
        "cores_used": total / wall,
        "threads": dict(by.most_common()),
    }


def run_process(a: argparse.Namespace) -> dict[str, object]:
    seen: dict[tuple[str, str], float] = {}
    stop = threading.Event()
    t0 = time.monotonic()
    cmd = [a.bin, "process", str(a.seq), "--out", str(a.out / "p.mcap"), "--no-score", "--json"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    th = threading.Thread(target=sample, args=(p.pid, stop, seen))
    th.start()
    p.communicate()
    stop.set()
    th.join()
    return summary(seen, time.monotonic() - t0, a.pairs)


def run_serve(a: argparse.Namespace) -> dict[str, object]:
    seen: dict[tuple[str, str], float] = {}
    stop = threading.Event()
    cmd = [
        a.bin, "serve", "--listen", "127.0.0.1:0", "--no-live", "--out", str(a.out / "serve"),
        "--replay", str(a.seq), "--rate", "0", "--queue", "64", "--workers", str(a.workers),
    ]  # fmt: skip
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    th = threading.Thread(target=sample, args=(p.pid, stop, seen))
    th.start()
    assert p.stdout is not None
    addr = json.loads(p.stdout.readline())["listening"]
    t1 = time.monotonic()
    while True:
        with urllib.request.urlopen(f"http://{addr}/v1/status") as r:
            s = json.load(r)
        if s["processed"] + s["failed"] >= a.pairs:
            break
        time.sleep(0.05)
    wall = time.monotonic() - t1
    stop.set()
    th.join()
    p.send_signal(signal.SIGTERM)
    p.wait(timeout=300)
    return summary(seen, wall, a.pairs)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("seq", type=Path)
    p.add_argument("pairs", type=int)
    p.add_argument("--bin", default=str(ROOT / "target" / "release" / "uw-recon"))
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, default=ROOT / "out" / "thread_cpu")
    a = p.parse_args()
    subprocess.run(["rm", "-rf", str(a.out)], check=True)
    a.out.mkdir(parents=True)
    report = {"load_average_at_start": os.getloadavg()[0], "process": run_process(a)}
    report["serve_replay"] = run_serve(a)
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
