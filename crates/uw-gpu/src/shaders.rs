//! Every WGSL source of the crate, loaded in this one place with `include_str!`.
//!
//! Kernels live in `shaders/<kind>/<name>.wgsl`; shared snippets in `shaders/common/` are
//! prepended (in [`COMMON`] order) to every kernel by [`kernel_source`]. The binding-order rule
//! is written down in `shaders/README.md`: `@binding(0)` the uniform parameters (starting with the
//! row [`Tile`](crate::device) geometry), then the read-only inputs, then the output last.

/// Shared snippets, `(path relative to shaders/, source)`.
pub const COMMON: &[(&str, &str)] = &[("common/tile.wgsl", include_str!("../shaders/common/tile.wgsl"))];

/// Kernels, `(path relative to shaders/, source without the common snippets)`.
pub const KERNELS: &[(&str, &str)] = &[
    ("conv/conv2d.wgsl", include_str!("../shaders/conv/conv2d.wgsl")),
    ("pool/maxpool2x2.wgsl", include_str!("../shaders/pool/maxpool2x2.wgsl")),
    ("layout/crop.wgsl", include_str!("../shaders/layout/crop.wgsl")),
    ("layout/upsample.wgsl", include_str!("../shaders/layout/upsample.wgsl")),
    ("norm/l2_normalize.wgsl", include_str!("../shaders/norm/l2_normalize.wgsl")),
    ("cost/dot.wgsl", include_str!("../shaders/cost/dot.wgsl")),
    ("cost/mlp.wgsl", include_str!("../shaders/cost/mlp.wgsl")),
    ("cost/wta.wgsl", include_str!("../shaders/cost/wta.wgsl")),
];

/// The full source of kernel `path` (common snippets + kernel), or `None` if unknown.
pub fn kernel_source(path: &str) -> Option<String> {
    let (_, body) = KERNELS.iter().find(|(p, _)| *p == path)?;
    let mut s = String::new();
    for (p, c) in COMMON {
        s.push_str(&format!("// ---- {p}\n{c}\n"));
    }
    s.push_str(&format!("// ---- {path}\n{body}"));
    Some(s)
}
