//! What a render gives ([`SceneRender`]: images, ground truth, the rig, `scene.json`) and how it
//! is written to a folder ([`write_scene`]).

use crate::bubbles::Bubble;
use image::{GrayImage, RgbImage};
use std::path::{Path, PathBuf};
use uw_core::error::{Error, Result};
use uw_core::mesh::TriMesh;
use uw_core::pfm::FloatImage;
use uw_core::rectify::StereoRectifier;
use uw_core::rig::Rig;

/// A rendered scene.
#[derive(Debug, Clone)]
pub struct SceneRender {
    /// Raw left image (as the camera sees it).
    pub left: RgbImage,
    /// Raw right image.
    pub right: RgbImage,
    /// Left image without pattern and bubbles.
    pub clean_left: RgbImage,
    /// Right image without pattern and bubbles.
    pub clean_right: RgbImage,
    /// Rectified left and right images (with `rectify`).
    pub rectified: Option<(RgbImage, RgbImage)>,
    /// Rectified clean left and right images (with `rectify`).
    pub clean_rectified: Option<(RgbImage, RgbImage)>,
    /// Raw left and right images with the pattern but without bubbles (and their shadows), same
    /// noise (with [`SceneSpec::also_without_bubbles`](super::SceneSpec::also_without_bubbles)).
    pub no_bubbles: Option<(RgbImage, RgbImage)>,
    /// Ground-truth disparity, rectified left frame (`inf` where invalid).
    pub disparity: Option<FloatImage>,
    /// Residual vertical offset `y' − y`, rectified left frame.
    pub vertical_offset: Option<FloatImage>,
    /// Depth along the left optical axis at raw left pixels, metres (`inf` off the target).
    pub depth: FloatImage,
    /// 255 where a raw left pixel sees the target.
    pub mask: GrayImage,
    /// 255 where a raw right pixel sees the target (raw right frame).
    pub mask_right: GrayImage,
    /// 255 where a rectified left pixel sees the target (with `rectify`).
    pub mask_rect: Option<GrayImage>,
    /// 255 where the surface point of a rectified left pixel is also visible to the right camera
    /// (not occluded), 0 elsewhere (with `rectify`).
    pub nonocc_rect: Option<GrayImage>,
    /// Bubble coverage of the raw left pixels, 0..255 (fraction of the samples that see a bubble).
    pub bubble_alpha: GrayImage,
    /// Bubble coverage of the raw right pixels.
    pub bubble_alpha_right: GrayImage,
    /// Bubble coverage in the rectified left frame (with `rectify`).
    pub bubble_alpha_rect: Option<GrayImage>,
    /// The projector pattern at the projector's pixel centres.
    pub pattern: GrayImage,
    /// The target mesh in the left camera frame (metres); clutter is not part of it.
    pub mesh: TriMesh,
    /// The rig (scaled cameras) with the central calibration fitted at the calibration depth.
    pub rig: Rig,
    /// The rectifier of that calibration (with `rectify`).
    pub rectifier: Option<StereoRectifier>,
    /// The bubbles.
    pub bubbles: Vec<Bubble>,
    /// `scene.json` content (spec, seed, object pose, bubble count; no timings, for determinism).
    pub scene_json: serde_json::Value,
    /// Seconds spent rendering the two views (both variants).
    pub render_secs: f64,
    /// Seconds spent on ground truth (depth, mask, disparity) and rectification.
    pub truth_secs: f64,
}

