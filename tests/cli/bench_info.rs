//! `uw-recon info` and `uw-recon bench` end to end: the ONNX Runtime library and how it was
//! found (human and `--json`), and the learned-matching benchmark on the CPU backend.

#[path = "../support/scratch.rs"]
mod scratch;

use std::path::Path;
use std::process::{Command, Output};

fn uw_recon(envs: &[(&str, &Path)]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_uw-recon"));
    // The search must see only what each test sets.
    c.env_remove("ORT_DYLIB_PATH").env_remove("VIRTUAL_ENV");
    for (k, v) in envs {
        c.env(k, v);
    }
    c
}

fn ok(o: Output) -> String {
    assert!(o.status.success(), "exit {:?}: {}", o.status, String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap()
}

/// `info --json` reports the library ORT_DYLIB_PATH names, found via `env_var`; with only
/// VIRTUAL_ENV set, the wheel's library found via `virtual_env`; with ORT_DYLIB_PATH naming a
/// missing file, `available: false` and an error naming it. The human form says the same.
/// (The files are stand-ins: `info` finds the library, it does not need it to load.)
#[test]
fn info_reports_the_onnxruntime_library_and_its_source() {
    let d = scratch::scratch_dir("info");
    let lib = d.join("libonnxruntime.so.1.32.0");
    std::fs::write(&lib, b"stand-in").unwrap();
    let json = |envs: &[(&str, &Path)]| -> serde_json::Value {
        serde_json::from_str(&ok(uw_recon(envs).args(["info", "--json"]).output().unwrap()))
            .unwrap()
    };
    let v = json(&[("ORT_DYLIB_PATH", &lib)]);
    assert_eq!(v["onnxruntime"]["available"], true, "{v}");
    assert_eq!(v["onnxruntime"]["found_via"], "env_var");
    assert_eq!(v["onnxruntime"]["library"], lib.to_str().unwrap());
    assert!(
        v["gpu"]["available"].is_boolean()
            && v["backends_compiled"].as_array().unwrap().contains(&"cpu".into())
    );
    assert!(["wgpu", "ort", "cpu"].contains(&v["auto_backend"].as_str().unwrap()), "{v}");

    let venv = d.join("venv");
    let wheel = venv.join("lib/python3.11/site-packages/onnxruntime/capi/libonnxruntime.so.1.32.0");
    std::fs::create_dir_all(wheel.parent().unwrap()).unwrap();
    std::fs::write(&wheel, b"stand-in").unwrap();
    let v = json(&[("VIRTUAL_ENV", &venv)]);
    assert_eq!(
        (v["onnxruntime"]["found_via"].as_str(), v["onnxruntime"]["library"].as_str()),
        (Some("virtual_env"), wheel.to_str())
    );

    let v = json(&[("ORT_DYLIB_PATH", &d.join("missing.so"))]);
    assert_eq!(v["onnxruntime"]["available"], false);
    assert!(v["onnxruntime"]["error"].as_str().unwrap().contains("missing.so"), "{v}");

    let text = ok(uw_recon(&[("ORT_DYLIB_PATH", &lib)]).arg("info").output().unwrap());
    assert!(
        text.contains(&format!("onnxruntime: {} (found via ORT_DYLIB_PATH)", lib.display())),
        "{text}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

/// `bench --backend cpu --json` on a small pair: every stage is timed, and WTA of both volumes
/// finds the pair's true shift (disparities/3 = 4 px) at >= 90% of the pixels whose partner is
/// inside (random weights still separate random texture; a wrong cost sign or direction gives
/// almost none).
#[test]
fn bench_on_the_cpu_backend() {
    let out = ok(uw_recon(&[])
        .args(["bench", "--backend", "cpu", "--size", "64x24", "--disparities", "12", "--json"])
        .output()
        .unwrap());
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!((v["backend"].as_str(), v["true_shift_px"].as_u64()), (Some("cpu"), Some(4)), "{v}");
    for s in ["features_left", "features_right", "cost_volume_left", "cost_volume_right", "wta"] {
        assert!(v["stages"][s].as_f64().is_some_and(|t| t >= 0.0), "stage {s}: {v}");
    }
    for side in ["left", "right"] {
        let f = v["fraction_at_true_shift"][side].as_f64().unwrap();
        assert!(f >= 0.9, "{side}: {f} at the true shift");
    }
}

/// An unknown backend is an error listing the four.
#[test]
fn bench_rejects_an_unknown_backend() {
    let o = uw_recon(&[]).args(["bench", "--backend", "gpu"]).output().unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("auto, wgpu, ort or cpu"), "{err}");
}
