//! The match stage: [`DisparityEstimator`] and the classical estimators.
//!
//! An estimator turns a rectified pair into a disparity map with a confidence. The pipeline
//! hands it the grey and colour images, the disparity range that the depth range gives, and —
//! when the target masks are known — the rectified left mask and per-pixel disparity windows
//! ([`DisparityBounds`]); an estimator that cannot use the windows may take only their global
//! range ([`MatchPair::searched_range`]). A new matcher is one type implementing the trait
//! (see `ARCHITECTURE.md`); [`by_name`] maps the command-line names of the built-in ones.

pub mod cnn;

use crate::error::Result;
use image::{GrayImage, RgbImage};
use std::sync::Arc;
use uw_core::error::Error as CoreError;
use uw_core::rectify::StereoRectification;
use uw_core::rig::PhysicalRig;
use uw_core::stereo::semidense::{SemiDenseParams, semi_dense};
use uw_core::stereo::sgm::SgmParams;
use uw_core::stereo::sweep::{SweepParams, plane_sweep};
use uw_core::stereo::{DisparityBounds, DisparityResult, TextureCheck, sgm_bounded};

/// The rig behind a rectified pair, for matchers that trace the exact refracted rays
/// ([`Sweep`]): its physical section (at the images' size) and the rectification the pair was
/// made with.
#[derive(Debug, Clone, Copy)]
pub struct MatchGeometry<'a> {
    /// The cameras in their housings.
    pub physical: &'a PhysicalRig,
    /// The rectification of the pair.
    pub rectification: &'a StereoRectification,
}

/// A rectified pair as the match stage sees it.
#[derive(Debug, Clone, Copy)]
pub struct MatchPair<'a> {
    /// Rectified left image, grey.
    pub left: &'a GrayImage,
    /// Rectified right image, grey.
    pub right: &'a GrayImage,
    /// Rectified left image, colour.
    pub left_rgb: &'a RgbImage,
    /// Rectified right image, colour.
    pub right_rgb: &'a RgbImage,
    /// `(min_disparity, num_disparities)` of the depth range.
    pub range: (i32, u32),
    /// Rectified left target mask (non-zero = target): pixels outside get no disparity.
    pub mask: Option<&'a GrayImage>,
    /// Per-pixel disparity windows inside [`Self::range`] (from both target masks).
    pub bounds: Option<&'a DisparityBounds>,
    /// The rig, where the pair came raw from one with a physical section (`None`: an already
    /// rectified pair, or a rig calibrated from images without `calibrate --fit-port`).
    pub geometry: Option<MatchGeometry<'a>>,
}

impl MatchPair<'_> {
    /// The range actually worth searching: [`Self::range`] narrowed to the bounds' union inside
    /// the mask (the whole range without bounds).
    pub fn searched_range(&self) -> (i32, u32) {
        match self.bounds {
            Some(b) => b.global_range(self.mask).unwrap_or(self.range),
            None => self.range,
        }
    }
}

/// A stereo matcher: one job, `estimate(pair) -> disparity + confidence`.
///
/// Implementations must be deterministic for a given input and safe to share between threads
/// (a server runs several pairs at once through one pipeline).
pub trait DisparityEstimator: Send + Sync + std::fmt::Debug {
    /// The name in reports and on the command line (`sgm`, `semi-dense`, ...).
    fn name(&self) -> &str;
    /// Disparity (left-to-right, positive, `inf` where invalid) and confidence in `[0, 1]` of
    /// the rectified left image.
    fn estimate(&self, pair: &MatchPair<'_>) -> Result<DisparityResult>;
    /// What a report should say about the configuration beyond the name (the learned matchers:
    /// model, backend in use, aggregation); `null` for none.
    fn details(&self) -> serde_json::Value {
        serde_json::Value::Null
    }
}

/// Census + semi-global matching ([`uw_core::stereo::sgm`]) with the per-pixel windows, then
/// the texture check ([`uw_core::stereo::texture`]): pixels too flat to match are left empty.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sgm {
    /// SGM parameters; `min_disparity` and `num_disparities` are replaced by the pair's range.
    pub params: SgmParams,
    /// Minimum local contrast of a matched pixel ([`TextureCheck::off`] keeps every match).
    pub texture: TextureCheck,
}

