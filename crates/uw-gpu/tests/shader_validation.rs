//! Every `.wgsl` file under `shaders/` parses and validates with naga (no device needed), and is
//! registered in `src/shaders.rs` (so none is forgotten or loaded from elsewhere).

use std::path::{Path, PathBuf};

fn wgsl_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).expect("read shaders dir") {
        let p = e.expect("dir entry").path();
        if p.is_dir() {
            wgsl_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "wgsl") {
            out.push(p);
        }
    }
}

fn validate(name: &str, src: &str) {
    let module = naga::front::wgsl::parse_str(src)
        .unwrap_or_else(|e| panic!("{name}: parse error:\n{}", e.emit_to_string(src)));
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::empty(),
    )
    .validate(&module)
    .unwrap_or_else(|e| panic!("{name}: validation error:\n{}", e.emit_to_string(src)));
}

#[test]
fn every_wgsl_file_is_registered_and_valid() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut files = Vec::new();
    wgsl_files(&root, &mut files);
    assert!(files.len() >= 9, "expected the kernels and common snippets, found {files:?}");
    for f in files {
        let rel = f.strip_prefix(&root).unwrap().to_string_lossy().replace('\\', "/");
        let on_disk = std::fs::read_to_string(&f).unwrap();
        if rel.starts_with("common/") {
            let (_, src) = uw_gpu::shaders::COMMON
                .iter()
                .find(|(p, _)| *p == rel)
                .unwrap_or_else(|| panic!("{rel} not listed in shaders::COMMON"));
            assert_eq!(*src, on_disk, "{rel}: include_str! content differs");
            validate(&rel, src);
        } else {
            let (_, src) = uw_gpu::shaders::KERNELS
                .iter()
                .find(|(p, _)| *p == rel)
                .unwrap_or_else(|| panic!("{rel} not listed in shaders::KERNELS"));
            assert_eq!(*src, on_disk, "{rel}: include_str! content differs");
            let full = uw_gpu::shaders::kernel_source(&rel).unwrap();
            assert!(full.contains("fn main("), "{rel}: kernels have entry point `main`");
            validate(&rel, &full);
        }
    }
}

/// Binding-order rule (shaders/README.md): binding 0 is the uniform params, the last binding is
/// the only read_write storage, everything between is read-only (storage or uniform).
#[test]
fn kernels_follow_the_binding_order_rule() {
    for (path, src) in uw_gpu::shaders::KERNELS {
        let mut decls: Vec<(u32, String)> = src
            .lines()
            .filter(|l| l.contains("@binding("))
            .map(|l| {
                let n: u32 = l
                    .split("@binding(")
                    .nth(1)
                    .unwrap()
                    .split(')')
                    .next()
                    .unwrap()
                    .parse()
                    .unwrap();
                (n, l.to_string())
            })
            .collect();
        decls.sort();
        assert!(decls.len() >= 2, "{path}: needs params and an output");
        for (i, (n, l)) in decls.iter().enumerate() {
            assert_eq!(*n as usize, i, "{path}: bindings must be contiguous from 0");
            if i == 0 {
                assert!(
                    l.contains("var<uniform> p: Params"),
                    "{path}: binding 0 must be the params uniform: {l}"
                );
            } else if i + 1 == decls.len() {
                assert!(
                    l.contains("read_write"),
                    "{path}: last binding must be the read_write output: {l}"
                );
            } else {
                assert!(
                    l.contains("var<storage, read>") || l.contains("var<uniform>"),
                    "{path}: inputs are read-only storage or uniform: {l}"
                );
            }
        }
    }
}
