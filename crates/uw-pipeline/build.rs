//! Finds the shipped CNN weights under the repository's `models/` folder
//! (`models/<name>/features.onnx`, and `head.onnx` for the fcn nets). Each model found sets
//! `cfg(uw_model_<name>)` (dashes as underscores), and `estimate::cnn` embeds it with
//! `include_bytes!`; a model not found is not embedded, and asking for it as the shipped default
//! is an error naming the missing file (a build never fails for want of weights).

use std::path::Path;

const MODELS: [(&str, bool); 5] = [
    ("mc-cnn-fast", false),
    ("ms-cnn-lin", false),
    ("ms-cnn-lin-trans", false),
    ("ms-cnn-fcn", true),
    ("ms-cnn-fcn-trans", true),
];

fn main() {
    for (name, _) in MODELS {
        println!(
            "cargo::rustc-check-cfg=cfg(uw_model_{})",
            name.replace('-', "_")
        );
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models");
    // Cargo scans a watched folder recursively. A missing path would count as changed on every
    // build (rebuilding this crate each time), so without `models/` only this script is watched:
    // after creating the folder for the first time, `touch crates/uw-pipeline/build.rs`.
    println!("cargo::rerun-if-changed=build.rs");
    if !root.is_dir() {
        return;
    }
    println!("cargo::rerun-if-changed={}", root.display());
    for (name, head) in MODELS {
        let dir = root.join(name);
        let files: &[&str] = if head {
            &["features.onnx", "head.onnx"]
        } else {
            &["features.onnx"]
        };
        if files.iter().all(|f| dir.join(f).is_file()) {
            println!("cargo::rustc-cfg=uw_model_{}", name.replace('-', "_"));
        }
    }
}
