//! The one backend choice ([`Backend`]) and a network prepared on it ([`FeatureExtractor`]):
//! features of an image, and the cost volume of two feature maps, on the same backend.

use std::sync::Arc;

use crate::cost::{CostVolume, CostVolumeSpec, MatchOutput};
use crate::cpu;
use crate::error::{Error, Result, invalid};
use crate::net::Network;
use crate::tensor::Tensor;

/// Where the work runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Backend {
    /// Pick on this machine: a hardware GPU -> `Wgpu`; else ONNX Runtime if its library loads
    /// -> `Ort`; else `Cpu`. A software Vulkan device (lavapipe) is never picked: ONNX Runtime
    /// is several times faster on the same CPU.
    Auto,
    /// The WGSL kernels on wgpu (Vulkan: a GPU or lavapipe); cargo feature `wgpu`. Features and
    /// cost volume both run on the device.
    Wgpu,
    /// ONNX Runtime on the CPU (cargo feature `ort`), running the network's ONNX file as given;
    /// the cost volume runs on the CPU reference.
    Ort,
    /// The CPU reference ([`crate::cpu`]).
    Cpu,
}

impl Backend {
    /// All backends, in the order of [`Backend::name`]s in messages.
    pub const ALL: [Backend; 4] = [Backend::Auto, Backend::Wgpu, Backend::Ort, Backend::Cpu];

    /// `auto`, `wgpu`, `ort` or `cpu`.
    pub fn name(self) -> &'static str {
        match self {
            Backend::Auto => "auto",
            Backend::Wgpu => "wgpu",
            Backend::Ort => "ort",
            Backend::Cpu => "cpu",
        }
    }

    /// Whether this build contains the backend (`Auto` and `Cpu` always).
    pub fn compiled(self) -> bool {
        match self {
            Backend::Wgpu => cfg!(feature = "wgpu"),
            Backend::Ort => cfg!(feature = "ort"),
            Backend::Auto | Backend::Cpu => true,
        }
    }

    /// `Ok` if this build contains the backend, else [`Error::NotCompiled`] naming the feature.
    pub fn check_compiled(self) -> Result<()> {
        match self {
            Backend::Wgpu | Backend::Ort if !self.compiled() => {
                Err(Error::NotCompiled { backend: self.name(), feature: self.name() })
            }
            _ => Ok(()),
        }
    }

    /// The concrete backend [`Backend::Auto`] stands for on this machine (others map to
    /// themselves). Decided once per process: a Vulkan adapter is opened only where the
    /// machine has a GPU device node (`/dev/dri/renderD*`, `/dev/nvidia*`, `/dev/dxg` on
    /// Linux), so a machine without one never loads the Vulkan loader (nor prints its
    /// warnings) for `auto`; then ONNX Runtime is loaded if it can be.
    pub fn resolve(self) -> Backend {
        match self {
            Backend::Auto if hardware_gpu_present() => Backend::Wgpu,
            Backend::Auto if ort_available() => Backend::Ort,
            Backend::Auto => Backend::Cpu,
            b => b,
        }
    }
}

impl std::fmt::Display for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Backend {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Backend::ALL.into_iter().find(|b| b.name() == s).ok_or_else(|| {
            invalid("backend", format!("unknown backend `{s}`; use auto, wgpu, ort or cpu"))
        })
    }
}

#[cfg(feature = "wgpu")]
fn hardware_gpu_present() -> bool {
    static PRESENT: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *PRESENT.get_or_init(|| {
        gpu_device_node_present()
            && crate::gpu::GpuContext::new().is_ok_and(|g| g.info().device_type != "Cpu")
    })
}

/// Whether the machine may have a hardware GPU: a GPU device node on Linux (a software Vulkan
/// device needs none); elsewhere, assumed so (the adapter decides).
#[cfg(feature = "wgpu")]
fn gpu_device_node_present() -> bool {
    if !cfg!(target_os = "linux") {
        return true;
    }
    let node = |dir: &str, prefix: &str| {
        std::fs::read_dir(dir).is_ok_and(|d| {
            d.filter_map(|e| e.ok())
                .any(|e| e.file_name().to_str().is_some_and(|n| n.starts_with(prefix)))
        })
    };
    node("/dev/dri", "renderD")
        || node("/dev", "nvidia")
        || std::path::Path::new("/dev/dxg").exists()
}
#[cfg(not(feature = "wgpu"))]
fn hardware_gpu_present() -> bool {
    false
}

#[cfg(feature = "ort")]
fn ort_available() -> bool {
    crate::ort::available()
}
#[cfg(not(feature = "ort"))]
fn ort_available() -> bool {
    false
}

/// Options of [`FeatureExtractor::with_options`].
#[derive(Clone, Debug, Default)]
pub struct BackendOptions {
    /// Intra-op CPU threads of ONNX Runtime (0: its default, all cores).
    pub ort_threads: usize,
    /// An already opened GPU to use (shares its compiled pipelines); `None` opens the default
    /// adapter.
    #[cfg(feature = "wgpu")]
    pub gpu: Option<Arc<crate::gpu::GpuContext>>,
}