impl DisparityEstimator for Sgm {
    fn name(&self) -> &str {
        if self.params.three_way {
            "sgm-3"
        } else if self.params.five_paths {
            "sgm-5"
        } else {
            "sgm"
        }
    }
    fn estimate(&self, pair: &MatchPair<'_>) -> Result<DisparityResult> {
        let params =
            SgmParams { min_disparity: pair.range.0, num_disparities: pair.range.1, ..self.params };
        let mut result = sgm_bounded(pair.left, pair.right, &params, pair.mask, pair.bounds)?;
        self.texture.apply(&mut result, pair.left)?;
        Ok(result)
    }
}

/// The ELAS-like semi-dense matcher ([`uw_core::stereo::semidense`]) over the searched range,
/// then the texture check.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SemiDense {
    /// Semi-dense parameters; the disparity range is replaced by the pair's searched range.
    pub params: SemiDenseParams,
    /// Minimum local contrast of a matched pixel ([`TextureCheck::off`] keeps every match).
    pub texture: TextureCheck,
}

impl DisparityEstimator for SemiDense {
    fn name(&self) -> &str {
        "semi-dense"
    }
    fn estimate(&self, pair: &MatchPair<'_>) -> Result<DisparityResult> {
        let (lo, n) = pair.searched_range();
        let params = SemiDenseParams { min_disparity: lo, num_disparities: n, ..self.params };
        let mut result = semi_dense(pair.left, pair.right, &params, pair.mask)?;
        self.texture.apply(&mut result, pair.left)?;
        Ok(result)
    }
}

/// The exact-refraction plane sweep ([`uw_core::stereo::sweep`]: NCC over depth hypotheses
/// along the refracted rays, both views, a consistency check) over the searched range, then the
/// texture check. It needs the pair's [`MatchGeometry`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sweep {
    /// Sweep parameters.
    pub params: SweepParams,
    /// Minimum local contrast of a matched pixel ([`TextureCheck::off`] keeps every match).
    pub texture: TextureCheck,
}

impl DisparityEstimator for Sweep {
    fn name(&self) -> &str {
        "sweep"
    }
    fn estimate(&self, pair: &MatchPair<'_>) -> Result<DisparityResult> {
        let g = pair.geometry.ok_or_else(|| {
            CoreError::invalid(
                "matcher",
                "sweep traces the refracted rays through the rig's ports, so it needs a raw pair \
                 and a rig with its `physical` section at the images' size (a built-in rig, or \
                 one calibrated with `calibrate --fit-port`); use sgm for this pair",
            )
        })?;
        let mut result = plane_sweep(
            pair.left,
            pair.right,
            g.physical,
            g.rectification,
            pair.searched_range(),
            pair.mask,
            &self.params,
        )?;
        self.texture.apply(&mut result, pair.left)?;
        Ok(result)
    }
}

/// Names of the built-in classical estimators that [`by_name`] knows, in the order reports list
/// them.
pub const BUILTIN: [&str; 5] = ["sgm", "sgm-5", "sgm-3", "semi-dense", "sweep"];

/// Names of the learned (CNN) estimators that [`by_name`] knows ([`cnn`]).
pub const LEARNED: [&str; 3] = cnn::NAMES;

/// Each learned matcher with its shipped default model and the decision it had before tuning
/// ([`cnn::Decision::new`]: P1/P2 7/100, no confidence model), as [`by_name`] takes them
/// (`<matcher>-raw`: the ablation of the tuned decision).
pub const LEARNED_RAW: [&str; 3] = ["mc-cnn-fast-raw", "ms-cnn-lin-raw", "ms-cnn-fcn-raw"];

