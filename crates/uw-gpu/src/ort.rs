//! ONNX Runtime: finding `libonnxruntime` at run time (always compiled, no dependency), and the
//! `ort` backend (cargo feature `ort`): sessions on the CPU execution provider through the `ort`
//! crate with `load-dynamic`.
//!
//! # Where the library comes from
//! [`ort_library`] looks, in this order, and reports which place it used ([`OrtSource`]):
//! 1. `ORT_DYLIB_PATH`, the file it names (an error if that is not a file);
//! 2. the active virtualenv, `$VIRTUAL_ENV/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so*`
//!    (the PyPI wheel `onnxruntime`, 1.32.0 in `python/requirements.txt`);
//! 3. `libonnxruntime.so*` beside the running executable;
//! 4. the same wheel in a `.venv` directory found at run time in or above the executable's
//!    directory, or in or above the current directory (a checkout's `.venv`, as
//!    `scripts/setup.sh` makes it).
//!
//! Nothing is baked in at build time: the same binary finds the library on any machine.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// How [`ort_library`] found the library.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OrtSource {
    /// The `ORT_DYLIB_PATH` environment variable.
    EnvVar,
    /// The `onnxruntime` wheel of the active virtualenv (`VIRTUAL_ENV`).
    VirtualEnv,
    /// A `libonnxruntime.so*` in the directory of the running executable.
    BesideExecutable,
    /// The `onnxruntime` wheel of a `.venv` in or above the executable's or the current directory.
    DotVenv,
}

impl OrtSource {
    /// Short description for reports (`uw-recon info`).
    pub fn describe(self) -> &'static str {
        match self {
            OrtSource::EnvVar => "ORT_DYLIB_PATH",
            OrtSource::VirtualEnv => "the active virtualenv (VIRTUAL_ENV)",
            OrtSource::BesideExecutable => "beside the executable",
            OrtSource::DotVenv => "a .venv above the executable or the current directory",
        }
    }
}

/// The inputs of the search, so that it can be run on any layout (tests) without touching the
/// process environment. [`OrtSearch::from_env`] reads them from this process.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct OrtSearch {
    /// Value of `ORT_DYLIB_PATH`.
    pub ort_dylib_path: Option<PathBuf>,
    /// Value of `VIRTUAL_ENV`.
    pub virtual_env: Option<PathBuf>,
    /// The running executable.
    pub exe: Option<PathBuf>,
    /// The current directory.
    pub cwd: Option<PathBuf>,
}

impl OrtSearch {
    /// The search of this process: its environment variables, executable and directory.
    pub fn from_env() -> Self {
        let var = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty()).map(PathBuf::from);
        OrtSearch {
            ort_dylib_path: var("ORT_DYLIB_PATH"),
            virtual_env: var("VIRTUAL_ENV"),
            exe: std::env::current_exe().ok(),
            cwd: std::env::current_dir().ok(),
        }
    }
}

/// Whether `name` is the ONNX Runtime library (`libonnxruntime.so`, `libonnxruntime.so.1.32.0`;
/// `libonnxruntime.dylib` on macOS, `onnxruntime.dll` on Windows), not a provider library.
fn is_ort_library(name: &str) -> bool {
    name.starts_with("libonnxruntime.so")
        || (name.starts_with("libonnxruntime") && name.ends_with(".dylib"))
        || name == "onnxruntime.dll"
}

/// The library in `dir`, preferring the most specific (versioned) name.
fn library_in(dir: &Path) -> Option<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.is_file() && p.file_name().and_then(|n| n.to_str()).is_some_and(is_ort_library)
        })
        .collect();
    found.sort();
    found.pop()
}

/// The library of the `onnxruntime` wheel installed in the virtualenv `venv`.
fn library_in_venv(venv: &Path) -> Option<PathBuf> {
    let mut pythons: Vec<PathBuf> = std::fs::read_dir(venv.join("lib"))
        .ok()?
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("python3"))
        })
        .collect();
    pythons.sort();
    pythons.iter().rev().find_map(|py| library_in(&py.join("site-packages/onnxruntime/capi")))
}

/// Runs the search of the module docs on `s`; the error lists every place looked at.
pub fn find_ort_library(s: &OrtSearch) -> Result<(PathBuf, OrtSource)> {
    if let Some(p) = &s.ort_dylib_path {
        return if p.is_file() {
            Ok((p.clone(), OrtSource::EnvVar))
        } else {
            Err(Error::BackendUnavailable {
                backend: "ort",
                reason: format!(
                    "ORT_DYLIB_PATH={} is not a file; point it at libonnxruntime.so.* or unset it",
                    p.display()
                ),
            })
        };
    }
    let mut searched = vec!["ORT_DYLIB_PATH (unset)".to_string()];
    match &s.virtual_env {
        Some(venv) => {
            if let Some(p) = library_in_venv(venv) {
                return Ok((p, OrtSource::VirtualEnv));
            }
            searched.push(format!(
                "VIRTUAL_ENV={} (no onnxruntime wheel in lib/python3*/site-packages)",
                venv.display()
            ));
        }
        None => searched.push("VIRTUAL_ENV (unset)".to_string()),
    }
    let exe_dir = s.exe.as_deref().and_then(Path::parent);
    if let Some(dir) = exe_dir {
        if let Some(p) = library_in(dir) {
            return Ok((p, OrtSource::BesideExecutable));
        }
        searched.push(format!("beside the executable in {}", dir.display()));
    }
    let mut venvs: Vec<PathBuf> = Vec::new();
    for start in [exe_dir, s.cwd.as_deref()].into_iter().flatten() {
        for dir in start.ancestors() {
            let v = dir.join(".venv");
            if !venvs.contains(&v) {
                venvs.push(v);
            }
        }
    }
    for v in &venvs {
        if let Some(p) = library_in_venv(v) {
            return Ok((p, OrtSource::DotVenv));
        }
    }
    if let (Some(first), Some(last)) = (venvs.first(), venvs.last()) {
        searched.push(format!(
            "{} .venv directories from {} up to {}",
            venvs.len(),
            first.display(),
            last.display()
        ));
    }
    Err(Error::OrtNotFound { searched: searched.join("; ") })
}

