//! Finds the shipped network weights under the repository's `models/` folder: the matchers'
//! `models/<name>/features.onnx` (and `head.onnx` for the fcn nets), the segmentation U-Net's
//! `models/unet/model.onnx` and the texture restorer's `models/restore/model.onnx`. Each model
//! found sets `cfg(uw_model_<name>)` (dashes as underscores), and `estimate::cnn`, `segment`
//! and `texture` embed it with `include_bytes!`; a model not found is not embedded, and asking
//! for it as the shipped default is an error naming the missing file (a build never fails for
//! want of weights).

use std::path::Path;

/// `(folder, files)` of every shipped model.
const MODELS: [(&str, &[&str]); 7] = [
    ("mc-cnn-fast", &["features.onnx"]),
    ("ms-cnn-lin", &["features.onnx"]),
    ("ms-cnn-lin-trans", &["features.onnx"]),
    ("ms-cnn-fcn", &["features.onnx", "head.onnx"]),
    ("ms-cnn-fcn-trans", &["features.onnx", "head.onnx"]),
    ("unet", &["model.onnx"]),
    ("restore", &["model.onnx"]),
];

fn main() {
    for (name, _) in MODELS {
        println!("cargo::rustc-check-cfg=cfg(uw_model_{})", name.replace('-', "_"));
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
    for (name, files) in MODELS {
        let dir = root.join(name);
        if files.iter().all(|f| dir.join(f).is_file()) {
            println!("cargo::rustc-cfg=uw_model_{}", name.replace('-', "_"));
        }
    }
}
