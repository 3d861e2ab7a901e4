//! Helpers shared by the integration tests: seeded data, and the devices that tests need.
//!
//! A test that needs a Vulkan adapter or ONNX Runtime and finds none prints `SKIP` and passes,
//! except under CI (`CI` set to anything but `false`/`0`), where that is a failure: CI installs
//! lavapipe and the onnxruntime wheel, so a missing one means the tests did not run.
#![allow(dead_code)]

use std::path::PathBuf;

use uw_gpu::Tensor;

/// Whether we run under CI (`CI` set and not `false`/`0`/empty).
pub fn under_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| !v.is_empty() && v != "false" && v != "0")
}

/// `Some(value)` when a device is there; `None` (test skipped, with the reason printed) when it
/// is not and we are not under CI; a panic under CI.
pub fn required<T>(what: &str, r: uw_gpu::Result<T>) -> Option<T> {
    match r {
        Ok(v) => Some(v),
        Err(e) if under_ci() => panic!(
            "{what} is required under CI (CI={:?}): {e}",
            std::env::var("CI").unwrap_or_default()
        ),
        Err(e) => {
            eprintln!("SKIP: no {what}: {e}");
            None
        }
    }
}

/// The default GPU, opened once per test binary.
#[cfg(feature = "wgpu")]
pub fn gpu() -> Option<std::sync::Arc<uw_gpu::gpu::GpuContext>> {
    use std::sync::{Arc, OnceLock};
    static G: OnceLock<Option<Arc<uw_gpu::gpu::GpuContext>>> = OnceLock::new();
    G.get_or_init(|| {
        required(
            "Vulkan adapter (install mesa-vulkan-drivers libvulkan1)",
            uw_gpu::gpu::GpuContext::new().map(Arc::new),
        )
    })
    .clone()
}

/// Whether ONNX Runtime loads (skips / fails as [`required`]).
#[cfg(feature = "ort")]
pub fn ort_present() -> bool {
    required(
        "ONNX Runtime (pip install onnxruntime==1.32.0 or set ORT_DYLIB_PATH)",
        uw_gpu::ort::environment().map(|_| ()),
    )
    .is_some()
}

/// A fixture in `tests/data`.
pub fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(name)
}

/// SplitMix64, uniform in `[-1, 1)`: seeded test data without dependencies.
pub struct Rng(pub u64);

impl Rng {
    pub fn next(&mut self) -> f32 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 40) as f32 / (1u64 << 23) as f32 - 1.0
    }

    pub fn tensor(&mut self, shape: [usize; 4]) -> Tensor {
        Tensor::from_fn(shape, |_, _, _, _| self.next())
    }

    pub fn conv(
        &mut self,
        cin: usize,
        cout: usize,
        k: usize,
        dil: usize,
        same: bool,
        relu: bool,
    ) -> uw_gpu::Conv2d {
        let w = self.tensor([cout, cin, k, k]);
        let b = (0..cout).map(|_| self.next()).collect();
        if same {
            uw_gpu::Conv2d::same(w, b, dil, relu)
        } else {
            uw_gpu::Conv2d::valid(w, b, dil, relu)
        }
    }
}

/// A smooth random grey image in `[0, 1]` (seeded), `w x h`, as a `[1, 1, h, w]` tensor.
pub fn image(w: usize, h: usize, seed: u64) -> Tensor {
    let mut rng = uw_core::rng::Rng::new(seed);
    let cw = w / 4 + 2;
    let coarse: Vec<f64> = (0..cw * (h / 4 + 2)).map(|_| rng.uniform()).collect();
    Tensor::from_chw(1, h, w, |_, y, x| {
        (0.7 * coarse[(y / 4) * cw + x / 4] + 0.3 * rng.uniform()) as f32
    })
}