/// Where this process finds `libonnxruntime` and how ([`OrtSource`]); the error names every
/// place searched and the fix (`pip install onnxruntime==1.32.0`, or `ORT_DYLIB_PATH`).
pub fn ort_library() -> Result<(PathBuf, OrtSource)> {
    find_ort_library(&OrtSearch::from_env())
}

#[cfg(feature = "ort")]
pub use session::{OrtSession, available, environment};

#[cfg(feature = "ort")]
mod session {
    use std::path::PathBuf;
    use std::sync::OnceLock;

    use ort::environment::Environment;
    use ort::session::Session;
    use ort::session::builder::GraphOptimizationLevel;
    use ort::value::TensorRef;

    use super::{OrtSource, ort_library};
    use crate::error::{Error, Result, invalid};
    use crate::tensor::Tensor;

    const BACKEND: &str = "ort";

    fn backend_err(e: impl std::fmt::Display) -> Error {
        Error::Backend { backend: BACKEND, reason: e.to_string() }
    }

    /// The process-wide ONNX Runtime environment (ONNX Runtime allows one per process), with
    /// the library it was loaded from.
    pub fn environment() -> Result<&'static (Environment, PathBuf, OrtSource)> {
        static ENV: OnceLock<std::result::Result<(Environment, PathBuf, OrtSource), String>> =
            OnceLock::new();
        ENV.get_or_init(|| {
            let (lib, source) = ort_library().map_err(|e| e.to_string())?;
            let builder = ort::init_from(&lib).map_err(|e| {
                format!("loading {} (found via {}): {e}", lib.display(), source.describe())
            })?;
            // One intra-op pool for every session, as large as the one CPU pool
            // (`uw_core::par`, `RAYON_NUM_THREADS`) and not spinning when idle: several
            // networks and several server workers then share these threads instead of each
            // session starting one thread per core that busy-waits beside rayon's.
            let pool = ort::environment::GlobalThreadPoolOptions::default()
                .with_intra_threads(uw_core::par::threads())
                .and_then(|p| p.with_inter_threads(1))
                .and_then(|p| p.with_spin_control(false))
                .map_err(|e| format!("configuring the thread pool: {e}"))?;
            let env = builder
                .with_name("uw")
                .with_global_thread_pool(pool)
                .build()
                .map_err(|e| format!("creating the environment: {e}"))?;
            Ok((env, lib, source))
        })
        .as_ref()
        .map_err(|reason| Error::BackendUnavailable { backend: BACKEND, reason: reason.clone() })
    }

    /// Whether ONNX Runtime can be loaded in this process.
    pub fn available() -> bool {
        environment().is_ok()
    }

    /// An ONNX model in an ONNX Runtime session (CPU execution provider): one 4-D `f32` input,
    /// one 4-D `f32` output, batch 1.
    pub struct OrtSession {
        session: Session,
        input_channels: usize,
    }

    impl std::fmt::Debug for OrtSession {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.debug_struct("OrtSession")
                .field("input_channels", &self.input_channels)
                .finish_non_exhaustive()
        }
    }

    impl OrtSession {
        /// A session on the ONNX bytes exactly as given, for an input of `input_channels`
        /// channels. `threads` 0: on the process-wide pool ([`environment`]: as many threads
        /// as the one CPU pool, shared by every session); else on its own pool of `threads`
        /// intra-op threads (benchmarks).
        pub fn from_bytes(bytes: &[u8], input_channels: usize, threads: usize) -> Result<Self> {
            let (env, ..) = environment()?;
            let mut b = Session::builder(env).map_err(backend_err)?;
            b = b.with_optimization_level(GraphOptimizationLevel::Level3).map_err(backend_err)?;
            if threads > 0 {
                b = b.with_independent_thread_pool().map_err(backend_err)?;
                b = b.with_intra_threads(threads).map_err(backend_err)?;
            }
            let session = b.commit_from_memory(bytes).map_err(backend_err)?;
            Ok(OrtSession { session, input_channels })
        }

        /// Runs the model on one `[1, C, H, W]` input.
        pub fn run(&mut self, x: &Tensor) -> Result<Tensor> {
            x.check_feature_map("input")?;
            if x.channels() != self.input_channels {
                return Err(invalid(
                    "input",
                    format!(
                        "the model takes {} channels, the input has {}",
                        self.input_channels,
                        x.channels()
                    ),
                ));
            }
            let input = TensorRef::from_array_view((x.shape(), x.data())).map_err(backend_err)?;
            let outputs = self.session.run(ort::inputs![input]).map_err(backend_err)?;
            let (shape, data) = outputs[0].try_extract_tensor::<f32>().map_err(backend_err)?;
            let dims: &[i64] = shape;
            let &[1, c, h, w] = dims else {
                return Err(backend_err(format!(
                    "unexpected output shape {dims:?} (expected [1, C, H, W])"
                )));
            };
            Tensor::new([1, c as usize, h as usize, w as usize], data.to_vec())
        }
    }
}
