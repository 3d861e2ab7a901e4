//! Scores of a reconstruction against ground truth, as the paper reports them: disparity errors
//! inside the target mask, the number of points and the shape RMSE after ICP.

use crate::error::Result;
use crate::icp::{IcpOptions, shape_metrics};
use image::GrayImage;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use uw_core::mesh::TriMesh;
use uw_core::pfm::FloatImage;
use uw_core::stereo::metrics::{DisparityMetrics, disparity_metrics};
use uw_pipeline::Reconstruction;

/// Ground truth of a pair.
#[derive(Debug, Clone, Default)]
pub struct GroundTruth {
    /// Disparity in the rectified left frame of the rig's calibration (default
    /// [`uw_core::rectify::RectifyOptions`]), `inf` where invalid.
    pub disparity: Option<FloatImage>,
    /// The target surface, raw left camera frame, metres.
    pub mesh: Option<TriMesh>,
    /// Depth of the target (the scene's `depth_m`), metres.
    pub depth_m: Option<f64>,
}

/// Scores of a reconstruction against ground truth: the one metrics record behind every output
/// (`reconstruct --json`, `process`'s per-pair records and MCAP `/metrics`, the suite's rows,
/// tables and CSV, and Python's `uwcore.Scores`), embedded with `#[serde(flatten)]` where a record
/// carries more. Field names are part of the JSON output that scripts rely on. A metric is `None`
/// (JSON `null`) where it cannot be computed: disparity scores without a ground-truth disparity
/// (or with no pixel to evaluate), RMSE without a truth mesh, every field of a failed run.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Scores {
    /// % of evaluated pixels off by more than 0.5 px.
    pub bad_0_5_percent: Option<f64>,
    /// % off by more than 1 px.
    pub bad_1_percent: Option<f64>,
    /// % off by more than 2 px.
    pub bad_2_percent: Option<f64>,
    /// % off by more than 4 px.
    pub bad_4_percent: Option<f64>,
    /// % of ground-truth pixels missing or off by more than 2 px.
    pub bad_2_all_percent: Option<f64>,
    /// Mean absolute disparity error, px.
    pub epe_px: Option<f64>,
    /// % of ground-truth pixels (inside the mask) with an estimate.
    pub density_percent: Option<f64>,
    /// Shape RMSE after point-to-plane ICP to the ground-truth mesh, mm.
    pub rmse_mm: Option<f64>,
    /// The same before ICP (the cloud where it was reconstructed), mm.
    pub rmse_before_icp_mm: Option<f64>,
    /// [`Self::rmse_mm`] of the approximate-model cloud when the reconstruction was exact.
    pub rmse_approximate_mm: Option<f64>,
    /// [`Self::rmse_before_icp_mm`] of the approximate-model cloud.
    pub rmse_approximate_before_icp_mm: Option<f64>,
    /// Points in the cloud.
    pub points: Option<usize>,
    /// Reconstruction seconds.
    pub seconds: Option<f64>,
}

impl Scores {
    /// The field names, in declaration order: the JSON keys (a record serialised to a string
    /// keeps this order; `serde_json::Value` maps sort their keys) and the CSV columns.
    pub const FIELDS: [&'static str; 13] = [
        "bad_0_5_percent",
        "bad_1_percent",
        "bad_2_percent",
        "bad_4_percent",
        "bad_2_all_percent",
        "epe_px",
        "density_percent",
        "rmse_mm",
        "rmse_before_icp_mm",
        "rmse_approximate_mm",
        "rmse_approximate_before_icp_mm",
        "points",
        "seconds",
    ];

    /// The values in the order of [`Self::FIELDS`] (`points` as a float).
    pub fn values(&self) -> [Option<f64>; 13] {
        [
            self.bad_0_5_percent,
            self.bad_1_percent,
            self.bad_2_percent,
            self.bad_4_percent,
            self.bad_2_all_percent,
            self.epe_px,
            self.density_percent,
            self.rmse_mm,
            self.rmse_before_icp_mm,
            self.rmse_approximate_mm,
            self.rmse_approximate_before_icp_mm,
            self.points.map(|p| p as f64),
            self.seconds,
        ]
    }

    /// The record with these values (order of [`Self::FIELDS`]); non-finite values become `None`,
    /// `points` is rounded to the nearest whole number.
    pub fn from_values(v: [Option<f64>; 13]) -> Self {
        let f = |i: usize| v[i].filter(|x| x.is_finite());
        Scores {
            bad_0_5_percent: f(0),
            bad_1_percent: f(1),
            bad_2_percent: f(2),
            bad_4_percent: f(3),
            bad_2_all_percent: f(4),
            epe_px: f(5),
            density_percent: f(6),
            rmse_mm: f(7),
            rmse_before_icp_mm: f(8),
            rmse_approximate_mm: f(9),
            rmse_approximate_before_icp_mm: f(10),
            points: f(11).filter(|p| *p >= 0.0).map(|p| p.round() as usize),
            seconds: f(12),
        }
    }

