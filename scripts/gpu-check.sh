#!/usr/bin/env bash
# GPU readiness of the learned matchers: one command for a fresh machine with an NVIDIA GPU and
# its Vulkan driver (issue 20). It
#   1. builds uw-recon and the uw-gpu test binaries (release; or uses UW_GPU_CHECK_TARGET_DIR's),
#   2. finds the Vulkan adapter wgpu opens and FAILS if it is a software one (llvmpipe /
#      lavapipe, device type Cpu), unless UW_GPU_CHECK_ALLOW_SOFTWARE=1 (to exercise this
#      script on a machine without a GPU),
#   3. runs the uw-gpu parity tests (every WGSL kernel against the CPU reference, within the
#      tolerances the tests state) on that adapter, with CI=1 so that a missing device fails
#      instead of skipping,
#   4. times the learned path (`uw-recon bench`: features of both 640x480 images, both cost
#      volumes over 128 disparities, winner-take-all; random weights of the shipped sizes) on
#      wgpu against ONNX Runtime on the CPU, for mc-cnn-fast, ms-cnn-lin and ms-cnn-fcn (best of
#      UW_GPU_CHECK_REPEATS runs, default 2: the first run on a GPU includes pipeline creation),
#   5. times a masked `uw-recon reconstruct --matcher ms-cnn-fcn --backend wgpu` (and --backend
#      ort) on a simulator fish at 0.6 m, 640x480, its true masks,
#   6. writes everything into one JSON file (default gpu-check.json; "ok" says whether every
#      required step passed) and exits non-zero if one did not.
#
#   scripts/gpu-check.sh [OUT.json]
#
# Environment: UW_GPU_CHECK_ALLOW_SOFTWARE=1 (accept llvmpipe; the JSON then says so),
# UW_GPU_CHECK_TARGET_DIR=DIR (a target dir with release builds: no build step),
# UW_GPU_CHECK_REPEATS=N, UW_GPU_CHECK_PROFILE=release|dev (dev: a quicker build for trying the
# script; its timings are not the figures to report), UW_GPU_CHECK_SIZE=WxH (default 640x480;
# smaller to try the script on lavapipe), UW_GPU_CHECK_NETS (default mc-cnn-fast,ms-cnn-lin,
# ms-cnn-fcn), ORT_DYLIB_PATH or VIRTUAL_ENV (where libonnxruntime is; without one the
# script tries `pip install --target` of onnxruntime 1.32.0, the version the ort crate is pinned
# for; offline, the ONNX Runtime figures are reported as missing and the check fails).
# Needs: cargo (unless prebuilt), python3, the Vulkan loader (libvulkan1) and the GPU's ICD.
set -uo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
OUT=$(realpath -m "${1:-gpu-check.json}")
ALLOW_SOFTWARE=${UW_GPU_CHECK_ALLOW_SOFTWARE:-0}
REPEATS=${UW_GPU_CHECK_REPEATS:-2}
PROFILE=${UW_GPU_CHECK_PROFILE:-release}
SIZE=${UW_GPU_CHECK_SIZE:-640x480}
NETS=${UW_GPU_CHECK_NETS:-mc-cnn-fast,ms-cnn-lin,ms-cnn-fcn}
case "$PROFILE" in release) PDIR=release ;; dev) PDIR=debug ;; *) echo "UW_GPU_CHECK_PROFILE: release or dev" >&2; exit 2 ;; esac
WORK=$(mktemp -d "${TMPDIR:-/tmp}/uw-gpu-check.XXXXXX")
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-$WORK/xdg}
mkdir -p "$XDG_RUNTIME_DIR" && chmod 700 "$XDG_RUNTIME_DIR"
T0=$(date +%s.%N)
cd "$ROOT"

log() { echo "gpu-check: $*" >&2; }
now() { date +%s.%N; }
since() { python3 -c "import sys; print(round(float(sys.argv[2]) - float(sys.argv[1]), 3))" "$1" "$(now)"; }
# step NAME STATUS [detail]: one line of steps.jsonl
step() { python3 - "$WORK/steps.jsonl" "$@" <<'EOF'
import json, sys
path, name, status, *rest = sys.argv[1:]
with open(path, "a") as f:
    f.write(json.dumps({"step": name, "status": status, "detail": rest[0] if rest else ""}) + "\n")
EOF
}
: >"$WORK/steps.jsonl"

