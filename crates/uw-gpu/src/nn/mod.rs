//! Learned stereo matchers: network specs loaded from ONNX ([`net`], [`onnx`]), run by one
//! [`FeatureExtractor`] on a chosen [`Backend`], and matched by a cost volume ([`volume`]).
//!
//! Backends:
//! - [`Backend::Wgpu`]: the WGSL kernels of this crate ([`wgpu`] maps the network onto them);
//!   the cost volume runs on the same device.
//! - [`Backend::Ort`]: ONNX Runtime on the CPU ([`ort`]), loaded at run time from the PyPI
//!   wheel. The cost volume is then computed by the CPU code of [`volume`] (features are the
//!   expensive part; the ms-cnn-fcn head is evaluated with its first layer split per image, see
//!   [`volume`], which ONNX Runtime could not do on a pair graph).
//! - [`Backend::Cpu`]: the reference forward pass ([`reference`]).
//! - [`Backend::Auto`]: a real GPU if present (wgpu), else ONNX Runtime if its library is found,
//!   else the CPU reference.

pub mod error;
pub mod net;
pub mod onnx;
pub mod ort;
pub mod reference;
pub mod volume;
pub mod wgpu;

pub use error::{NetError, Result};
pub use net::{Conv, Layer, Matcher, Network, Node, PadMode};
pub use reference::FeatureMap;
pub use volume::{CostVolume, Direction, FcnHead, Similarity};

/// Where a network runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Backend {
    /// Pick: a real GPU -> wgpu; else ONNX Runtime if found; else the CPU reference.
    Auto,
    /// WGSL kernels on wgpu (Vulkan; a real GPU or lavapipe).
    Wgpu,
    /// ONNX Runtime, CPU execution provider.
    Ort,
    /// The CPU reference implementation.
    Cpu,
}

impl Backend {
    /// `auto`, `wgpu`, `ort` or `cpu`.
    pub fn name(self) -> &'static str {
        match self {
            Backend::Auto => "auto",
            Backend::Wgpu => "wgpu",
            Backend::Ort => "ort",
            Backend::Cpu => "cpu",
        }
    }

    /// The concrete backend [`Backend::Auto`] stands for on this machine (others map to
    /// themselves).
    pub fn resolve(self) -> Backend {
        match self {
            Backend::Auto if wgpu::real_gpu_present() => Backend::Wgpu,
            Backend::Auto if ort::available() => Backend::Ort,
            Backend::Auto => Backend::Cpu,
            b => b,
        }
    }
}

impl std::str::FromStr for Backend {
    type Err = NetError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "auto" => Ok(Backend::Auto),
            "wgpu" => Ok(Backend::Wgpu),
            "ort" => Ok(Backend::Ort),
            "cpu" => Ok(Backend::Cpu),
            _ => Err(NetError::InvalidParameter {
                name: "backend".into(),
                reason: format!("unknown backend `{s}`; use auto, wgpu, ort or cpu"),
            }),
        }
    }
}

enum Engine {
    Cpu,
    Ort(ort::OrtNetwork),
    Wgpu(wgpu::WgpuNetwork),
}

/// Runs a feature network on images with one backend.
pub struct FeatureExtractor {
    net: Network,
    backend: Backend,
    engine: Engine,
}

impl std::fmt::Debug for FeatureExtractor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FeatureExtractor").field("net", &self.net.name).field("backend", &self.backend).finish_non_exhaustive()
    }
}

impl FeatureExtractor {
    /// Prepares `net` on `backend` (ONNX Runtime with its default thread count).
    pub fn new(net: Network, backend: Backend) -> Result<Self> {
        Self::with_threads(net, backend, 0)
    }

    /// Prepares `net` on `backend`; `threads` limits CPU threads of ONNX Runtime (0 = default).
    pub fn with_threads(net: Network, backend: Backend, threads: usize) -> Result<Self> {
        net.validate()?;
        let backend = backend.resolve();
        let engine = match backend {
            Backend::Cpu => Engine::Cpu,
            Backend::Ort => Engine::Ort(ort::OrtNetwork::new(&net, threads)?),
            Backend::Wgpu => Engine::Wgpu(wgpu::WgpuNetwork::new(wgpu::context()?, &net)?),
            Backend::Auto => unreachable!("resolved above"),
        };
        Ok(FeatureExtractor { net, backend, engine })
    }

    /// The backend in use (never `Auto`).
    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// The network.
    pub fn network(&self) -> &Network {
        &self.net
    }

    /// Features of a `C x H x W` input.
    pub fn extract(&mut self, x: &FeatureMap) -> Result<FeatureMap> {
        match &mut self.engine {
            Engine::Cpu => reference::forward(&self.net, x),
            Engine::Ort(o) => o.run(x),
            Engine::Wgpu(g) => g.run(x),
        }
    }

    /// The matching cost volume of two feature maps from this extractor, on the same backend:
    /// on wgpu the device's cost-volume kernels, otherwise the CPU code of [`volume`] (see there
    /// for the definitions; the result is the same layout on every backend).
    pub fn cost_volume(
        &self,
        left: &FeatureMap,
        right: &FeatureMap,
        disparities: usize,
        direction: Direction,
        similarity: &Similarity,
    ) -> Result<CostVolume> {
        match &self.engine {
            Engine::Wgpu(g) => volume::compute_wgpu(g.context(), left, right, disparities, direction, similarity),
            _ => CostVolume::compute(left, right, disparities, direction, similarity),
        }
    }

    /// Features of a grey float image.
    pub fn extract_image(&mut self, img: &image::ImageBuffer<image::Luma<f32>, Vec<f32>>) -> Result<FeatureMap> {
        self.extract(&FeatureMap::from_image(img))
    }
}

/// A learned matcher: its feature network and how features are compared.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoNet {
    /// Which matcher.
    pub kind: Matcher,
    /// The feature network (applied to left and right alike).
    pub features: Network,
    /// Dot product or the ms-cnn-fcn head.
    pub similarity: Similarity,
}

impl StereoNet {
    /// Random weights (seeded) at the matchers' sizes: 4 layers of 64 channels (per branch for
    /// the multi-scale nets); the ms-cnn-fcn head is 256 -> 64 -> 1.
    pub fn random(kind: Matcher, seed: u64) -> Self {
        let (features, similarity) = match kind {
            Matcher::McCnnFast => (Network::mc_cnn_fast(1, 64, 4, seed), Similarity::Dot),
            Matcher::MsCnnLin => (Network::ms_cnn(1, 64, 4, true, seed), Similarity::Dot),
            Matcher::MsCnnFcn => (Network::ms_cnn(1, 64, 4, false, seed), Similarity::Fcn(FcnHead::random(128, 64, 2, seed ^ 1))),
        };
        StereoNet { kind, features, similarity }
    }
}
