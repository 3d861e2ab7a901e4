//! Where a learned matcher's weights come from (the shipped models embedded at build time,
//! ONNX files, seeded random weights), the names a user gives them, and how far a feature
//! network reaches into its input ([`receptive_radius`], which sizes the crops).

use std::path::{Path, PathBuf};

use crate::error::Result;
use uw_core::error::Error as CoreError;
use uw_gpu::{Backend, Layer, Matcher, MlpHead, Network, Similarity, StereoNet};

use super::NAMES;

/// Parses a backend name (`auto`, `wgpu`, `ort`, `cpu`); the error names the choices.
pub fn parse_backend(s: &str) -> Result<Backend> {
    s.to_ascii_lowercase().parse::<Backend>().map_err(|_| {
        crate::Error::invalid(
            "backend",
            format!("unknown backend `{s}`; use auto, wgpu, ort or cpu"),
        )
    })
}

/// Parses a learned matcher's name.
pub fn parse_kind(s: &str) -> Result<Matcher> {
    s.to_ascii_lowercase().parse::<Matcher>().map_err(|_| {
        crate::Error::invalid(
            "matcher",
            format!("unknown learned matcher `{s}`; use {}", NAMES.join(", ")),
        )
    })
}

/// Where the weights come from.
#[derive(Clone, Debug, PartialEq)]
pub enum ModelSource {
    /// The weights embedded in the binary ([`SHIPPED`]), by name; `None`: the matcher's default
    /// ([`default_model`]).
    Shipped(Option<String>),
    /// ONNX files: the feature network, and for ms-cnn-fcn its head (1x1 convs on
    /// `cat([left, right], channel)`).
    Files {
        /// The feature network.
        features: PathBuf,
        /// The similarity head (ms-cnn-fcn only).
        head: Option<PathBuf>,
    },
    /// Random weights at the matcher's sizes (seeded, [`StereoNet::random`]): tests and timing
    /// without trained files. Random MC-CNN-fast convolutions are a usable descriptor.
    Random(u64),
}

/// The shipped models, `models/<name>/` at build time: `(name, matcher)`.
pub const SHIPPED: [(&str, Matcher); 5] = [
    ("mc-cnn-fast", Matcher::McCnnFast),
    ("ms-cnn-lin", Matcher::MsCnnLin),
    ("ms-cnn-lin-trans", Matcher::MsCnnLin),
    ("ms-cnn-fcn", Matcher::MsCnnFcn),
    ("ms-cnn-fcn-trans", Matcher::MsCnnFcn),
];

/// The shipped model a matcher uses by default: `mc-cnn-fast`, and the bubble-transferred
/// `ms-cnn-lin-trans` and `ms-cnn-fcn-trans`.
pub fn default_model(kind: Matcher) -> &'static str {
    match kind {
        Matcher::McCnnFast => "mc-cnn-fast",
        Matcher::MsCnnLin => "ms-cnn-lin-trans",
        Matcher::MsCnnFcn => "ms-cnn-fcn-trans",
    }
}

type Embedded = Option<(&'static [u8], Option<&'static [u8]>)>;

/// The embedded bytes (features, head) of shipped model `name`; `None` if it was not in
/// `models/` when this crate was built (see `build.rs`).
fn embedded(name: &str) -> Embedded {
    match name {
        #[cfg(uw_model_mc_cnn_fast)]
        "mc-cnn-fast" => {
            Some((include_bytes!("../../../../../models/mc-cnn-fast/features.onnx") as &[u8], None))
        }
        #[cfg(uw_model_ms_cnn_lin)]
        "ms-cnn-lin" => {
            Some((include_bytes!("../../../../../models/ms-cnn-lin/features.onnx") as &[u8], None))
        }
        #[cfg(uw_model_ms_cnn_lin_trans)]
        "ms-cnn-lin-trans" => Some((
            include_bytes!("../../../../../models/ms-cnn-lin-trans/features.onnx") as &[u8],
            None,
        )),
        #[cfg(uw_model_ms_cnn_fcn)]
        "ms-cnn-fcn" => Some((
            include_bytes!("../../../../../models/ms-cnn-fcn/features.onnx") as &[u8],
            Some(include_bytes!("../../../../../models/ms-cnn-fcn/head.onnx") as &[u8]),
        )),
        #[cfg(uw_model_ms_cnn_fcn_trans)]
        "ms-cnn-fcn-trans" => Some((
            include_bytes!("../../../../../models/ms-cnn-fcn-trans/features.onnx") as &[u8],
            Some(include_bytes!("../../../../../models/ms-cnn-fcn-trans/head.onnx") as &[u8]),
        )),
        _ => None,
    }
}