enum Engine {
    Cpu,
    #[cfg(feature = "ort")]
    Ort(crate::ort::OrtSession),
    #[cfg(feature = "wgpu")]
    Wgpu(crate::gpu::WgpuNetwork),
}

/// A feature network prepared on one backend.
pub struct FeatureExtractor {
    net: Arc<Network>,
    backend: Backend,
    engine: Engine,
}

impl std::fmt::Debug for FeatureExtractor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FeatureExtractor")
            .field("net", &self.net.name)
            .field("backend", &self.backend)
            .finish_non_exhaustive()
    }
}

impl FeatureExtractor {
    /// Prepares `net` on `backend` with default options.
    pub fn new(net: Network, backend: Backend) -> Result<Self> {
        Self::with_options(net, backend, &BackendOptions::default())
    }

    /// Prepares `net` on `backend` (`Auto` is resolved first). On `ort` the session runs the
    /// ONNX bytes the network was loaded from ([`Network::onnx`]), or, for a network built in
    /// Rust, the ONNX that [`Network::to_onnx`] writes.
    pub fn with_options(net: Network, backend: Backend, opts: &BackendOptions) -> Result<Self> {
        backend.check_compiled()?;
        net.validate()?;
        let backend = backend.resolve();
        let engine = match backend {
            Backend::Cpu => Engine::Cpu,
            #[cfg(feature = "ort")]
            Backend::Ort => {
                let bytes = match &net.onnx {
                    Some(b) => b.to_vec(),
                    None => net.to_onnx().encode(),
                };
                Engine::Ort(crate::ort::OrtSession::from_bytes(
                    &bytes,
                    net.input_channels,
                    opts.ort_threads,
                )?)
            }
            #[cfg(feature = "wgpu")]
            Backend::Wgpu => {
                let ctx = match &opts.gpu {
                    Some(g) => g.clone(),
                    None => Arc::new(crate::gpu::GpuContext::new()?),
                };
                Engine::Wgpu(crate::gpu::WgpuNetwork::new(ctx, &net)?)
            }
            other => {
                other.check_compiled()?;
                unreachable!("`{other}` is compiled in but has no engine")
            }
        };
        let _ = opts;
        Ok(FeatureExtractor { net: Arc::new(net), backend, engine })
    }

    /// The backend in use (never `Auto`).
    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// The network.
    pub fn network(&self) -> &Network {
        &self.net
    }

    /// The GPU this extractor runs on (`wgpu` backend only).
    #[cfg(feature = "wgpu")]
    pub fn gpu(&self) -> Option<&Arc<crate::gpu::GpuContext>> {
        match &self.engine {
            Engine::Wgpu(g) => Some(g.context()),
            _ => None,
        }
    }

    /// Features of a `[1, C, H, W]` input, on the host.
    pub fn extract(&mut self, x: &Tensor) -> Result<Tensor> {
        match &mut self.engine {
            Engine::Cpu => cpu::forward(&self.net, x),
            #[cfg(feature = "ort")]
            Engine::Ort(o) => o.run(x),
            #[cfg(feature = "wgpu")]
            Engine::Wgpu(g) => g.run(x),
        }
    }

    /// Cost volume and winner-take-all of two feature maps on this backend (wgpu: the device
    /// kernels; ort and cpu: [`cpu::match_features`]); the same convention everywhere
    /// ([`crate::cost`]). The volume is returned when `keep_volume`.
    pub fn match_features(
        &self,
        left: &Tensor,
        right: &Tensor,
        spec: &CostVolumeSpec,
        keep_volume: bool,
    ) -> Result<MatchOutput> {
        match &self.engine {
            #[cfg(feature = "wgpu")]
            Engine::Wgpu(g) => {
                let ctx = g.context();
                cpu::check_pair(left, right)?;
                ctx.match_features(&ctx.upload(left)?, &ctx.upload(right)?, spec, keep_volume)
            }
            _ => cpu::match_features(left, right, spec, keep_volume),
        }
    }

    /// Features of two images and their cost volume (and WTA). On wgpu the features never leave
    /// the device.
    pub(crate) fn match_images(
        &mut self,
        left: &Tensor,
        right: &Tensor,
        spec: &CostVolumeSpec,
        keep_volume: bool,
    ) -> Result<MatchOutput> {
        match &self.engine {
            #[cfg(feature = "wgpu")]
            Engine::Wgpu(g) => {
                let (fl, fr) = (g.run_on_device(left)?, g.run_on_device(right)?);
                g.context().match_features(&fl, &fr, spec, keep_volume)
            }
            _ => {
                let (fl, fr) = (self.extract(left)?, self.extract(right)?);
                cpu::match_features(&fl, &fr, spec, keep_volume)
            }
        }
    }

    /// [`match_features`](Self::match_features) returning only the volume.
    pub fn cost_volume(
        &self,
        left: &Tensor,
        right: &Tensor,
        spec: &CostVolumeSpec,
    ) -> Result<CostVolume> {
        Ok(self.match_features(left, right, spec, true)?.volume.expect("volume kept"))
    }
}
