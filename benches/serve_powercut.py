"""Crash consistency of `uw-recon serve` under a power cut, not only a killed process.

    python benches/serve_powercut.py [--bin target/release/uw-recon] [--pairs 12] [--cuts 60] [--out out/powercut]

The server runs under `strace`, which records every call that changes files (open, write,
pwrite, lseek, ftruncate, fsync, fdatasync, rename, unlink, mkdir, close, dup) with the bytes
written, and every answer it writes to a socket. Pairs are posted from two clients and the
server is killed mid-way; then a second run restarts on what the first left (recovery,
journal compaction, reprocessing) under `strace` too, more pairs are posted and it is killed
again. Each record is replayed into a model of the file system (inodes, folder entries, what
the last fsync of each file and folder made durable), as the ALICE studies do, and at each of
`--cuts` cut points (spread over both runs, every fsync, rename and answer among the
candidates) the model is written out as three states:

- `power`: what survives a power cut on a file system that keeps only what was fsynced: a
  file's bytes as of its last fsync, a folder's entries as of its last fsync (a new file in a
  folder never fsynced is gone);
- `names`: the folder entries as they were (a file system that journals metadata at once,
  such as ext4's default), the file bytes only as fsynced (a renamed or appended file can be
  empty or short);
- `process`: everything written (a killed process; the kernel keeps its page cache).

For each state the real server is started on it and must, for every pair whose `202` had been
written before the cut, answer `done` once it has drained; after SIGTERM (exit 0) every
recording must be readable by the Python `mcap` package and hold each acknowledged id exactly
once (no pair lost, none recorded twice). Prints a JSON report; exits 1 on any failure.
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
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parent.parent

TRACED = "openat,open,creat,write,writev,pwrite64,pwritev,pwritev2,lseek,ftruncate,fsync,fdatasync,rename,renameat,renameat2,unlink,unlinkat,mkdir,mkdirat,rmdir,close,dup,dup2,dup3,fcntl,link,linkat,sendto,sendmsg,sendfile,copy_file_range,fallocate"


# ---------------------------------------------------------------- the file-system model


@dataclass
class Inode:
    kind: str  # "f" or "d"
    data: bytearray = field(default_factory=bytearray)
    durable: bytes | None = None  # file bytes as of the last fsync
    entries: dict[str, Inode] = field(default_factory=dict)
    dentries: dict[str, Inode] | None = None  # folder entries as of the last fsync


@dataclass
class Desc:
    ino: Inode | None  # None: outside the model (or a socket)
    path: str
    offset: int = 0
    append: bool = False


class Model:
    """The folder `root` and everything under it; paths outside are not modelled."""

    def __init__(self, scan: Path, root: Path):
        """The model of `root` (the path the server writes to), as `scan` holds it now."""
        self.root = str(root.resolve())
        self.top = Inode("d")
        self.top.dentries = {}
        self._scan(scan, self.top)
        self.fds: dict[int, Desc] = {}
        self.unsupported: list[str] = []

    def _scan(self, path: Path, ino: Inode) -> None:
        for p in sorted(path.iterdir()):
            if p.is_dir():
                child = Inode("d")
                self._scan(p, child)
                child.dentries = dict(child.entries)
            else:
                b = p.read_bytes()
                child = Inode("f", bytearray(b), b)
            ino.entries[p.name] = child
        ino.dentries = dict(ino.entries)

    def split(self, path: str) -> list[str] | None:
        p = os.path.normpath(path)
        if p == self.root:
            return []
        if not p.startswith(self.root + "/"):
            return None
        return p[len(self.root) + 1 :].split("/")

    def lookup(self, path: str) -> Inode | None:
        parts = self.split(path)
        if parts is None:
            return None
        ino = self.top
        for name in parts:
            if ino.kind != "d" or name not in ino.entries:
                return None
            ino = ino.entries[name]
        return ino

    def parent(self, path: str) -> tuple[Inode, str] | None:
        parts = self.split(path)
        if not parts:
            return None
        d = self.lookup(os.path.join(self.root, *parts[:-1])) if len(parts) > 1 else self.top
        if d is None or d.kind != "d":
            return None
        return d, parts[-1]

    def write_out(self, dest: Path, kind: str) -> None:
        """Writes the state `kind` (power, names, process) of the model into `dest`."""

        def walk(ino: Inode, d: Path) -> None:
            d.mkdir(parents=True, exist_ok=True)
            entries = ino.entries if kind in ("names", "process") else (ino.dentries or {})
            for name, child in entries.items():
                if child.kind == "d":
                    walk(child, d / name)
                else:
                    data = bytes(child.data) if kind == "process" else (child.durable or b"")
                    (d / name).write_bytes(data)

        walk(self.top, dest)


# ---------------------------------------------------------------- strace records

LINE = re.compile(r"^(\d+)\s+(.*)$")
# ` | 00010  65 70 74 65 64 0d 0a 63  6f 6e 74 65 6e 74 2d 74  epted..content-t |`: the offset,
# then 16 hex bytes in a 49-column field (two groups of 8), then the text.
DUMP = re.compile(r"^ \| ([0-9a-f]{5,})  (.{49})")
HEX = re.compile(r"[0-9a-f]{2}")
RESUMED = re.compile(r"^<\.\.\. (\w+) resumed>(.*)$")
FDARG = re.compile(r"^(-?\d+)<(.*)>$")


def split_args(s: str) -> list[str]:
    out, depth, cur, q, esc = [], 0, [], False, False
    for ch in s:
        if q:
            cur.append(ch)
            if esc:
                esc = False
            elif ch == "\\":
                esc = True
            elif ch == '"':
                q = False
            continue
        if ch == '"':
            q = True
        elif ch in "<[{(":
            depth += 1
        elif ch in ">]})":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    if cur:
        out.append("".join(cur).strip())
    return out


def unquote(s: str) -> str:
    s = s.strip()
    if s.startswith('"'):
        s = s[1 : s.rindex('"')]
    return s.encode().decode("unicode_escape")


@dataclass
class Call:
    name: str
    args: list[str]
    ret: int
    ret_path: str | None
    data: bytearray = field(default_factory=bytearray)


def parse_trace(path: Path) -> list[Call]:
    calls: list[Call] = []
    pending: dict[str, tuple[str, str]] = {}
    last: Call | None = None
    with open(path, errors="replace") as f:
        for raw in f:
            raw = raw.rstrip("\n")
            m = DUMP.match(raw)
            if m:
                if last is not None:
                    last.data += bytes.fromhex("".join(HEX.findall(m.group(2))))
                continue
            if raw.startswith(" * "):
                continue  # "* N bytes in buffer K" of writev
            m = LINE.match(raw)
            if not m:
                continue
            pid, text = m.groups()
            if text.startswith("+++") or text.startswith("---"):
                continue
            r = RESUMED.match(text)
            if r:
                name, rest = r.groups()
                start = pending.pop(pid, (name, ""))
                if start[0] == "":
                    last = None
                    continue  # a close, applied at its start
                text = f"{name}({start[1]}{rest}"
            elif text.endswith("<unfinished ...>"):
                name, _, args = text.partition("(")
                args = args[: -len("<unfinished ...>")].rstrip()
                last = None
                if name == "close":
                    # The kernel frees the number as the call starts: another thread may open
                    # a file with it before this call returns.
                    calls.append(Call("close", split_args(args), 0, None))
                    pending[pid] = ("", "")
                else:
                    pending[pid] = (name, args)
                continue
            name, _, rest = text.partition("(")
            if " = " not in rest:
                last = None
                continue
            args, _, ret = rest.rpartition(" = ")
            args = args.rstrip()
            if args.endswith(")"):
                args = args[:-1]
            retm = re.match(r"^(-?\d+)(?:<(.*?)>)?", ret.strip())
            if not retm:
                last = None
                continue
            last = Call(name, split_args(args), int(retm.group(1)), retm.group(2))
            calls.append(last)
    return calls


def fd_of(arg: str) -> tuple[int, str]:
    m = FDARG.match(arg)
    if m:
        return int(m.group(1)), m.group(2)
    if arg.startswith("AT_FDCWD"):
        m2 = re.match(r"AT_FDCWD<(.*)>", arg)
        return -100, m2.group(1) if m2 else ""
    try:
        return int(arg), ""
    except ValueError:
        return -1, ""


ACK = re.compile(rb'HTTP/1\.1 202 Accepted.*?"id": (\d+)', re.S)


class Replayer:
    """Applies calls to the model; `ops` counts state changes and answers (cut candidates)."""

    def __init__(self, model: Model):
        self.m = model
        self.sock: dict[int, bytearray] = {}
        self.acked: set[int] = set()

    def path_arg(self, dirarg: str | None, p: str) -> str:
        p = unquote(p)
        if p.startswith("/") or dirarg is None:
            return p
        return os.path.join(fd_of(dirarg)[1], p)

    def apply(self, c: Call) -> str | None:
        """Applies `c`; returns what kind of cut candidate it is (None: not one)."""
        m = self.m
        if c.ret < 0:
            return None
        n = c.name
        if n in ("openat", "open", "creat"):
            if n == "openat":
                flags = c.args[2] if len(c.args) > 2 else ""
                path = c.ret_path or self.path_arg(c.args[0], c.args[1])
            else:
                flags = (
                    c.args[1] if len(c.args) > 1 else ("O_CREAT|O_TRUNC" if n == "creat" else "")
                )
                path = c.ret_path or unquote(c.args[0])
            if m.split(path) is None:
                m.fds[c.ret] = Desc(None, path)
                return None
            ino = m.lookup(path)
            changed = None
            if ino is None:
                par = m.parent(path)
                if par is None or "O_CREAT" not in flags:
                    m.unsupported.append(f"open of {path} not in the model")
                    m.fds[c.ret] = Desc(None, path)
                    return None
                ino = Inode("d" if "O_DIRECTORY" in flags else "f")
                par[0].entries[par[1]] = ino
                changed = "create"
            elif "O_TRUNC" in flags and ino.kind == "f":
                ino.data = bytearray()
                changed = "truncate"
            m.fds[c.ret] = Desc(ino, path, 0, "O_APPEND" in flags)
            return changed
        if n in ("write", "writev", "pwrite64", "pwritev", "pwritev2", "sendto", "sendmsg"):
            fd, deco = fd_of(c.args[0])
            d = m.fds.get(fd)
            data = bytes(c.data[: c.ret])
            if d is None or d.ino is None:
                if deco.startswith(("socket:", "TCP", "TCPv6")) or "socket" in deco:
                    buf = self.sock.setdefault(fd, bytearray())
                    buf += data
                    found = None
                    for a in ACK.finditer(buf):
                        found = int(a.group(1))
                        self.acked.add(found)
                    if found is not None:
                        del buf[: buf.rfind(b"HTTP/1.1 202")]
                        return "ack"
                    if len(buf) > 1 << 16:
                        del buf[:-4096]
                return None
            ino = d.ino
            if ino.kind != "f":
                return None
            if n in ("pwrite64", "pwritev", "pwritev2"):
                at = int(c.args[-1] if n == "pwrite64" else c.args[3])
            else:
                at = len(ino.data) if d.append else d.offset
            if len(ino.data) < at:
                ino.data += bytes(at - len(ino.data))
            ino.data[at : at + len(data)] = data
            if n not in ("pwrite64", "pwritev", "pwritev2"):
                d.offset = at + len(data)
            return "write"
        if n == "lseek":
            fd, _ = fd_of(c.args[0])
            if fd in m.fds:
                m.fds[fd].offset = c.ret
            return None
        if n == "ftruncate":
            fd, _ = fd_of(c.args[0])
            d = m.fds.get(fd)
            if d and d.ino and d.ino.kind == "f":
                size = int(c.args[1])
                d.ino.data = d.ino.data[:size] + bytes(max(0, size - len(d.ino.data)))
                return "write"
            return None
        if n in ("fsync", "fdatasync"):
            fd, _ = fd_of(c.args[0])
            d = m.fds.get(fd)
            if d and d.ino:
                if d.ino.kind == "f":
                    d.ino.durable = bytes(d.ino.data)
                else:
                    d.ino.dentries = dict(d.ino.entries)
                return "fsync"
            return None
        if n in ("rename", "renameat", "renameat2"):
            if n == "rename":
                src, dst = unquote(c.args[0]), unquote(c.args[1])
            else:
                src, dst = self.path_arg(c.args[0], c.args[1]), self.path_arg(c.args[2], c.args[3])
            ps, pd = m.parent(src), m.parent(dst)
            if ps is None or pd is None:
                if ps is not None or pd is not None:
                    m.unsupported.append(f"rename across the model's edge: {src} -> {dst}")
                return None
            ino = ps[0].entries.pop(ps[1], None)
            if ino is None:
                m.unsupported.append(f"rename of {src}, not in the model")
                return None
            pd[0].entries[pd[1]] = ino
            return "rename"
        if n in ("unlink", "unlinkat", "rmdir"):
            path = unquote(c.args[0]) if n != "unlinkat" else self.path_arg(c.args[0], c.args[1])
            p = m.parent(path)
            if p is not None:
                p[0].entries.pop(p[1], None)
                return "unlink"
            return None
        if n in ("mkdir", "mkdirat"):
            path = unquote(c.args[0]) if n == "mkdir" else self.path_arg(c.args[0], c.args[1])
            p = m.parent(path)
            if p is not None:
                p[0].entries[p[1]] = Inode("d")
                return "mkdir"
            return None
        if n == "close":
            fd, _ = fd_of(c.args[0])
            m.fds.pop(fd, None)
            self.sock.pop(fd, None)
            return None
        if n in ("dup", "dup2", "dup3") or (
            n == "fcntl" and len(c.args) > 1 and c.args[1].startswith("F_DUPFD")
        ):
            fd, _ = fd_of(c.args[0])
            if fd in m.fds:
                m.fds[c.ret] = m.fds[fd]
            return None
        if n in ("link", "linkat", "sendfile", "copy_file_range", "fallocate"):
            fd, deco = fd_of(c.args[0])
            if m.split(deco or unquote(c.args[0])) is not None:
                m.unsupported.append(f"{n} is not modelled ({c.args[:2]})")
        return None


# ---------------------------------------------------------------- the server and its clients


def multipart(files: dict[str, bytes], stamp: int) -> tuple[str, bytes]:
    b = "uwcut" + uuid.uuid4().hex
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


def request(
    host: str, port: int, method: str, path: str, body: bytes = b"", ct: str | None = None
) -> tuple[int, dict]:
    c = http.client.HTTPConnection(host, port, timeout=60)
    c.request(method, path, body=body, headers={"Content-Type": ct} if ct else {})
    r = c.getresponse()
    data = r.read()
    c.close()
    try:
        return r.status, json.loads(data)
    except ValueError:
        return r.status, {}


def server_args(bin_: str, rig: Path, out: Path) -> list[str]:
    return [
        bin_,
        "serve",
        "--listen",
        "127.0.0.1:0",
        "--no-live",
        "--rig",
        str(rig),
        "--out",
        str(out),
        "--mask",
        "truth",
        "--texture",
        "raw",
        "--matcher",
        "sgm-5",
        "--workers",
        "1",
        "--roll-pairs",
        "3",
    ]


def start(cmd: list[str], env: dict[str, str]) -> tuple[subprocess.Popen, str, int, dict]:
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    line = p.stdout.readline()
    if not line:
        raise RuntimeError(f"the server did not start: {' '.join(cmd)}")
    first = json.loads(line)
    host, port = first["listening"].rsplit(":", 1)
    return p, host, int(port), first


def traced_run(
    a: argparse.Namespace, rig: Path, out: Path, files: dict[str, bytes], stamp0: int, trace: Path
) -> list[int]:
    """Runs the server under strace, posts `a.pairs` pairs from two clients, kills it."""
    cmd = [
        "strace",
        "-f",
        "-qq",
        "-y",
        "-s",
        "0",
        "-e",
        f"trace={TRACED}",
        "-e",
        "write=all",
        "-o",
        str(trace),
    ] + server_args(a.bin, rig, out)
    p, host, port, _ = start(cmd, dict(os.environ))
    acked: list[int] = []
    lock = threading.Lock()

    def client(k: int) -> None:
        for i in range(k, a.pairs, 2):
            ct, body = multipart(files, stamp0 + i * 33_333_333)
            st, j = request(host, port, "POST", "/v1/pairs", body, ct)
            if st == 202:
                with lock:
                    acked.append(j["id"])

    ts = [threading.Thread(target=client, args=(k,)) for k in range(2)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    # Let some be processed, then cut the process.
    time.sleep(a.kill_after)
    kids = subprocess.run(
        ["pgrep", "-P", str(p.pid)], capture_output=True, text=True
    ).stdout.split()
    for k in kids:
        os.kill(int(k), signal.SIGKILL)
    p.wait(timeout=60)
    return acked


def check_state(a: argparse.Namespace, rig: Path, state: Path, acked: set[int]) -> dict:
    """Starts the server on `state`, waits for every acknowledged id, drains, reads recordings."""
    res: dict = {"acked_count": len(acked)}
    env = dict(os.environ)
    try:
        p, host, port, first = start(server_args(a.bin, rig, state), env)
    except Exception as e:
        res["error"] = f"start failed: {e}"
        return res
    lost = []
    t0 = time.monotonic()
    try:
        for i in sorted(acked):
            while True:
                st, j = request(host, port, "GET", f"/v1/pairs/{i}")
                if st == 200 and j.get("status") == "done":
                    break
                if st != 200 or j.get("status") == "failed" or time.monotonic() - t0 > 180:
                    lost.append((i, st, j.get("status") or j.get("error")))
                    break
                time.sleep(0.05)
    finally:
        p.send_signal(signal.SIGTERM)
        code = p.wait(timeout=300)
    counts: dict[int, int] = {}
    unreadable = []
    for rec in sorted((state / "recordings").glob("*.mcap")):
        try:
            with open(rec, "rb") as f:
                for _, ch, msg in make_reader(f).iter_messages():
                    if ch.topic == "/metrics":
                        i = json.loads(msg.data)["index"]
                        counts[i] = counts.get(i, 0) + 1
        except Exception as e:
            unreadable.append(f"{rec.name}: {type(e).__name__}: {e}")
    damaged = sorted(x.name for x in (state / "recordings").glob("*.damaged"))
    res.update(
        {
            "queued_from_journal": first.get("queued_from_journal"),
            "lost": lost,
            "missing_from_recordings": sorted(i for i in acked if i not in counts),
            "duplicates": sorted(i for i, n in counts.items() if n > 1),
            "unreadable": unreadable,
            "damaged": damaged,
            "exit_code": code,
        }
    )
    return res


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--bin", default=str(ROOT / "target" / "release" / "uw-recon"))
    p.add_argument("--pairs", type=int, default=12, help="pairs posted in each of the two runs")
    p.add_argument(
        "--cuts",
        type=int,
        default=60,
        help="cut points over both runs (each checked in three states)",
    )
    p.add_argument("--states", default="power,names,process")
    p.add_argument("--kill-after", type=float, default=0.4, help="seconds after the last answer")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", type=Path, default=ROOT / "out" / "powercut")
    a = p.parse_args()
    # strace records the path arguments of mkdir, rename and unlink as given, and the model keys
    # its folders by absolute path (what `-y` prints for descriptors): the server is given one.
    a.out = a.out.resolve()
    if shutil.which("strace") is None:
        print("serve_powercut: strace is missing (apt-get install strace)", file=sys.stderr)
        return 2
    rng = random.Random(a.seed)
    shutil.rmtree(a.out, ignore_errors=True)
    a.out.mkdir(parents=True)
    scene = a.out / "scene"
    subprocess.run(
        [a.bin, "synth", "scene", "--scene", "fish", "--size", "160x120", "--out", str(scene)],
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
    srv = a.out / "srv"
    srv.mkdir()
    t0 = time.monotonic()
    states = a.states.split(",")
    runs, results = [], []
    acked_before: set[int] = set()
    for r in range(2):
        start_dir = a.out / f"start-{r}"
        shutil.copytree(srv, start_dir)
        trace = a.out / f"trace-{r}.txt"
        acked = traced_run(a, rig, srv, files, 1_767_225_600_000_000_000 + r * 10**12, trace)
        calls = parse_trace(trace)
        first = Model(start_dir, srv)
        rep = Replayer(first)
        kinds = [rep.apply(c) for c in calls]
        # Cut points: every state change or answer is a candidate; the fsyncs, renames and
        # answers and the calls right after them first, then others at random.
        key = sorted(
            {j for i, k in enumerate(kinds) if k in ("fsync", "rename", "ack") for j in (i, i + 1)}
        )
        want = max(1, a.cuts // 2)
        if len(key) > want:
            cuts = sorted(rng.sample(key, want))
        else:
            rest = [i for i, k in enumerate(kinds) if k is not None and i not in set(key)]
            cuts = sorted(set(key) | set(rng.sample(rest, min(len(rest), want - len(key)))))
        # Replay again, writing out each state at its cut (cut i: the calls before call i).
        model = Model(start_dir, srv)
        rep = Replayer(model)
        ci = 0
        for i, c in enumerate(calls + [None]):
            while ci < len(cuts) and cuts[ci] == i:
                for st in states:
                    dest = a.out / "cuts" / f"{r}-{i:06d}-{st}"
                    model.write_out(dest, st)
                    results.append(
                        {
                            "run": r,
                            "call": i,
                            "state": st,
                            "dir": dest,
                            "acked": acked_before | rep.acked,
                        }
                    )
                ci += 1
            if c is not None:
                rep.apply(c)
        missed = set(acked) - rep.acked
        runs.append(
            {
                "calls": len(calls),
                "kinds": kinds,
                "acked": acked,
                "acks_not_in_trace": sorted(missed),
                "unsupported": list(model.unsupported),
                "cuts": len(cuts),
            }
        )
        acked_before |= set(acked)
        shutil.rmtree(start_dir, ignore_errors=True)
    failures = []
    for res in results:
        out = check_state(a, rig, res["dir"], res["acked"])
        res.update(out)
        bad = (
            out.get("error")
            or out["lost"]
            or out["missing_from_recordings"]
            or out["duplicates"]
            or out["unreadable"]
            or out["damaged"]
            or out["exit_code"] != 0
        )
        if bad:
            failures.append(
                {k: (str(v) if isinstance(v, Path) else v) for k, v in res.items() if k != "acked"}
            )
        else:
            shutil.rmtree(res["dir"], ignore_errors=True)
    report = {
        "runs": [
            {
                "calls": run["calls"],
                "fsyncs": run["kinds"].count("fsync"),
                "renames": run["kinds"].count("rename"),
                "writes": run["kinds"].count("write"),
                "acked": len(run["acked"]),
                "acks_not_in_trace": run["acks_not_in_trace"],
                "not_modelled": run["unsupported"][:10],
                "cut_points": run["cuts"],
            }
            for run in runs
        ],
        "cut_points": sum(run["cuts"] for run in runs),
        "states_checked": len(results),
        "by_state": {s: sum(1 for r in results if r["state"] == s) for s in states},
        "acknowledged_at_cuts": {
            "min": min(len(r["acked"]) for r in results),
            "max": max(len(r["acked"]) for r in results),
        }
        if results
        else {},
        "failures": failures[:20],
        "failed_states": len(failures),
        "lost_total": sum(len(r.get("lost", [])) for r in results),
        "duplicates_total": sum(len(r.get("duplicates", [])) for r in results),
        "unreadable_total": sum(
            len(r.get("unreadable", [])) + len(r.get("damaged", [])) for r in results
        ),
        "seconds": round(time.monotonic() - t0, 1),
    }
    print(json.dumps(report, indent=1))
    (a.out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    ok = not failures and all(
        not run["unsupported"] and not run["acks_not_in_trace"] for run in runs
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