/// The model a user named: nothing (the shipped default), a shipped model's name (when no
/// head file is given), or ONNX file paths.
pub fn model_source(model: Option<&str>, head: Option<&str>) -> ModelSource {
    match (model, head) {
        (None, _) => ModelSource::Shipped(None),
        (Some(m), None) if SHIPPED.iter().any(|(n, _)| *n == m) => {
            ModelSource::Shipped(Some(m.to_string()))
        }
        (Some(m), h) => {
            ModelSource::Files { features: PathBuf::from(m), head: h.map(PathBuf::from) }
        }
    }
}

/// The feature network alone of `kind` from `source` (a head file, if any, is not read), with
/// its label: for computing features without matching.
pub fn feature_network(kind: Matcher, source: &ModelSource) -> Result<(Network, String)> {
    match source {
        ModelSource::Files { features, .. } if kind == Matcher::MsCnnFcn => {
            let b = std::fs::read(features).map_err(|e| {
                CoreError::invalid(
                    "model",
                    format!(
                        "{}: cannot read the ONNX file ({e}); give an existing file",
                        features.display()
                    ),
                )
            })?;
            let net = Network::from_onnx_bytes(b)
                .map_err(|e| CoreError::invalid("model", format!("{}: not a usable feature network ({e}); export it with python/uwcore/nets.py", features.display())))?;
            Ok((net, features.display().to_string()))
        }
        _ => load_net(kind, source).map(|(n, l)| (n.features, l)),
    }
}

/// The similarity a user named for comparing features: `None`, a dot-product matcher or one of
/// its shipped models: the dot product; `ms-cnn-fcn` (its default weights) or a shipped fcn
/// model's name: that model's head; anything else: a head ONNX file.
pub fn similarity_named(head: Option<&str>) -> Result<Similarity> {
    let Some(h) = head else {
        return Ok(Similarity::Dot);
    };
    let shipped = match parse_kind(h) {
        Ok(kind) => Some(default_model(kind)),
        Err(_) => SHIPPED.iter().find(|(n, _)| *n == h).map(|(n, _)| *n),
    };
    match shipped {
        Some(name) => {
            let kind =
                SHIPPED.iter().find(|(n, _)| *n == name).map(|(_, k)| *k).expect("a shipped name");
            Ok(load_net(kind, &ModelSource::Shipped(Some(name.to_string())))?.0.similarity)
        }
        None => {
            let p = Path::new(h);
            let b = std::fs::read(p).map_err(|e| {
                CoreError::invalid("head", format!("{h}: cannot read the ONNX file ({e}); give a head file, a matcher name ({}) or none", NAMES.join(", ")))
            })?;
            let net = Network::from_onnx_bytes(b).map_err(|e| {
                CoreError::invalid("head", format!("{h}: not a usable ONNX network ({e})"))
            })?;
            let head = MlpHead::from_network(&net).map_err(|e| {
                CoreError::invalid(
                    "head",
                    format!("{h}: not a matching head ({e}); export it with nets.make_fcn_head"),
                )
            })?;
            Ok(Similarity::Mlp(head))
        }
    }
}