# ---------------------------------------------------------------------------- machine facts
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader >"$WORK/nvidia-smi.txt" 2>&1 \
    || echo "nvidia-smi not found or failed" >"$WORK/nvidia-smi.txt"
ls /usr/share/vulkan/icd.d/ /etc/vulkan/icd.d/ 2>/dev/null | tr '\n' ' ' >"$WORK/icds.txt"
nproc >"$WORK/nproc.txt"

# ---------------------------------------------------------------------------------- build
TARGET=${UW_GPU_CHECK_TARGET_DIR:-$ROOT/target}
t=$(now)
if [ -z "${UW_GPU_CHECK_TARGET_DIR:-}" ]; then
    log "building uw-recon and the uw-gpu tests ($PROFILE)"
    if cargo build --profile "$PROFILE" -p uw-recon >"$WORK/build.log" 2>&1 \
        && cargo test --profile "$PROFILE" -p uw-gpu --no-run >>"$WORK/build.log" 2>&1; then
        step build ok "$(since "$t") s"
    else
        step build failed "$(tail -n 20 "$WORK/build.log")"
    fi
else
    step build skipped "prebuilt binaries in $TARGET"
fi
BIN="$TARGET/$PDIR/uw-recon"
echo "$(since "$t")" >"$WORK/build_seconds.txt"

# ----------------------------------------------------------------------------- ONNX Runtime
if [ -z "${ORT_DYLIB_PATH:-}" ] && [ -z "${VIRTUAL_ENV:-}" ]; then
    lib=$(ls "$WORK"/ort/onnxruntime/capi/libonnxruntime.so* 2>/dev/null | head -n 1)
    if [ -z "$lib" ] && python3 -m pip install -q --retries 0 --timeout 10 --target "$WORK/ort" onnxruntime==1.32.0 >"$WORK/pip.log" 2>&1; then
        lib=$(ls "$WORK"/ort/onnxruntime/capi/libonnxruntime.so* 2>/dev/null | head -n 1)
    fi
    [ -n "$lib" ] && export ORT_DYLIB_PATH="$lib"
fi

# ---------------------------------------------------------------------------------- adapter
"$BIN" info --json >"$WORK/info.json" 2>"$WORK/info.err" || true
ADAPTER=$(python3 - "$WORK/info.json" "$ALLOW_SOFTWARE" <<'EOF'
import json, sys
try:
    info = json.load(open(sys.argv[1]))
except (OSError, ValueError):
    print("none"); sys.exit()
g = info.get("gpu", {})
if not g.get("available"):
    print("none"); sys.exit()
a = g["adapter"]
soft = a.get("device_type") == "Cpu" or "llvmpipe" in a.get("name", "").lower()
print("software" if soft else "hardware")
EOF
)
case "$ADAPTER" in
    hardware) step adapter ok "$(python3 -c "import json,sys; a=json.load(open(sys.argv[1]))['gpu']['adapter']; print(a['name'], a['device_type'], a['driver'], a['driver_info'])" "$WORK/info.json")" ;;
    software)
        if [ "$ALLOW_SOFTWARE" = 1 ]; then
            step adapter allowed-software "only a software Vulkan adapter (llvmpipe); accepted because UW_GPU_CHECK_ALLOW_SOFTWARE=1"
        else
            step adapter failed "only a software Vulkan adapter (llvmpipe) was found: install the NVIDIA driver's Vulkan ICD (nvidia_icd.json, libnvidia-gl) or set UW_GPU_CHECK_ALLOW_SOFTWARE=1 to test this script"
        fi ;;
    *) step adapter failed "no Vulkan adapter: $(cat "$WORK/info.err" 2>/dev/null | tail -n 3) (install libvulkan1 and the GPU's Vulkan driver)" ;;
esac

ADAPTER_OK=0
if [ "$ADAPTER" = hardware ] || { [ "$ADAPTER" = software ] && [ "$ALLOW_SOFTWARE" = 1 ]; }; then
    ADAPTER_OK=1
fi

