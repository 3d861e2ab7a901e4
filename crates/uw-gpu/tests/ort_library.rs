//! Finding `libonnxruntime` (`uw_gpu::ort::find_ort_library`) on made-up directory layouts: the
//! documented order (ORT_DYLIB_PATH, VIRTUAL_ENV, beside the executable, a `.venv` above the
//! executable or the current directory), the source reported, and an error that names every
//! place and the fix. Pure file-system checks in a temporary directory; no library is loaded.

use std::path::{Path, PathBuf};

use uw_gpu::ort::{OrtSearch, OrtSource, find_ort_library};

/// A fresh temporary directory for one test.
fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("uw-ort-lib-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn touch(p: &Path) -> PathBuf {
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(p, b"not really a library").unwrap();
    p.to_path_buf()
}

/// `venv`'s wheel library, as pip installs onnxruntime 1.32.
fn wheel(venv: &Path) -> PathBuf {
    let capi = venv.join("lib/python3.11/site-packages/onnxruntime/capi");
    touch(&capi.join("libonnxruntime_providers_shared.so"));
    touch(&capi.join("libonnxruntime.so.1.32.0"))
}

/// Each place wins over the ones after it, and reports itself: ORT_DYLIB_PATH, then
/// VIRTUAL_ENV, then beside the executable, then a `.venv` above the executable, then one above
/// the current directory (the provider library is never picked).
#[test]
fn the_order_of_places() {
    let d = scratch("order");
    let env_lib = touch(&d.join("custom/libonnxruntime.so.1.32.0"));
    let venv_lib = wheel(&d.join("active-venv"));
    let exe = d.join("checkout/target/debug/uw-recon");
    let beside = touch(&d.join("checkout/target/debug/libonnxruntime.so.1.32.0"));
    let dotvenv = wheel(&d.join("checkout/.venv"));
    let cwd_venv = wheel(&d.join("elsewhere/.venv"));
    let mut s = OrtSearch {
        ort_dylib_path: Some(env_lib.clone()),
        virtual_env: Some(d.join("active-venv")),
        exe: Some(exe),
        cwd: Some(d.join("elsewhere/sub")),
    };
    assert_eq!(find_ort_library(&s).unwrap(), (env_lib, OrtSource::EnvVar));
    s.ort_dylib_path = None;
    assert_eq!(find_ort_library(&s).unwrap(), (venv_lib, OrtSource::VirtualEnv));
    s.virtual_env = None;
    assert_eq!(find_ort_library(&s).unwrap(), (beside.clone(), OrtSource::BesideExecutable));
    std::fs::remove_file(&beside).unwrap();
    assert_eq!(find_ort_library(&s).unwrap(), (dotvenv, OrtSource::DotVenv));
    std::fs::remove_dir_all(d.join("checkout/.venv")).unwrap();
    assert_eq!(find_ort_library(&s).unwrap(), (cwd_venv, OrtSource::DotVenv));
    std::fs::remove_dir_all(&d).unwrap();
}

/// ORT_DYLIB_PATH naming a missing file is an error saying so (not a silent fall-through to
/// another library); nothing found anywhere is an error listing the places and the fix.
#[test]
fn errors_name_the_places_and_the_fix() {
    let d = scratch("errors");
    let s = OrtSearch { ort_dylib_path: Some(d.join("missing.so")), ..Default::default() };
    let e = find_ort_library(&s).unwrap_err().to_string();
    assert!(
        e.contains("ORT_DYLIB_PATH=") && e.contains("missing.so") && e.contains("not a file"),
        "{e}"
    );
    let s = OrtSearch {
        ort_dylib_path: None,
        virtual_env: Some(d.join("empty-venv")),
        exe: Some(d.join("bin/uw-recon")),
        cwd: Some(d.clone()),
    };
    let e = find_ort_library(&s).unwrap_err().to_string();
    for needle in [
        "ORT_DYLIB_PATH",
        "VIRTUAL_ENV=",
        "empty-venv",
        "beside the executable",
        ".venv",
        "pip install onnxruntime==1.32.0",
    ] {
        assert!(e.contains(needle), "`{needle}` missing from: {e}");
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// No path is baked in at build time: the crate's sources contain no `env!` / `option_env!`
/// naming a virtualenv or the ONNX Runtime library, and no build script exists.
#[test]
fn nothing_is_baked_in() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    assert!(!root.join("build.rs").exists());
    let src = std::fs::read_to_string(root.join("src/ort.rs")).unwrap();
    assert!(
        !src.contains("env!(") && !src.contains("CARGO_MANIFEST_DIR"),
        "src/ort.rs must search at run time only"
    );
}
