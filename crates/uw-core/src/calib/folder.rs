//! Stereo calibration straight from checkerboard images: find the board in every view, calibrate
//! the pair from the views where it was found, and report every view (or camera of a view) that
//! was not used with the reason.
//!
//! The one implementation behind `uw-recon calibrate`, `uw-recon demo` and Python's
//! `uwcore.calibrate_stereo_folder` / `uwcore.calibrate_stereo_images`.
//!
//! - [`calibrate_stereo_folder`]: a folder of `left_<id>.png` / `right_<id>.png` pairs
//!   ([`image_pairs`]), read with [`crate::image_io::read_png`]; a missing half of a pair is a
//!   rejected view, not an error.
//! - [`calibrate_stereo_images`]: the same on images already in memory ([`StereoViewImages`]).
//!
//! Views are identified by their position in the list ([`RejectedView::view`], the `view` of
//! [`crate::calib::zhang::ViewObservations`]) and by a name ([`StereoViewImages::id`]: the `<id>` of
//! the file names, or the index as text).

use crate::calib::board::Checkerboard;
use crate::calib::checkerboard::{DetectOptions, detect_checkerboard};
use crate::calib::stereo::{StereoOptions, StereoResult, calibrate_stereo};
use crate::calib::zhang::ViewObservations;
use crate::error::{Error, Result};
use crate::image_io::{PngLimits, read_png};
use image::GrayImage;
use nalgebra::Vector2;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One camera's image of a view: its name in messages (a file path, or `left image 4`) and the
/// image, `None` where the view has no image for this camera.
#[derive(Debug, Clone)]
pub struct ViewImage {
    /// Name used in messages: the file, or a description such as `left image 4`.
    pub name: String,
    /// The 8-bit grey image; `None`: missing (reported as rejected).
    pub image: Option<GrayImage>,
}

/// Both images of one view of the board.
#[derive(Debug, Clone)]
pub struct StereoViewImages {
    /// The view's name in reports (the `<id>` of `left_<id>.png`, or the index as text).
    pub id: String,
    /// Left camera image.
    pub left: ViewImage,
    /// Right camera image.
    pub right: ViewImage,
}

/// A view (or one camera of it) that the calibration did not use.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RejectedView {
    /// Position of the view in the input list.
    #[serde(skip)]
    pub view: usize,
    /// The view's id ([`StereoViewImages::id`]); `view` in JSON.
    #[serde(rename = "view")]
    pub id: String,
    /// `"left"`, `"right"` or (for an outlier of the joint fit) `"stereo"`.
    pub camera: &'static str,
    /// Why: the detector's reason, the missing file, or `outlier: ...` for a dropped outlier.
    pub reason: String,
}

/// A view whose reprojection error was far above the others' (kept, or dropped with
/// `drop_outliers`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReportedOutlier {
    /// Position of the view in the input list.
    #[serde(skip)]
    pub view: usize,
    /// The view's id; `view` in JSON.
    #[serde(rename = "view")]
    pub id: String,
    /// `"left"`, `"right"` (mono fits) or `"stereo"` (the joint fit).
    pub camera: &'static str,
    /// RMS reprojection error of the view, pixels.
    pub rms_px: f64,
    /// The calibration's explanation.
    pub reason: String,
    /// Whether the view was dropped and the fit repeated without it.
    pub dropped: bool,
}

/// What [`calibrate_stereo_images`] and [`calibrate_stereo_folder`] found.
#[derive(Debug, Clone)]
pub struct ImageCalibration {
    /// The stereo fit (its views index [`Self::view_ids`]).
    pub result: StereoResult,
    /// Id of every input view, by position.
    pub view_ids: Vec<String>,
    /// Views or cameras not used, with reasons (including dropped outliers).
    pub rejected: Vec<RejectedView>,
    /// Outlier views of the mono and stereo fits, kept or dropped.
    pub outliers: Vec<ReportedOutlier>,
    /// The corners found, left and right, per view where the board was found (each
    /// [`ViewObservations::view`] indexes the input list): what [`crate::calib::port`] refits.
    pub observations: [Vec<ViewObservations>; 2],
}

/// The left and right image files of one view, where present.
pub type ImagePair = (Option<PathBuf>, Option<PathBuf>);

