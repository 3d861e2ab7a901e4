//! ONNX Runtime backend (CPU execution provider) through the `ort` crate with `load-dynamic`:
//! `libonnxruntime.so` is loaded at run time from the PyPI `onnxruntime` wheel in the project's
//! virtualenv or from `ORT_DYLIB_PATH`. Networks built or loaded here run on it as the ONNX we
//! write ([`Network::to_onnx`]), so ONNX Runtime sees exactly the folded network the other
//! backends run.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::environment::Environment;
use ort::session::Session;
use ort::session::builder::GraphOptimizationLevel;
use ort::value::TensorRef;

use super::reference::FeatureMap;
use super::error::{NetError as Error, Result};
use super::net::Network;

const BACKEND: &str = "ort";

/// Where `libonnxruntime.so.*` is: `ORT_DYLIB_PATH` if set, else the `onnxruntime` wheel in
/// `$VIRTUAL_ENV`, `./.venv` or the workspace's `.venv`.
pub fn find_library() -> Result<PathBuf> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        let p = PathBuf::from(p);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(Error::BackendUnavailable {
                backend: BACKEND,
                reason: format!("ORT_DYLIB_PATH={} is not a file; point it at libonnxruntime.so.*", p.display()),
            })
        };
    }
    let mut venvs: Vec<PathBuf> = std::env::var_os("VIRTUAL_ENV").map(PathBuf::from).into_iter().collect();
    venvs.push(PathBuf::from(".venv"));
    venvs.push(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv"));
    for venv in &venvs {
        let Ok(libs) = std::fs::read_dir(venv.join("lib")) else { continue };
        for py in libs.flatten() {
            let capi = py.path().join("site-packages/onnxruntime/capi");
            let Ok(files) = std::fs::read_dir(&capi) else { continue };
            let mut found: Vec<PathBuf> = files
                .flatten()
                .map(|f| f.path())
                .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("libonnxruntime.so")))
                .collect();
            found.sort();
            if let Some(p) = found.pop() {
                return Ok(p);
            }
        }
    }
    Err(Error::BackendUnavailable {
        backend: BACKEND,
        reason: format!(
            "libonnxruntime.so not found in the onnxruntime wheel of {venvs:?}; run scripts/setup.sh \
             (installs onnxruntime into .venv) or set ORT_DYLIB_PATH to libonnxruntime.so.*"
        ),
    })
}

/// The process-wide ONNX Runtime environment (ONNX Runtime allows one per process).
pub fn environment() -> Result<&'static Environment> {
    static ENV: OnceLock<std::result::Result<Environment, String>> = OnceLock::new();
    ENV.get_or_init(|| {
        let lib = find_library().map_err(|e| e.to_string())?;
        let builder = ort::init_from(&lib).map_err(|e| format!("loading {}: {e}", lib.display()))?;
        builder.with_name("uw").build().map_err(|e| format!("creating the environment: {e}"))
    })
    .as_ref()
    .map_err(|reason| Error::BackendUnavailable { backend: BACKEND, reason: reason.clone() })
}

/// Whether ONNX Runtime can be loaded on this machine.
pub fn available() -> bool {
    environment().is_ok()
}

/// A network compiled into an ONNX Runtime session.
pub struct OrtNetwork {
    session: Session,
    input_channels: usize,
}

impl std::fmt::Debug for OrtNetwork {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OrtNetwork").field("input_channels", &self.input_channels).finish_non_exhaustive()
    }
}

fn backend_err(e: impl std::fmt::Display) -> Error {
    Error::Backend { backend: BACKEND, reason: e.to_string() }
}

impl OrtNetwork {
    /// Builds a session running `net` on `threads` intra-op threads (0: ONNX Runtime's default).
    pub fn new(net: &Network, threads: usize) -> Result<Self> {
        net.validate()?;
        let bytes = net.to_onnx().encode();
        let env = environment()?;
        let mut b = Session::builder(env).map_err(backend_err)?;
        b = b.with_optimization_level(GraphOptimizationLevel::Level3).map_err(backend_err)?;
        if threads > 0 {
            b = b.with_intra_threads(threads).map_err(backend_err)?;
        }
        let session = b.commit_from_memory(&bytes).map_err(backend_err)?;
        Ok(OrtNetwork { session, input_channels: net.input_channels })
    }

    /// Builds a session from ONNX bytes as they are (e.g. a PyTorch export), for an input of
    /// `input_channels` channels.
    pub fn from_onnx_bytes(bytes: &[u8], input_channels: usize, threads: usize) -> Result<Self> {
        let env = environment()?;
        let mut b = Session::builder(env).map_err(backend_err)?;
        if threads > 0 {
            b = b.with_intra_threads(threads).map_err(backend_err)?;
        }
        let session = b.commit_from_memory(bytes).map_err(backend_err)?;
        Ok(OrtNetwork { session, input_channels })
    }

    /// Runs the network on one `C x H x W` input.
    pub fn run(&mut self, x: &FeatureMap) -> Result<FeatureMap> {
        if x.channels != self.input_channels {
            return Err(Error::Mismatch(format!("network takes {} channels, input has {}", self.input_channels, x.channels)));
        }
        let input = TensorRef::from_array_view(([1usize, x.channels, x.height, x.width], x.data.as_slice())).map_err(backend_err)?;
        let outputs = self.session.run(ort::inputs![input]).map_err(backend_err)?;
        let (shape, data) = outputs[0].try_extract_tensor::<f32>().map_err(backend_err)?;
        let dims: &[i64] = shape;
        let [1, c, h, w] = *dims else {
            return Err(backend_err(format!("unexpected output shape {dims:?}")));
        };
        Ok(FeatureMap { channels: c as usize, height: h as usize, width: w as usize, data: data.to_vec() })
    }
}