/// Each learned matcher with each of its shipped models, as [`by_name`] takes them
/// (`matcher@model`: the suite's ablation of the bubble transfer).
pub const LEARNED_WITH_MODEL: [&str; 5] = [
    "mc-cnn-fast@mc-cnn-fast",
    "ms-cnn-lin@ms-cnn-lin",
    "ms-cnn-lin@ms-cnn-lin-trans",
    "ms-cnn-fcn@ms-cnn-fcn",
    "ms-cnn-fcn@ms-cnn-fcn-trans",
];

/// Checks that `name` is a matcher [`by_name`] knows (a classical name, a learned one, or
/// `learned@shipped-model`) without loading any weights; the error lists the names.
pub fn check_name(name: &str) -> Result<()> {
    let base = name.split_once('@').map_or(name, |(b, _)| b);
    if cnn::parse_kind(base).is_ok() {
        return Ok(());
    }
    let classical = matches!(
        name.to_ascii_lowercase().as_str(),
        "sgm"
            | "sgm-5"
            | "sgm5"
            | "sgm-3"
            | "sgm3"
            | "semi-dense"
            | "semidense"
            | "semi_dense"
            | "sweep"
    );
    if classical {
        return Ok(());
    }
    Err(CoreError::invalid(
        "matcher",
        format!(
            "unknown matcher {name:?}; use one of {}, {}",
            BUILTIN.join(", "),
            LEARNED.join(", ")
        ),
    )
    .into())
}