/// Loads the network of `source` for `kind`; returns it with its label.
pub fn load_net(kind: Matcher, source: &ModelSource) -> Result<(StereoNet, String)> {
    let fcn = kind == Matcher::MsCnnFcn;
    let (net, label) = match source {
        ModelSource::Random(seed) => (StereoNet::random(kind, *seed), format!("random:{seed}")),
        ModelSource::Shipped(name) => {
            let name = name.as_deref().unwrap_or(default_model(kind));
            let Some(&(_, k)) = SHIPPED.iter().find(|(n, _)| *n == name) else {
                let names: Vec<&str> = SHIPPED.iter().map(|(n, _)| *n).collect();
                return Err(CoreError::invalid(
                    "model",
                    format!(
                        "no shipped model `{name}`; use one of {}, or give ONNX files",
                        names.join(", ")
                    ),
                )
                .into());
            };
            if k != kind {
                return Err(CoreError::invalid(
                    "model",
                    format!(
                        "the shipped model `{name}` is a {} net, not {}; pick a {} model",
                        k.name(),
                        kind.name(),
                        kind.name()
                    ),
                )
                .into());
            }
            let Some((f, h)) = embedded(name) else {
                let files = if fcn { "features.onnx and head.onnx" } else { "features.onnx" };
                return Err(CoreError::invalid(
                    "model",
                    format!(
                        "the shipped weights models/{name}/ ({files}) were not in the source tree when this program was built; \
                         put them there and rebuild (`touch crates/uw-pipeline/build.rs` if the folder is new), or give the ONNX files \
                         (--model PATH.onnx{})",
                        if fcn { " --head PATH.onnx" } else { "" }
                    ),
                ).into());
            };
            let net = StereoNet::from_onnx_bytes(f, h).map_err(|e| {
                CoreError::invalid(
                    "model",
                    format!("shipped model `{name}`: {e}; rebuild with valid files"),
                )
            })?;
            (net, format!("shipped:{name}"))
        }
        ModelSource::Files { features, head } => {
            match (fcn, head) {
                (false, Some(h)) => {
                    return Err(CoreError::invalid(
                        "head",
                        format!(
                            "{}: {} compares features by dot product and takes no head; drop the head (only ms-cnn-fcn has one)",
                            h.display(),
                            kind.name()
                        ),
                    ).into());
                }
                (true, None) => {
                    return Err(CoreError::invalid(
                        "head",
                        format!(
                            "ms-cnn-fcn needs its similarity head with the features {}: give the head ONNX (--head PATH.onnx, 1x1 convs on [left; right])",
                            features.display()
                        ),
                    ).into());
                }
                _ => {}
            }
            let read = |what: &str, p: &PathBuf| {
                std::fs::read(p).map_err(|e| {
                    CoreError::invalid(
                        what,
                        format!(
                            "{}: cannot read the ONNX file ({e}); give an existing file",
                            p.display()
                        ),
                    )
                })
            };
            let fb = read("model", features)?;
            // Parsed on its own first so that an error names the file that is wrong.
            Network::from_onnx_bytes(fb.clone())
                .map_err(|e| CoreError::invalid("model", format!("{}: not a usable feature network ({e}); export it with python/uwcore/nets.py", features.display())))?;
            let hb = match head {
                Some(h) => {
                    let b = read("head", h)?;
                    let hnet = Network::from_onnx_bytes(b.clone()).map_err(|e| {
                        CoreError::invalid(
                            "head",
                            format!("{}: not a usable ONNX network ({e})", h.display()),
                        )
                    })?;
                    MlpHead::from_network(&hnet).map_err(|e| {
                        CoreError::invalid(
                            "head",
                            format!(
                                "{}: not a matching head ({e}); export it with nets.make_fcn_head",
                                h.display()
                            ),
                        )
                    })?;
                    Some(b)
                }
                None => None,
            };
            let mut net = StereoNet::from_onnx_bytes(&fb, hb.as_deref()).map_err(|e| {
                let files = match head {
                    Some(h) => format!("{} with head {}", features.display(), h.display()),
                    None => features.display().to_string(),
                };
                CoreError::invalid("model", format!("{files}: {e}"))
            })?;
            if let Some(stem) = features.file_stem() {
                net.features.name = stem.to_string_lossy().into_owned();
            }
            let label = match head {
                Some(h) => format!("{} + {}", features.display(), h.display()),
                None => features.display().to_string(),
            };
            (net, label)
        }
    };
    if net.features.input_channels != 1 {
        return Err(CoreError::invalid(
            "model",
            format!(
                "{label}: takes {} input channels; a matcher takes grey images (1)",
                net.features.input_channels
            ),
        )
        .into());
    }
    Ok((net, label))
}

/// A bound on how far (px, any direction) a feature reaches into its input: the sum along the
/// deepest path of each conv's and pool's reach (`max(pad_begin, dilation*(k-1) - pad_begin)`)
/// plus each pad's width, plus one. `None` where the network has strides, crops or upsampling
/// (then the estimator runs it on the whole images).
pub fn receptive_radius(net: &Network) -> Option<usize> {
    let mut r = vec![0usize; net.num_values()];
    for (i, n) in net.nodes.iter().enumerate() {
        let inp = n
            .inputs
            .iter()
            .map(|&v| r.get(v).copied())
            .collect::<Option<Vec<_>>>()?
            .into_iter()
            .max()?;
        let reach = |k: usize, dil: usize, pb: usize| {
            pb.max((dil * (k.saturating_sub(1))).saturating_sub(pb))
        };
        let add = match &n.layer {
            Layer::Conv(c) => {
                if c.stride != [1, 1] {
                    return None;
                }
                let [_, _, kh, kw] = c.weight.shape();
                reach(kh, c.dilation[0], c.pads[0]).max(reach(kw, c.dilation[1], c.pads[1]))
            }
            Layer::MaxPool(p) => {
                if p.stride != [1, 1] {
                    return None;
                }
                reach(p.kernel[0], 1, p.pads[0]).max(reach(p.kernel[1], 1, p.pads[1]))
            }
            Layer::AvgPool(p) => {
                if p.stride != [1, 1] {
                    return None;
                }
                p.kernel[0].saturating_sub(1).max(p.kernel[1].saturating_sub(1))
            }
            Layer::Pad { pads, .. } => pads.iter().copied().max().unwrap_or(0),
            Layer::Relu
            | Layer::Concat
            | Layer::L2Normalize
            | Layer::Softmax
            | Layer::Sigmoid
            | Layer::Add
            | Layer::Mul => 0,
            Layer::Crop { .. } | Layer::Upsample { .. } => return None,
        };
        r[i + 1] = inp + add;
    }
    r.get(net.output).map(|v| v + 1)
}
