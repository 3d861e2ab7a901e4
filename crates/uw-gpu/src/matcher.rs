//! The learned matcher: a feature network plus how its features are compared ([`StereoNet`]),
//! prepared on a backend ([`LearnedMatcher`]). This is the stable entry point of the pipeline:
//! two grey `f32` images in, a [`CostVolume`] out (then [`CostVolume::wta`], or SGM).
//!
//! # What the pipeline gets
//! [`LearnedMatcher::cost_volume`] returns costs, **lower is better** (`cost = -similarity`:
//! `-cos` in `[-1, 1]` for MC-CNN-fast and ms-cnn-lin, minus the head's output for ms-cnn-fcn),
//! laid out `data[(y*w + x)*num_disp + k]` over the reference image's pixels, entry `k` being
//! disparity `dmin[y*w + x] + k` (a global range `[min, max]` gives `dmin = min` everywhere and
//! `num_disp = max - min + 1`). Entries whose partner pixel lies outside the other image, or
//! beyond the pixel's own range, are `+inf` ([`crate::cost::INVALID`]). To quantise to SGM
//! costs, map the finite entries (e.g. `round((cost - lo) / (hi - lo) * 255)`) and give the
//! `+inf` entries the penalty the SGM uses for impossible disparities.

use std::path::Path;

use crate::backend::{Backend, BackendOptions, FeatureExtractor};
use crate::cost::{
    CostVolume, CostVolumeSpec, Direction, DisparityRange, MatchOutput, MlpHead, Similarity,
};
use crate::error::{Result, invalid};
use crate::net::{Matcher, Network};
use crate::tensor::{GreyImage, Tensor};

/// A learned matcher: its feature network (applied to left and right alike) and the similarity.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoNet {
    /// The feature network.
    pub features: Network,
    /// Dot product (MC-CNN-fast, ms-cnn-lin) or the ms-cnn-fcn head.
    pub similarity: Similarity,
}

impl StereoNet {
    /// Random weights (seeded) at the matchers' sizes: 4 layers of 64 channels (per branch for
    /// the multi-scale nets); the ms-cnn-fcn head is 256 -> 64 -> 1 on 128-channel features.
    pub fn random(kind: Matcher, seed: u64) -> Self {
        let (features, similarity) = match kind {
            Matcher::McCnnFast => (Network::mc_cnn_fast(1, 64, 4, seed), Similarity::Dot),
            Matcher::MsCnnLin => (Network::ms_cnn(1, 64, 4, true, seed), Similarity::Dot),
            Matcher::MsCnnFcn => (
                Network::ms_cnn(1, 64, 4, false, seed),
                Similarity::Mlp(MlpHead::random(128, 64, 2, seed ^ 1)),
            ),
        };
        StereoNet { features, similarity }
    }

    /// From ONNX files: the feature network, and for ms-cnn-fcn the head (1x1 convs on
    /// `[left; right]`, see [`MlpHead::from_network`]); without a head the similarity is the
    /// dot product. The networks keep the files' bytes for the `ort` backend.
    pub fn from_onnx_files(features: &Path, head: Option<&Path>) -> Result<Self> {
        let features = Network::load_onnx(features)?;
        let similarity = match head {
            Some(p) => Similarity::Mlp(MlpHead::from_network(&Network::load_onnx(p)?)?),
            None => Similarity::Dot,
        };
        Self::checked(features, similarity)
    }

    /// [`from_onnx_files`](Self::from_onnx_files) from bytes already in memory.
    pub fn from_onnx_bytes(features: &[u8], head: Option<&[u8]>) -> Result<Self> {
        let features = Network::from_onnx_bytes(features)?;
        let similarity = match head {
            Some(b) => Similarity::Mlp(MlpHead::from_network(&Network::from_onnx_bytes(b)?)?),
            None => Similarity::Dot,
        };
        Self::checked(features, similarity)
    }

