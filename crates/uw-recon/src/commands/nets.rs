//! What `reconstruct`, `process` and `serve` share about the segment and texture stages:
//! `--mask`, `--texture`, `--unet-model`, `--restore-model`, and the pipeline they configure.
//!
//! * `--mask unet|truth|none|PATH`: `unet` runs the U-Net on both rectified views
//!   ([`uw_pipeline::UnetSegmenter`]); `truth` uses the masks given with the input (a scene
//!   folder's `mask.png` / `mask_right.png`, `--mask-left` / `--mask-right`, or the recording's
//!   mask frames); `none` matches the whole image; a PNG path (`reconstruct` only) is the raw
//!   left view's mask: the left view's work is cropped to it, the right view gets none (each
//!   pixel's disparity window then comes from the depth range alone). Default: `truth` when
//!   `--mask-left` is given (masks named on the command line are meant to be used), else `unet`
//!   when this build ships the U-Net weights (`models/unet/model.onnx`), else `truth` when masks
//!   came with the input, else `none`.
//! * `--texture raw|recovered`: `recovered` runs the restoration CNN
//!   ([`uw_pipeline::CnnRestorer`]) on the rectified left view (inside the mask's box when there
//!   is a mask) and its output is the mesh texture (OBJ, GLB) and the colours of the PLY cloud
//!   and mesh; `raw` keeps the rectified left image. Default: `recovered` when this build ships
//!   the restoration weights (`models/restore/model.onnx`), else `raw`.
//!
//! Both networks run on `auto` (GPU if a hardware one, else ONNX Runtime, else the CPU
//! reference) unless `--net-backend` says otherwise.

use anyhow::{Result, anyhow, bail};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use uw_pipeline::image_net::ImageModel;
use uw_pipeline::segment::UNET_SHIPPED;
use uw_pipeline::texture::RESTORE_SHIPPED;
use uw_pipeline::{CnnRestorer, Pipeline, TextureRestorer, UnetSegmenter};

/// Where the masks come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum MaskArg {
    /// The U-Net.
    Unet,
    /// The masks given with the input.
    Truth,
    /// No masks.
    None,
    /// A raw left mask PNG.
    Path(PathBuf),
}

impl MaskArg {
    /// The name in reports: `unet`, `truth`, `none`, or the path.
    pub fn name(&self) -> String {
        match self {
            MaskArg::Unet => "unet".into(),
            MaskArg::Truth => "truth".into(),
            MaskArg::None => "none".into(),
            MaskArg::Path(p) => p.display().to_string(),
        }
    }
}

/// Parses `--mask` for clap.
pub fn parse_mask(s: &str) -> Result<MaskArg, String> {
    Ok(match s {
        "unet" => MaskArg::Unet,
        "truth" => MaskArg::Truth,
        "none" => MaskArg::None,
        p if p.to_ascii_lowercase().ends_with(".png") => MaskArg::Path(PathBuf::from(p)),
        _ => {
            return Err(format!(
                "`{s}`: use unet, truth, none or a mask PNG path (non-zero = target)"
            ));
        }
    })
}

/// The recovered or the raw texture.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TextureArg {
    /// The rectified left image as captured.
    Raw,
    /// The restoration CNN's output.
    Recovered,
}

impl TextureArg {
    /// `raw` or `recovered`.
    pub fn name(self) -> &'static str {
        match self {
            TextureArg::Raw => "raw",
            TextureArg::Recovered => "recovered",
        }
    }
}

/// The segment / texture options of a subcommand.
#[derive(Debug, Clone, clap::Args)]
pub struct StageArgs {
    /// Target masks: unet (the U-Net on both rectified views), truth (the masks given with the
    /// input), none, or a PNG (reconstruct: the raw left view's mask; the right view gets none).
    /// Default: truth when --mask-left is given, else unet when the U-Net weights are shipped,
    /// else truth when masks came with the input (a scene folder, mask frames), else none.
    #[arg(long, value_parser = parse_mask)]
    pub mask: Option<MaskArg>,
    /// The texture of the mesh and the colours of the cloud: recovered (the restoration CNN's
    /// output) or raw (the rectified left image). Default: recovered when the restoration
    /// weights are shipped, else raw.
    #[arg(long, value_enum)]
    pub texture: Option<TextureArg>,
    /// The U-Net's ONNX file (instead of the shipped models/unet/model.onnx).
    #[arg(long)]
    pub unet_model: Option<PathBuf>,
    /// The restoration network's ONNX file (instead of the shipped models/restore/model.onnx).
    #[arg(long)]
    pub restore_model: Option<PathBuf>,
    /// Where the U-Net and the restoration network run: auto, wgpu, ort or cpu.
    #[arg(long, default_value = "auto")]
    pub net_backend: String,
    /// What the matcher sees: raw (the rectified views as captured) or erased (both views
    /// through the restoration network first: the paper's matching on erased images; the
    /// shipped network removes the pattern as well as the bubbles).
    #[arg(long, value_enum, default_value = "raw")]
    pub match_on: MatchOn,
}