    /// The mean of each field over `records`, each over the records that have it (`None` where
    /// none has); `points` is rounded.
    pub fn mean<'a>(records: impl IntoIterator<Item = &'a Scores>) -> Scores {
        let mut sum = [0.0f64; 13];
        let mut n = [0usize; 13];
        for r in records {
            for (i, v) in r.values().into_iter().enumerate() {
                if let Some(v) = v.filter(|v| v.is_finite()) {
                    sum[i] += v;
                    n[i] += 1;
                }
            }
        }
        Scores::from_values(std::array::from_fn(|i| (n[i] > 0).then(|| sum[i] / n[i] as f64)))
    }

    /// Sets the disparity scores from [`disparity_metrics`]' result (`None` where not finite,
    /// e.g. the errors when no pixel could be evaluated).
    pub fn set_disparity(&mut self, m: &DisparityMetrics) {
        let fin = |v: f64| v.is_finite().then_some(v);
        self.bad_0_5_percent = fin(m.bad_0_5_percent);
        self.bad_1_percent = fin(m.bad_1_percent);
        self.bad_2_percent = fin(m.bad_2_percent);
        self.bad_4_percent = fin(m.bad_4_percent);
        self.bad_2_all_percent = fin(m.bad_2_all_percent);
        self.epe_px = fin(m.epe_px);
        self.density_percent = fin(m.density_percent);
    }
}

/// Shape RMSE after ICP (mm) and before (mm) of `cloud` against `truth`
/// ([`shape_metrics`], default [`IcpOptions`]).
pub fn shape_rmse_mm(cloud: &[Vector3<f64>], truth: &TriMesh) -> Result<(f64, f64)> {
    let m = shape_metrics(cloud, truth, &IcpOptions::default())?;
    Ok((m.rmse_mm, m.rmse_before_icp_mm))
}

/// Scores `recon` against `truth`: disparity metrics within the rectified true target mask
/// ([`Reconstruction::truth_mask`]; without one the mask used, where the reconstruction has
/// one), shape RMSE against the truth mesh.
pub fn score(recon: &Reconstruction, truth: &GroundTruth) -> Result<Scores> {
    let approx = recon.approximate_cloud.as_ref().map(|c| c.positions.as_slice());
    let mask = recon.truth_mask.as_ref().or(recon.rectified_mask.as_ref());
    score_parts(
        &recon.disparity.disparity,
        mask,
        &recon.cloud.positions,
        approx,
        recon.seconds,
        truth,
    )
}

/// [`score`] from the parts of a reconstruction: its disparity (rectified left frame), rectified
/// target mask, cloud (raw left frame), approximate-model cloud (with exact triangulation) and
/// seconds.
pub fn score_parts(
    disparity: &FloatImage,
    rectified_mask: Option<&GrayImage>,
    cloud: &[Vector3<f64>],
    approximate_cloud: Option<&[Vector3<f64>]>,
    seconds: f64,
    truth: &GroundTruth,
) -> Result<Scores> {
    let mut s = Scores { points: Some(cloud.len()), seconds: Some(seconds), ..Default::default() };
    if let Some(gt) = &truth.disparity {
        s.set_disparity(&disparity_metrics(disparity, gt, rectified_mask)?);
    }
    if let Some(mesh) = &truth.mesh {
        let (after, before) = shape_rmse_mm(cloud, mesh)?;
        s.rmse_mm = Some(after);
        s.rmse_before_icp_mm = Some(before);
        if let Some(a) = approximate_cloud {
            let (after, before) = shape_rmse_mm(a, mesh)?;
            s.rmse_approximate_mm = Some(after);
            s.rmse_approximate_before_icp_mm = Some(before);
        }
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Scores {
        Scores::from_values(std::array::from_fn(|i| Some(i as f64 + 0.25)))
    }

    /// `FIELDS` names exactly the JSON keys, and `values()[i]` is the value under `FIELDS[i]`
    /// (points rounded), so a CSV built from them says what the JSON says.
    #[test]
    fn fields_name_the_json_keys_in_value_order() {
        let s = sample();
        let json = serde_json::to_value(s).unwrap();
        let keys: Vec<&String> = json.as_object().unwrap().keys().collect();
        assert_eq!(keys.len(), Scores::FIELDS.len());
        for (i, (name, v)) in Scores::FIELDS.iter().zip(s.values()).enumerate() {
            assert_eq!(json[*name].as_f64(), v, "{name}");
            // from_values put value i under FIELDS[i] (points: rounded).
            let want = if *name == "points" { 11.0 } else { i as f64 + 0.25 };
            assert_eq!(json[*name].as_f64(), Some(want), "{name}");
        }
        assert_eq!(s.points, Some(11), "11.25 rounds to 11");
        let back: Scores = serde_json::from_value(json).unwrap();
        assert_eq!(back, s);
    }

    /// Each field's mean is over the records that have it; a field no record has stays `None`;
    /// NaN never enters a mean. Exact to 1e-12.
    #[test]
    fn mean_is_per_field_over_present_values() {
        let a = Scores {
            epe_px: Some(1.0),
            rmse_mm: Some(2.0),
            points: Some(10),
            ..Default::default()
        };
        let b = Scores { epe_px: Some(3.0), rmse_mm: None, points: Some(21), ..Default::default() };
        let c = Scores { epe_px: Some(f64::NAN), ..Default::default() };
        let m = Scores::mean([&a, &b, &c]);
        assert!((m.epe_px.unwrap() - 2.0).abs() < 1e-12);
        assert!((m.rmse_mm.unwrap() - 2.0).abs() < 1e-12);
        assert_eq!(m.points, Some(16), "mean 15.5 rounds to 16");
        assert_eq!(m.bad_2_percent, None);
        assert_eq!(Scores::mean([]), Scores::default());
    }
}