/// Writes a render into `dir` (created if needed); returns the written files.
///
/// Layout: `left.png`, `right.png` (raw RGB), `left_rect.png`, `right_rect.png`, `clean_left.png`,
/// `clean_right.png`, `disparity.pfm`, `vertical_offset.pfm`, `depth.pfm`, `mask.png`, `mask_right.png`,
/// `mask_rect.png` (the target in the rectified left frame), `nonocc_rect.png` (rectified left
/// pixels whose surface point the right camera sees), `bubble_alpha_left.png`,
/// `bubble_alpha_right.png` (raw frames) and `bubble_alpha_rect.png` (rectified left): the
/// fraction of each pixel's samples that see a bubble, 0..255; `bubbles.json` (every bubble),
/// `pattern.png`, `mesh.ply` (binary, left camera frame), `rig.json`, `scene.json`; with
/// [`SceneSpec::also_without_bubbles`](super::SceneSpec::also_without_bubbles) also `no_bubbles_left.png`, `no_bubbles_right.png`.
pub fn write_scene(r: &SceneRender, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Io { path: dir.into(), source })?;
    let mut files = Vec::new();
    let mut png = |name: &str, img: &dyn Fn(&Path) -> image::ImageResult<()>| -> Result<()> {
        let p = dir.join(name);
        img(&p).map_err(|source| Error::Image { path: p.clone(), source })?;
        files.push(p);
        Ok(())
    };
    png("left.png", &|p| r.left.save(p))?;
    png("right.png", &|p| r.right.save(p))?;
    png("clean_left.png", &|p| r.clean_left.save(p))?;
    png("clean_right.png", &|p| r.clean_right.save(p))?;
    png("mask.png", &|p| r.mask.save(p))?;
    png("mask_right.png", &|p| r.mask_right.save(p))?;
    png("pattern.png", &|p| r.pattern.save(p))?;
    png("bubble_alpha_left.png", &|p| r.bubble_alpha.save(p))?;
    png("bubble_alpha_right.png", &|p| r.bubble_alpha_right.save(p))?;
    if let Some((l, rr)) = &r.rectified {
        png("left_rect.png", &|p| l.save(p))?;
        png("right_rect.png", &|p| rr.save(p))?;
    }
    if let Some(m) = &r.mask_rect {
        png("mask_rect.png", &|p| m.save(p))?;
    }
    if let Some(m) = &r.nonocc_rect {
        png("nonocc_rect.png", &|p| m.save(p))?;
    }
    if let Some((l, rr)) = &r.no_bubbles {
        png("no_bubbles_left.png", &|p| l.save(p))?;
        png("no_bubbles_right.png", &|p| rr.save(p))?;
    }
    if let Some(a) = &r.bubble_alpha_rect {
        png("bubble_alpha_rect.png", &|p| a.save(p))?;
    }
    let mut pfm = |name: &str, img: &FloatImage| -> Result<()> {
        let p = dir.join(name);
        uw_core::pfm::write_pfm(&p, img)?;
        files.push(p);
        Ok(())
    };
    pfm("depth.pfm", &r.depth)?;
    if let Some(d) = &r.disparity {
        pfm("disparity.pfm", d)?;
    }
    if let Some(v) = &r.vertical_offset {
        pfm("vertical_offset.pfm", v)?;
    }
    let p = dir.join("mesh.ply");
    uw_core::export::write_ply_mesh(&p, &r.mesh, &uw_core::export::PlyOptions::default())?;
    files.push(p);
    let p = dir.join("rig.json");
    r.rig.save(&p)?;
    files.push(p);
    let mut json = |name: &str, v: &serde_json::Value, pretty: bool| -> Result<()> {
        let p = dir.join(name);
        let text = if pretty { serde_json::to_string_pretty(v) } else { serde_json::to_string(v) }
            .map_err(|e| Error::Format { path: p.clone(), reason: e.to_string() })?;
        std::fs::write(&p, text + "\n").map_err(|source| Error::Io { path: p.clone(), source })?;
        files.push(p);
        Ok(())
    };
    json("bubbles.json", &serde_json::json!({ "bubbles": r.bubbles }), false)?;
    json("scene.json", &r.scene_json, true)?;
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::test_support::{rig, spec, tmpdir};
    use crate::scene::{BubblePreset, PatternKind, SceneKind, SceneSpec, render_scene};

    #[test]
    fn same_seed_same_bytes_and_other_seed_differs() {
        // Property: two renders with the same spec write byte-identical files (every output);
        // another seed changes the images.
        let s = spec(SceneKind::Board, PatternKind::Dots, BubblePreset::LittleFar, (96, 80));
        let (a, b) = (tmpdir("det-a"), tmpdir("det-b"));
        let fa = write_scene(&render_scene(&rig(), &s).unwrap(), &a).unwrap();
        let fb = write_scene(&render_scene(&rig(), &s).unwrap(), &b).unwrap();
        assert_eq!(fa.len(), fb.len());
        assert!(fa.len() >= 14, "{fa:?}");
        for (x, y) in fa.iter().zip(&fb) {
            assert_eq!(
                std::fs::read(x).unwrap(),
                std::fs::read(y).unwrap(),
                "{} differs",
                x.display()
            );
        }
        let other = render_scene(&rig(), &SceneSpec { seed: 8, ..s }).unwrap();
        assert_ne!(
            other.left.as_raw(),
            &image::open(a.join("left.png")).unwrap().to_rgb8().into_raw()
        );
        let _ = std::fs::remove_dir_all(&a);
        let _ = std::fs::remove_dir_all(&b);
    }
}