# ------------------------------------------------------------------------------ parity tests
if [ "$ADAPTER_OK" = 1 ]; then
    t=$(now)
    : >"$WORK/parity.log"
    PARITY_OK=1
    # The test binaries cargo built (the newest of each name): parity (kernels vs CPU
    # reference), matcher (the whole learned path) and onnx_parity (ONNX nets on every backend).
    for name in parity matcher onnx_parity; do
        exe=$(ls -t "$TARGET/$PDIR"/deps/"$name"-* 2>/dev/null | grep -v '\.d$' | head -n 1)
        if [ -z "$exe" ]; then
            echo "== $name: test binary not found in $TARGET/$PDIR/deps" >>"$WORK/parity.log"
            PARITY_OK=0
            continue
        fi
        echo "== $name ($exe)" >>"$WORK/parity.log"
        (cd "$ROOT/crates/uw-gpu" && CI=1 "$exe" --test-threads 1 >>"$WORK/parity.log" 2>&1) || PARITY_OK=0
    done
    if [ "$PARITY_OK" = 1 ]; then
        step parity ok "$(grep -h '^test result' "$WORK/parity.log" | tr '\n' ' ') ($(since "$t") s)"
    else
        step parity failed "$(grep -hE '^test .* FAILED|panicked|^test result|not found' "$WORK/parity.log" | head -n 20)"
    fi
else
    step parity skipped "no usable adapter"
fi