/// The images the match stage sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MatchOn {
    /// The rectified views as captured.
    Raw,
    /// The rectified views through the restoration network.
    Erased,
}

impl StageArgs {
    /// `--mask` or its default (`have_masks`: masks came with the input).
    pub fn mask(&self, have_masks: bool) -> MaskArg {
        match &self.mask {
            Some(m) => m.clone(),
            None if UNET_SHIPPED || self.unet_model.is_some() => MaskArg::Unet,
            None if have_masks => MaskArg::Truth,
            None => MaskArg::None,
        }
    }

    /// `--texture` or its default.
    pub fn texture(&self) -> TextureArg {
        self.texture.unwrap_or(if RESTORE_SHIPPED || self.restore_model.is_some() {
            TextureArg::Recovered
        } else {
            TextureArg::Raw
        })
    }

    /// `pipeline` with the U-Net (for `mask == Unet`) and the restorer (for `recovered`), and
    /// `input_masks` off for `none`. Errors (missing weights, bad model, backend) name the flag.
    pub fn configure(&self, mut pipeline: Pipeline, mask: &MaskArg) -> Result<Pipeline> {
        let backend = uw_pipeline::estimate::cnn::parse_backend(&self.net_backend)
            .map_err(|e| anyhow!("--net-backend: {e}"))?;
        if self.unet_model.is_some() && *mask != MaskArg::Unet {
            bail!("--unet-model is for --mask unet; drop it or ask for the U-Net's masks");
        }
        if self.restore_model.is_some()
            && self.texture() == TextureArg::Raw
            && self.match_on == MatchOn::Raw
        {
            bail!(
                "--restore-model is for --texture recovered or --match-on erased; drop it or ask for one of them"
            );
        }
        match mask {
            MaskArg::Unet => {
                let seg = unet(self.unet_model.as_deref(), backend)
                    .map_err(|e| anyhow!("--mask unet: {e}"))?;
                pipeline = pipeline.with_segmenter(Arc::new(seg));
            }
            MaskArg::None => pipeline.options.input_masks = false,
            MaskArg::Truth | MaskArg::Path(_) => {}
        }
        // One restorer serves both stages when both ask for it (one network loaded, one session).
        let mut loaded: Option<Arc<dyn TextureRestorer>> = None;
        let mut shared = |flag: &str| -> Result<Arc<dyn TextureRestorer>> {
            if let Some(r) = &loaded {
                return Ok(r.clone());
            }
            let r: Arc<dyn TextureRestorer> = Arc::new(
                restorer(self.restore_model.as_deref(), backend)
                    .map_err(|e| anyhow!("{flag}: {e}"))?,
            );
            loaded = Some(r.clone());
            Ok(r)
        };
        if self.texture() == TextureArg::Recovered {
            pipeline = pipeline.with_restorer(shared("--texture recovered")?);
        }
        if self.match_on == MatchOn::Erased {
            pipeline = pipeline.with_eraser(shared("--match-on erased")?);
        }
        Ok(pipeline)
    }
}

/// The U-Net from a file or the shipped weights.
pub fn unet(
    model: Option<&Path>,
    backend: uw_gpu::Backend,
) -> uw_core::error::Result<UnetSegmenter> {
    UnetSegmenter::new(&ImageModel::from_path(model), backend)
}

/// The restorer from a file or the shipped weights.
pub fn restorer(
    model: Option<&Path>,
    backend: uw_gpu::Backend,
) -> uw_core::error::Result<CnnRestorer> {
    CnnRestorer::new(&ImageModel::from_path(model), backend)
}