/// The built-in estimator called `name` with default parameters: `sgm` (8 paths), `sgm-5`
/// (OpenCV `MODE_SGBM`'s five directions in one sweep), `sgm-3` (`MODE_SGBM_3WAY`'s three, the
/// fastest), `semi-dense` (also `semidense`), and the learned `mc-cnn-fast`, `ms-cnn-lin`,
/// `ms-cnn-fcn` with their shipped default weights ([`cnn::default_model`]), backend `auto`,
/// aggregation [`cnn::default_aggregate`] and the model's [`cnn::tuned_decision`] (other
/// weights, backends or aggregations: [`cnn::CnnEstimator::new`]). `matcher@model` picks
/// another shipped model ([`LEARNED_WITH_MODEL`], e.g. `ms-cnn-lin@ms-cnn-lin`, the weights
/// before the bubble transfer); `<matcher>-raw` ([`LEARNED_RAW`]) the default model with the
/// untuned decision.
pub fn by_name(name: &str) -> Result<Arc<dyn DisparityEstimator>> {
    if cnn::parse_kind(name).is_ok() {
        return Ok(Arc::new(cnn::estimator_named(name, None, None, "auto", None)?));
    }
    if let Some(base) = name.strip_suffix("-raw")
        && let Ok(kind) = cnn::parse_kind(base)
    {
        return Ok(Arc::new(cnn::CnnEstimator::new(&cnn::CnnConfig::new(kind))?));
    }
    if let Some((matcher, model)) = name.split_once('@') {
        if !cnn::SHIPPED.iter().any(|(n, _)| *n == model) {
            let names: Vec<&str> = cnn::SHIPPED.iter().map(|(n, _)| *n).collect();
            return Err(CoreError::invalid(
                "matcher",
                format!(
                    "{name:?}: no shipped model {model:?}; after @ give one of {}",
                    names.join(", ")
                ),
            )
            .into());
        }
        return Ok(Arc::new(cnn::estimator_named(matcher, Some(model), None, "auto", None)?));
    }
    Ok(match name.to_ascii_lowercase().as_str() {
        "sgm" => Arc::new(Sgm::default()),
        "sgm-5" | "sgm5" => Arc::new(Sgm {
            params: SgmParams { five_paths: true, ..Default::default() },
            ..Default::default()
        }),
        "sgm-3" | "sgm3" => Arc::new(Sgm {
            params: SgmParams { three_way: true, ..Default::default() },
            ..Default::default()
        }),
        "semi-dense" | "semidense" | "semi_dense" => Arc::new(SemiDense::default()),
        "sweep" => Arc::new(Sweep::default()),
        _ => {
            return Err(CoreError::invalid(
                "matcher",
                format!(
                    "unknown matcher {name:?}; use one of {}, {}",
                    BUILTIN.join(", "),
                    LEARNED.join(", ")
                ),
            )
            .into());
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every built-in name gives an estimator that reports that name back; an unknown name's
    /// error lists the known ones.
    #[test]
    fn builtin_names_round_trip() {
        for n in BUILTIN {
            assert_eq!(by_name(n).unwrap().name(), n);
        }
        assert_eq!(by_name("SemiDense").unwrap().name(), "semi-dense");
        let e = by_name("bm").unwrap_err().to_string();
        assert!(
            e.contains("sgm, sgm-5, sgm-3, semi-dense, sweep, mc-cnn-fast, ms-cnn-lin, ms-cnn-fcn"),
            "{e}"
        );
    }

    /// The learned names give an estimator of that name whose details name the shipped model
    /// and the backend in use, or, in a build without `models/<name>/`, an error naming the
    /// missing folder and the fix (--model).
    #[test]
    fn learned_names_round_trip_or_name_the_missing_weights() {
        for n in LEARNED {
            match by_name(n) {
                Ok(e) => {
                    assert_eq!(e.name(), n);
                    let d = e.details();
                    assert!(d["model"].as_str().unwrap().starts_with("shipped:"), "{d}");
                    assert!(
                        ["wgpu", "ort", "cpu"].contains(&d["backend"].as_str().unwrap()),
                        "{d}"
                    );
                }
                Err(e) => {
                    let e = e.to_string();
                    assert!(e.contains("models/") && e.contains("--model"), "{e}");
                }
            }
        }
    }

    /// Property: `<matcher>-raw` builds the matcher with its shipped default model and the
    /// untuned decision (P1/P2 of `Decision::new`, no confidence model), or names the missing
    /// weights; the plain name's decision is the model's tuned one where there is one.
    #[test]
    fn raw_names_give_the_untuned_decision() {
        for (raw, plain) in LEARNED_RAW.iter().zip(LEARNED) {
            let Ok(e) = by_name(raw) else { continue };
            let d = e.details();
            assert_eq!(e.name(), plain);
            assert_eq!((d["sgm_p1"].as_u64(), d["sgm_p2"].as_u64()), (Some(7), Some(100)), "{d}");
            assert!(d["confidence_threshold"].is_null(), "{d}");
            let tuned = by_name(plain).unwrap().details();
            let model = tuned["model"].as_str().unwrap().trim_start_matches("shipped:").to_string();
            match cnn::tuned_decision(&model) {
                Some(t) => {
                    assert_eq!(tuned["sgm_p1"].as_u64(), Some(u64::from(t.sgm.p1)), "{tuned}")
                }
                None => assert_eq!(tuned["sgm_p1"], d["sgm_p1"], "{tuned}"),
            }
        }
    }

    /// Property: `LEARNED_WITH_MODEL` lists every shipped model once, each under its own
    /// matcher, and `by_name` builds them (or names the missing weights); an unknown model
    /// after `@` is refused with the list of shipped ones.
    #[test]
    fn matcher_at_model_names_every_shipped_model() {
        let listed: Vec<(&str, &str)> =
            LEARNED_WITH_MODEL.iter().map(|n| n.split_once('@').unwrap()).collect();
        assert_eq!(listed.len(), cnn::SHIPPED.len());
        for (name, kind) in cnn::SHIPPED {
            assert!(listed.contains(&(kind.name(), name)), "{name} missing");
        }
        for n in LEARNED_WITH_MODEL {
            if let Ok(e) = by_name(n) {
                let model = e.details()["model"].as_str().unwrap().to_string();
                assert!(model.ends_with(n.split_once('@').unwrap().1), "{n}: {model}");
            }
        }
        let e = by_name("ms-cnn-lin@dragon").unwrap_err().to_string();
        assert!(e.contains("ms-cnn-lin-trans"), "{e}");
    }
}