/// The `left_<id>.png` / `right_<id>.png` files of `dir`, by id (sorted).
pub fn image_pairs(dir: &Path) -> Result<BTreeMap<String, ImagePair>> {
    let mut pairs: BTreeMap<String, ImagePair> = BTreeMap::new();
    let io = |source| Error::Io { path: dir.into(), source };
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let path = entry.map_err(io)?.path();
        let Some(name) = path.file_name().and_then(|n| n.to_str()) else { continue };
        let Some(stem) = name.strip_suffix(".png") else { continue };
        if let Some(id) = stem.strip_prefix("left_") {
            pairs.entry(id.to_string()).or_default().0 = Some(path.clone());
        } else if let Some(id) = stem.strip_prefix("right_") {
            pairs.entry(id.to_string()).or_default().1 = Some(path.clone());
        }
    }
    if pairs.is_empty() {
        return Err(Error::Format {
            path: dir.into(),
            reason: "no left_*.png / right_*.png images found".into(),
        });
    }
    Ok(pairs)
}

/// Reads every pair of `dir` ([`image_pairs`], PNG under default [`PngLimits`], converted to
/// grey) and calibrates it with [`calibrate_stereo_images`]. A view missing one of its files is
/// rejected with `no left_<id>.png`; a file that cannot be read is an error naming it.
pub fn calibrate_stereo_folder(
    dir: &Path,
    board: &Checkerboard,
    opts: &StereoOptions,
) -> Result<ImageCalibration> {
    board.validate()?;
    let pairs = image_pairs(dir)?;
    if !pairs.values().any(|p| p.0.is_some()) || !pairs.values().any(|p| p.1.is_some()) {
        return Err(Error::Format {
            path: dir.into(),
            reason: "need both left_*.png and right_*.png images".into(),
        });
    }
    let limits = PngLimits::default();
    let read = |camera: &str, id: &str, path: &Option<PathBuf>| -> Result<ViewImage> {
        Ok(match path {
            Some(p) => ViewImage {
                name: p.display().to_string(),
                image: Some(read_png(p, &limits)?.into_luma8()),
            },
            None => ViewImage { name: format!("{camera}_{id}.png"), image: None },
        })
    };
    let views = pairs
        .iter()
        .map(|(id, (l, r))| {
            Ok(StereoViewImages {
                id: id.clone(),
                left: read("left", id, l)?,
                right: read("right", id, r)?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    calibrate_stereo_images(&views, board, opts)
}

/// Detects `board` in both images of every view and calibrates the pair ([`calibrate_stereo`])
/// from the detections: each camera from all of its views, the pose from the views seen by both.
///
/// Views without an image or whose board is not found whole are [`ImageCalibration::rejected`]
/// with the reason; so are outliers that `opts` drops. All images of one camera must have one
/// size (the two cameras may differ). Errors: no views, a camera without any image, a size
/// mismatch (naming the image), fewer than 3 detections for a camera (listing the rejected
/// views), or a failed fit.
pub fn calibrate_stereo_images(
    views: &[StereoViewImages],
    board: &Checkerboard,
    opts: &StereoOptions,
) -> Result<ImageCalibration> {
    board.validate()?;
    if views.is_empty() {
        return Err(Error::invalid(
            "views",
            "no images given; pass at least 3 stereo pairs (10-20 advised)",
        ));
    }
    let (cols, rows) = (board.cols as usize, board.rows as usize);
    let object_points = board.corners();
    let detect_opts = DetectOptions::default();
    let mut rejected = Vec::new();
    let mut obs: [Vec<ViewObservations>; 2] = [Vec::new(), Vec::new()];
    let mut sizes: [Option<(u32, u32)>; 2] = [None, None];
    for (vi, v) in views.iter().enumerate() {
        for (ci, (camera, img)) in [("left", &v.left), ("right", &v.right)].into_iter().enumerate()
        {
            let Some(image) = &img.image else {
                rejected.push(RejectedView {
                    view: vi,
                    id: v.id.clone(),
                    camera,
                    reason: format!("no {}", img.name),
                });
                continue;
            };
            let size = image.dimensions();
            match sizes[ci] {
                None => sizes[ci] = Some(size),
                Some(s) if s != size => {
                    return Err(Error::Mismatch(format!(
                        "{}: image is {}x{} but the other {camera} images are {}x{}; all images of one camera must match",
                        img.name, size.0, size.1, s.0, s.1
                    )));
                }
                Some(_) => {}
            }
            match detect_checkerboard(image, (cols, rows), &detect_opts) {
                Ok(c) => obs[ci].push(ViewObservations {
                    view: vi,
                    object_points: object_points.clone(),
                    image_points: c.points.iter().map(|p| Vector2::new(p.x, p.y)).collect(),
                }),
                Err(reason) => rejected.push(RejectedView {
                    view: vi,
                    id: v.id.clone(),
                    camera,
                    reason: reason.to_string(),
                }),
            }
        }
    }
    let [left_obs, right_obs] = obs;
    let (Some(left_size), Some(right_size)) = (sizes[0], sizes[1]) else {
        let camera = if sizes[0].is_none() { "left" } else { "right" };
        return Err(Error::invalid(
            "views",
            format!(
                "no {camera} image in any of the {} views; need both left and right images",
                views.len()
            ),
        ));
    };
    for (camera, o) in [("left", &left_obs), ("right", &right_obs)] {
        if o.len() < 3 {
            return Err(Error::invalid(
                "views",
                format!(
                    "only {} {camera} image(s) with a complete {cols}x{rows} board (3 or more needed, 10-20 advised); rejected views: {}",
                    o.len(),
                    serde_json::to_string(&rejected).unwrap_or_default()
                ),
            ));
        }
    }
    let result = calibrate_stereo(&left_obs, &right_obs, left_size, right_size, opts)?;
    let mut outliers = Vec::new();
    for (camera, list, dropped) in [
        ("left", &result.left.outliers, &result.left.dropped_views),
        ("right", &result.right.outliers, &result.right.dropped_views),
        ("stereo", &result.outliers, &result.dropped_views),
    ] {
        for o in list {
            let id = views[o.view].id.clone();
            let is_dropped = dropped.contains(&o.view);
            if is_dropped {
                rejected.push(RejectedView {
                    view: o.view,
                    id: id.clone(),
                    camera,
                    reason: format!("outlier: {}", o.reason),
                });
            }
            outliers.push(ReportedOutlier {
                view: o.view,
                id,
                camera,
                rms_px: o.rms_px,
                reason: o.reason.clone(),
                dropped: is_dropped,
            });
        }
    }
    Ok(ImageCalibration {
        result,
        view_ids: views.iter().map(|v| v.id.clone()).collect(),
        rejected,
        outliers,
        observations: [left_obs, right_obs],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn blank(name: &str, w: u32, h: u32) -> ViewImage {
        ViewImage {
            name: name.into(),
            image: Some(GrayImage::from_pixel(w, h, image::Luma([120]))),
        }
    }

    #[test]
    fn blank_views_are_rejected_with_reasons_and_too_few_fail_naming_them() {
        // Property: views without a board (or without an image) are rejected one by one with a
        // reason, and with fewer than 3 detections per camera the error lists them.
        let views: Vec<_> = (0..2)
            .map(|i| StereoViewImages {
                id: format!("{i:03}"),
                left: blank(&format!("left_{i:03}.png"), 64, 48),
                right: if i == 1 {
                    ViewImage { name: "right_001.png".into(), image: None }
                } else {
                    blank("right_000.png", 64, 48)
                },
            })
            .collect();
        let err = calibrate_stereo_images(
            &views,
            &Checkerboard::new(9, 6, 0.025),
            &StereoOptions::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("only 0 left image(s) with a complete 9x6 board"), "{err}");
        assert!(
            err.contains(r#""view":"001","camera":"right","reason":"no right_001.png""#),
            "{err}"
        );
        assert!(err.contains(r#""view":"000","camera":"left""#), "{err}");
    }

    #[test]
    fn size_mismatch_within_a_camera_names_the_image() {
        // Property: two left images of different sizes fail with a mismatch naming the second.
        let views = vec![
            StereoViewImages {
                id: "0".into(),
                left: blank("left image 0", 64, 48),
                right: blank("right image 0", 64, 48),
            },
            StereoViewImages {
                id: "1".into(),
                left: blank("left image 1", 60, 48),
                right: blank("right image 1", 64, 48),
            },
        ];
        let err = calibrate_stereo_images(
            &views,
            &Checkerboard::new(9, 6, 0.025),
            &StereoOptions::default(),
        )
        .unwrap_err();
        assert!(matches!(err, Error::Mismatch(_)), "{err}");
        assert!(
            err.to_string()
                .contains("left image 1: image is 60x48 but the other left images are 64x48"),
            "{err}"
        );
    }

    #[test]
    fn an_empty_or_one_sided_folder_is_refused() {
        // Property: a folder without image pairs, or with left images only, fails naming it.
        let dir = std::env::temp_dir().join(format!("uw-calib-folder-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let board = Checkerboard::new(9, 6, 0.025);
        let err = calibrate_stereo_folder(&dir, &board, &StereoOptions::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("no left_*.png / right_*.png images found"), "{err}");
        GrayImage::new(8, 8).save(dir.join("left_000.png")).unwrap();
        let err = calibrate_stereo_folder(&dir, &board, &StereoOptions::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("need both left_*.png and right_*.png images"), "{err}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
