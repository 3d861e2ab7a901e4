//! What a run tells its user about the central approximation of its rig: the check of
//! [`uw_core::analysis::check_approximation`] over the pipeline's depth range, read together with
//! how the pipeline triangulates on that rig. `reconstruct`, `process` and `serve` print it once
//! per rig; `calibrate` makes the same check on the calibration it writes.

use serde::Serialize;
use uw_core::analysis::{ApproximationBound, ApproximationCheck, check_approximation};
use uw_core::rig::Rig;

use crate::Result;
use crate::config::Triangulation;
use crate::reconstruct::{Pipeline, physical_for};

/// The approximation check for one rig, and whether the run avoids the approximation's error.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ApproximationNotice {
    /// The check over the pipeline's depth range, with the calibration for its working depth.
    pub check: ApproximationCheck,
    /// Whether the pipeline triangulates exactly on this rig (`exact`, or `auto` where the rig
    /// has its physical section at the calibration's image size).
    pub exact: bool,
    /// Whether the calibration was made under water (a depth tag); an in-air rig without a
    /// physical section needs no check.
    pub under_water: bool,
    /// Whether the rig has a physical section (housings and ports) at all.
    pub physical: bool,
}

impl ApproximationNotice {
    /// The line to show the user, if there is one:
    /// - `warning: ...` where the approximation exceeds the bound and the points are
    ///   triangulated with it (the message names `--exact`);
    /// - `note: ...` where it exceeds the bound but this run triangulates exactly (its points do
    ///   not carry the error; matching still runs on the approximate rectification);
    /// - `note: ...` where an under-water rig cannot be checked (no physical section), saying so;
    /// - nothing where the approximation is within the bound, or the rig is in air.
    pub fn message(&self) -> Option<String> {
        match &self.check {
            ApproximationCheck::Within { .. } => None,
            ApproximationCheck::Exceeds { message, .. } if !self.exact => {
                Some(format!("warning: {message}"))
            }
            ApproximationCheck::Exceeds { bound, worst, .. } => Some(format!(
                "note: the rig's central approximation is off by up to {:.1} mm ({:.2} % of depth, above the \
                 {:.2} % bound) at {:.2} m; this run triangulates exactly through the rig's physical section, \
                 so its points do not carry that error (`--approximate` would)",
                worst.error_mm, worst.error_percent, bound.max_error_percent, worst.depth_m
            )),
            // Not checked for lack of a physical section: the rig's points may be biased and
            // nothing can say by how much. (Cameras in air behind no port need no check.)
            ApproximationCheck::NotChecked { reason } if self.under_water && !self.physical => {
                Some(format!(
                    "note: the central approximation of this under-water calibration is not checked: {reason}"
                ))
            }
            ApproximationCheck::NotChecked { .. } => None,
        }
    }
}

impl Pipeline {
    /// Checks the central approximation of `rig` (its calibration for the working depth) over
    /// this pipeline's depth range (`min_depth_m..max_depth_m`) against the default bound
    /// ([`ApproximationBound`]: 0.5 % of depth), and says whether this pipeline would triangulate
    /// exactly on it. Errors: the options or the rig's calibrations are invalid.
    pub fn approximation_notice(&self, rig: &Rig) -> Result<ApproximationNotice> {
        let o = &self.options;
        let calib = rig.calibration_for_depth(o.working_depth())?;
        let size = (calib.left.width, calib.left.height);
        let fit = physical_for(rig, size);
        let exact = match o.triangulation {
            Triangulation::Exact => true,
            Triangulation::Auto => fit.is_ok(),
            Triangulation::Approximate => false,
        };
        let bound =
            ApproximationBound { range_m: (o.min_depth_m, o.max_depth_m), ..Default::default() };
        let check = match (&rig.physical, fit) {
            // A physical section for other image sizes: the exact model is not usable here.
            (Some(_), Err(e)) => ApproximationCheck::NotChecked { reason: e.to_string() },
            _ => check_approximation(rig, calib, &bound)?,
        };
        Ok(ApproximationNotice {
            check,
            exact,
            under_water: calib.depth_m.is_some(),
            physical: rig.physical.is_some(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::options::ReconstructOptions;
    use uw_core::analysis::{AnalysisOptions, analyze};

    /// A built-in rig with its central calibration at 0.6 m fitted to its exact model (as a
    /// simulated calibration gives it).
    fn builtin_rig(name: &str) -> Rig {
        let mut rig = uw_core::presets::builtin_rig(name).unwrap();
        let o = AnalysisOptions { calib_depth_m: 0.6, range_m: (0.6, 0.6), ..Default::default() };
        rig.calibrations.push(analyze(rig.physical.as_ref().unwrap(), &o).unwrap().calibration);
        rig
    }

    fn pipeline(t: Triangulation, range: (f64, f64)) -> Pipeline {
        Pipeline::new(ReconstructOptions {
            triangulation: t,
            min_depth_m: range.0,
            max_depth_m: range.1,
            ..Default::default()
        })
    }

    /// The `tank` rig (50 mm air gap) exceeds the 0.5 % bound over 0.3-1.0 m: with the
    /// approximation the line is a warning naming `--exact`; with `auto` (which triangulates
    /// exactly on it) it is a note saying the points do not carry the error. The `housing` rig
    /// stays silent over 0.3-1.3 m in every mode.
    #[test]
    fn tank_rig_warns_and_housing_rig_is_silent() {
        let tank = builtin_rig("tank");
        let n =
            pipeline(Triangulation::Approximate, (0.3, 1.0)).approximation_notice(&tank).unwrap();
        let msg = n.message().unwrap_or_else(|| panic!("{n:?}"));
        assert!(msg.starts_with("warning: ") && msg.contains("--exact"), "{msg}");
        let ApproximationCheck::Exceeds { worst, .. } = &n.check else { panic!("{n:?}") };
        // The figure: the sphere at 0.6 m comes out 17.9 mm too far; the worst over the
        // range is at least that large.
        assert!(worst.error_mm > 10.0, "{worst:?}");
        let n = pipeline(Triangulation::Auto, (0.3, 1.0)).approximation_notice(&tank).unwrap();
        assert!(n.exact);
        let msg = n.message().unwrap();
        assert!(msg.starts_with("note: ") && msg.contains("exactly"), "{msg}");
        let housing = builtin_rig("housing");
        for t in [Triangulation::Approximate, Triangulation::Auto, Triangulation::Exact] {
            let n = pipeline(t, (0.3, 1.3)).approximation_notice(&housing).unwrap();
            assert!(matches!(n.check, ApproximationCheck::Within { .. }), "{t:?}: {n:?}");
            assert_eq!(n.message(), None);
        }
    }

    /// Without a physical section an under-water calibration gets a note saying it was not
    /// checked and why; the same rig tagged as calibrated in air gets nothing.
    #[test]
    fn an_unchecked_under_water_rig_is_named() {
        let mut rig = builtin_rig("housing");
        rig.physical = None;
        let p = pipeline(Triangulation::Auto, (0.3, 1.0));
        let n = p.approximation_notice(&rig).unwrap();
        assert!(!n.exact && n.under_water, "{n:?}");
        let msg = n.message().unwrap();
        assert!(msg.contains("not checked") && msg.contains("physical section"), "{msg}");
        for c in &mut rig.calibrations {
            c.depth_m = None;
        }
        assert_eq!(p.approximation_notice(&rig).unwrap().message(), None);
    }
}