# ----------------------------------------------------------------------------------- timings
: >"$WORK/bench.jsonl"
for net in ${NETS//,/ }; do
    for backend in wgpu ort; do
        if [ "$backend" = wgpu ] && [ "$ADAPTER_OK" != 1 ]; then continue; fi
        for _ in $(seq "$REPEATS"); do
            if "$BIN" bench --net "$net" --backend "$backend" --size "$SIZE" --disparities 128 --json >"$WORK/b.json" 2>"$WORK/b.err"; then
                python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(json.dumps(d))" "$WORK/b.json" >>"$WORK/bench.jsonl"
            else
                python3 -c "import json,sys; print(json.dumps({'net': sys.argv[1], 'backend': sys.argv[2], 'error': open(sys.argv[3]).read()[-2000:]}))" "$net" "$backend" "$WORK/b.err" >>"$WORK/bench.jsonl"
            fi
        done
    done
done

SCENE="$WORK/fish"
: >"$WORK/reconstruct.jsonl"
if "$BIN" synth scene --scene fish --depth-m 0.6 --seed 3 --size "$SIZE" --out "$SCENE" >"$WORK/synth.log" 2>&1; then
    for backend in wgpu ort; do
        if [ "$backend" = wgpu ] && [ "$ADAPTER_OK" != 1 ]; then continue; fi
        for _ in $(seq "$REPEATS"); do
            if "$BIN" reconstruct --rig "$SCENE/rig.json" --left "$SCENE/left.png" --right "$SCENE/right.png" \
                --mask-left "$SCENE/mask.png" --mask-right "$SCENE/mask_right.png" \
                --matcher ms-cnn-fcn --backend "$backend" --depth-range-m 0.45:0.9 \
                --out "$WORK/recon-$backend" --json >"$WORK/r.json" 2>"$WORK/r.err"; then
                python3 -c "import json,sys; d=json.load(open(sys.argv[1])); d['_backend_asked']=sys.argv[2]; print(json.dumps(d))" "$WORK/r.json" "$backend" >>"$WORK/reconstruct.jsonl"
            else
                python3 -c "import json,sys; print(json.dumps({'_backend_asked': sys.argv[1], 'error': open(sys.argv[2]).read()[-2000:]}))" "$backend" "$WORK/r.err" >>"$WORK/reconstruct.jsonl"
            fi
        done
    done
else
    step synth failed "$(tail -n 5 "$WORK/synth.log")"
fi

# -------------------------------------------------------------------------------- the JSON
python3 - "$WORK" "$OUT" "$T0" "$ALLOW_SOFTWARE" "$ADAPTER" "$PROFILE" "$SIZE" "$NETS" <<'EOF'
import json, os, pathlib, subprocess, sys, time

work, out, t0, allow, adapter = pathlib.Path(sys.argv[1]), sys.argv[2], float(sys.argv[3]), sys.argv[4] == "1", sys.argv[5]
profile, size, nets = sys.argv[6], sys.argv[7], sys.argv[8].split(",")
rows = lambda name: [json.loads(l) for l in (work / name).read_text().splitlines() if l.strip()] if (work / name).is_file() else []
steps = rows("steps.jsonl")
try:
    info = json.loads((work / "info.json").read_text())
except (OSError, ValueError):
    info = None

bench: dict[str, dict[str, object]] = {}
for r in rows("bench.jsonl"):
    net = r.get("net")
    b = r.get("backend")
    key = f"{net}/{b}"
    best = bench.get(key)
    if "error" in r:
        bench.setdefault(key, {"net": net, "backend": b, "error": r["error"]})
        continue
    if best is None or "error" in best or r["total_seconds"] < best["total_seconds"]:
        bench[key] = {"net": net, "backend": b, "total_seconds": r["total_seconds"], "features_seconds": r["stages"]["features_left"] + r["stages"]["features_right"],
                      "stages": r["stages"], "setup_seconds": r["setup_seconds"], "feature_gflops_per_s": r["feature_gflops_per_s"],
                      "fraction_at_true_shift": r["fraction_at_true_shift"]}
ratios = {}
for net in nets:
    w, o = bench.get(f"{net}/wgpu"), bench.get(f"{net}/ort")
    if w and o and "error" not in w and "error" not in o:
        ratios[net] = {"ort_over_wgpu_total": o["total_seconds"] / w["total_seconds"], "ort_over_wgpu_features": o["features_seconds"] / w["features_seconds"]}

recon = {}
for r in rows("reconstruct.jsonl"):
    b = r.pop("_backend_asked")
    if "error" in r:
        recon.setdefault(b, {"error": r["error"]})
        continue
    entry = {"seconds": r.get("seconds"), "match_seconds": (r.get("stage_seconds") or {}).get("match"), "stage_seconds": r.get("stage_seconds"),
             "backend": r.get("backend"), "model": r.get("model"), "rmse_mm": r.get("rmse_mm"), "bad_2_percent": r.get("bad_2_percent"),
             "density_percent": r.get("density_percent"), "points": r.get("points")}
    old = recon.get(b)
    if old is None or "error" in old or (entry["match_seconds"] or 1e9) < (old["match_seconds"] or 1e9):
        recon[b] = entry

def need(cond: bool, what: str, missing: list[str]) -> None:
    if not cond:
        missing.append(what)

missing: list[str] = []
by = {s["step"]: s for s in steps}
need(by.get("build", {}).get("status") in ("ok", "skipped"), "build", missing)
need(by.get("adapter", {}).get("status") in ("ok", "allowed-software"), "a hardware Vulkan adapter", missing)
need(by.get("parity", {}).get("status") == "ok", "parity tests", missing)
for net in nets:
    need(net in ratios, f"bench {net} on wgpu and ort", missing)
need("error" not in recon.get("wgpu", {"error": 1}), "masked reconstruct on wgpu", missing)
try:
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=False).stdout.strip() or None
except OSError:
    commit = None
doc = {
    "ok": not missing,
    "missing": missing,
    "software_adapter_allowed": allow,
    "profile": profile,
    "size": size,
    "disparities": 128,
    "adapter_kind": adapter,
    "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    "git_commit": commit,
    "elapsed_seconds": round(time.time() - t0, 1),
    "build_seconds": float((work / "build_seconds.txt").read_text()) if (work / "build_seconds.txt").is_file() else None,
    "machine": {"nproc": int((work / "nproc.txt").read_text()), "nvidia_smi": (work / "nvidia-smi.txt").read_text().strip(),
                "vulkan_icds": (work / "icds.txt").read_text().strip(), "loadavg": os.getloadavg()},
    "info": info,
    "steps": steps,
    "bench": bench,
    "ratios": ratios,
    "reconstruct_masked_ms_cnn_fcn": recon,
    "work_dir": str(work),
}
pathlib.Path(out).write_text(json.dumps(doc, indent=2) + "\n")
print(json.dumps({k: doc[k] for k in ("ok", "missing", "adapter_kind", "elapsed_seconds", "ratios")}, indent=2))
sys.exit(0 if doc["ok"] else 1)
EOF