    fn checked(features: Network, similarity: Similarity) -> Result<Self> {
        if features.input_channels != 1 {
            return Err(invalid(
                &features.name,
                format!(
                    "a matcher takes grey images (1 input channel), this network takes {}",
                    features.input_channels
                ),
            ));
        }
        if let Similarity::Mlp(h) = &similarity {
            h.validate(features.output_channels()?)?;
        }
        Ok(StereoNet { features, similarity })
    }
}

/// A [`StereoNet`] prepared on a backend: features of grey images, cost volumes, WTA.
#[derive(Debug)]
pub struct LearnedMatcher {
    extractor: FeatureExtractor,
    similarity: Similarity,
}

impl LearnedMatcher {
    /// Prepares `net` on `backend` (`Auto` resolved on this machine).
    pub fn new(net: StereoNet, backend: Backend) -> Result<Self> {
        Self::with_options(net, backend, &BackendOptions::default())
    }

    /// [`new`](Self::new) with options (ONNX Runtime threads, a shared GPU).
    pub fn with_options(net: StereoNet, backend: Backend, opts: &BackendOptions) -> Result<Self> {
        let StereoNet { features, similarity } = net;
        Ok(LearnedMatcher {
            extractor: FeatureExtractor::with_options(features, backend, opts)?,
            similarity,
        })
    }

    /// The backend in use (never `Auto`).
    pub fn backend(&self) -> Backend {
        self.extractor.backend()
    }

    /// The feature extractor (network, backend).
    pub fn extractor(&self) -> &FeatureExtractor {
        &self.extractor
    }

    /// The features (`[1, C, H, W]`) of the left and the right image.
    pub fn features(&mut self, left: &GreyImage, right: &GreyImage) -> Result<(Tensor, Tensor)> {
        check_images(left, right)?;
        Ok((
            self.extractor.extract(&Tensor::from_image(left))?,
            self.extractor.extract(&Tensor::from_image(right))?,
        ))
    }

    /// The cost volume of features from [`features`](Self::features) over `range` (of the
    /// reference image's pixels) in `direction`; the module docs give the convention.
    pub fn cost_volume_of_features(
        &self,
        left: &Tensor,
        right: &Tensor,
        range: &DisparityRange,
        direction: Direction,
    ) -> Result<CostVolume> {
        self.extractor.cost_volume(left, right, &self.spec(range, direction))
    }

    /// Features of both images and their cost volume over `range` in `direction` (on wgpu the
    /// features stay on the device).
    pub fn cost_volume(
        &mut self,
        left: &GreyImage,
        right: &GreyImage,
        range: &DisparityRange,
        direction: Direction,
    ) -> Result<CostVolume> {
        Ok(self.match_images(left, right, range, direction, true)?.volume.expect("volume kept"))
    }

    /// [`cost_volume`](Self::cost_volume) decided by winner-take-all (fused on the device on
    /// wgpu); the volume is returned too when `keep_volume`.
    pub fn match_images(
        &mut self,
        left: &GreyImage,
        right: &GreyImage,
        range: &DisparityRange,
        direction: Direction,
        keep_volume: bool,
    ) -> Result<MatchOutput> {
        check_images(left, right)?;
        let spec = self.spec(range, direction);
        self.extractor.match_images(
            &Tensor::from_image(left),
            &Tensor::from_image(right),
            &spec,
            keep_volume,
        )
    }

    fn spec(&self, range: &DisparityRange, direction: Direction) -> CostVolumeSpec {
        CostVolumeSpec { similarity: self.similarity.clone(), range: range.clone(), direction }
    }
}

fn check_images(left: &GreyImage, right: &GreyImage) -> Result<()> {
    if left.dimensions() != right.dimensions() || left.width() == 0 || left.height() == 0 {
        return Err(invalid(
            "right",
            format!(
                "left {:?} and right {:?} images must have the same, non-empty size",
                left.dimensions(),
                right.dimensions()
            ),
        ));
    }
    Ok(())
}
