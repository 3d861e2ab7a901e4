//! Scores of a reconstruction against ground truth, as the paper reports them: disparity errors
//! inside the target mask, the number of points and the shape RMSE after ICP.

use crate::error::Result;
use crate::icp::{IcpOptions, shape_metrics};
use image::GrayImage;
use nalgebra::Vector3;
use serde::Serialize;
use uw_core::mesh::TriMesh;
use uw_core::pfm::FloatImage;
use uw_core::stereo::metrics::disparity_metrics;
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

/// Scores of a reconstruction against ground truth. Field names are part of the JSON output that
/// scripts rely on; disparity scores are `NaN` (JSON `null`) without a ground-truth disparity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Scores {
    /// % of evaluated pixels off by more than 0.5 px.
    pub bad_0_5_percent: f64,
    /// % off by more than 1 px.
    pub bad_1_percent: f64,
    /// % off by more than 2 px.
    pub bad_2_percent: f64,
    /// % off by more than 4 px.
    pub bad_4_percent: f64,
    /// % of ground-truth pixels missing or off by more than 2 px.
    pub bad_2_all_percent: f64,
    /// Mean absolute disparity error, px.
    pub epe_px: f64,
    /// % of ground-truth pixels (inside the mask) with an estimate.
    pub density_percent: f64,
    /// Shape RMSE after point-to-plane ICP to the ground-truth mesh, mm (`None` without a
    /// truth mesh).
    pub rmse_mm: Option<f64>,
    /// The same before ICP (the cloud where it was reconstructed), mm.
    pub rmse_before_icp_mm: Option<f64>,
    /// [`Self::rmse_mm`] of the approximate-model cloud when the reconstruction was exact.
    pub rmse_approximate_mm: Option<f64>,
    /// [`Self::rmse_before_icp_mm`] of the approximate-model cloud.
    pub rmse_approximate_before_icp_mm: Option<f64>,
    /// Points in the cloud.
    pub points: usize,
    /// Reconstruction seconds.
    pub seconds: f64,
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
    let nan = f64::NAN;
    let mut s = Scores {
        bad_0_5_percent: nan,
        bad_1_percent: nan,
        bad_2_percent: nan,
        bad_4_percent: nan,
        bad_2_all_percent: nan,
        epe_px: nan,
        density_percent: nan,
        rmse_mm: None,
        rmse_before_icp_mm: None,
        rmse_approximate_mm: None,
        rmse_approximate_before_icp_mm: None,
        points: cloud.len(),
        seconds,
    };
    if let Some(gt) = &truth.disparity {
        let m = disparity_metrics(disparity, gt, rectified_mask)?;
        s.bad_0_5_percent = m.bad_0_5_percent;
        s.bad_1_percent = m.bad_1_percent;
        s.bad_2_percent = m.bad_2_percent;
        s.bad_4_percent = m.bad_4_percent;
        s.bad_2_all_percent = m.bad_2_all_percent;
        s.epe_px = m.epe_px;
        s.density_percent = m.density_percent;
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
