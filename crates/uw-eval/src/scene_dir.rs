//! Scene folders: what `uw-recon synth scene` writes (a raw pair, its rig, masks and ground
//! truth), read back as pipeline input plus [`GroundTruth`].
//!
//! The files the reader and the segment / restore scoring use (the full layout:
//! `uw_sim::scene::write_scene`): `rig.json`, `left.png`, `right.png` (raw RGB pair),
//! `mask.png`, `mask_right.png` (raw target masks, 255 = target), [`CLEAN_TEXTURE`]
//! (`clean_left.png`: the raw left view rendered in the same pass with the pattern off and no
//! bubbles: same geometry, light and sensor noise; what `uw-recon restore --scene-dir` scores
//! against), `disparity.pfm` (rectified left frame), `mesh.ply`, `scene.json`.

use crate::error::Result;
use crate::score::GroundTruth;
use std::path::{Path, PathBuf};
use uw_core::error::Error as CoreError;
use uw_core::par::join;
use uw_core::rig::Rig;
use uw_pipeline::StereoInput;
use uw_pipeline::load::{read_grey, read_rgb};

/// The raw left target mask of a scene folder.
pub const TARGET_MASK: &str = "mask.png";
/// The clean texture of a scene folder's raw left view (pattern off, no bubbles).
pub const CLEAN_TEXTURE: &str = "clean_left.png";

/// Reads a `uw-recon synth scene` folder: `left.png`, `right.png`, `rig.json` (required),
/// `mask.png` and `mask_right.png` (raw target masks), `disparity.pfm`, `mesh.ply` and
/// `scene.json` (its `spec.depth_m`), each if present. Errors name the missing or bad file.
pub fn load_scene_dir(dir: &Path) -> Result<(Rig, StereoInput, GroundTruth)> {
    if !dir.is_dir() {
        // `Format`, not `Io`: an `Io` error prints its message twice in a `{:#}` chain.
        return Err(CoreError::Format {
            path: dir.into(),
            reason: "not a folder; give a folder written by `uw-recon synth scene --out DIR`"
                .into(),
        }
        .into());
    }
    let need = |name: &str| -> Result<PathBuf> {
        let p = dir.join(name);
        if p.is_file() {
            Ok(p)
        } else {
            Err(CoreError::Format {
                path: p,
                reason: format!("missing; a scene folder (from `uw-recon synth scene`) has {name}"),
            }
            .into())
        }
    };
    let rig = Rig::load(need("rig.json")?)?;
    let (left_path, right_path) = (need("left.png")?, need("right.png")?);
    let opt = |name: &str| Some(dir.join(name)).filter(|p| p.is_file());
    // The files decode independently: both threads at once (errors reported in this order).
    let ((left, right), ((left_mask, right_mask), (disparity, mesh))) = join(
        || join(|| read_rgb(&left_path), || read_rgb(&right_path)),
        || {
            join(
                || {
                    join(
                        || opt("mask.png").map(|p| read_grey(&p)).transpose(),
                        || opt("mask_right.png").map(|p| read_grey(&p)).transpose(),
                    )
                },
                || {
                    join(
                        || opt("disparity.pfm").map(uw_core::pfm::read_pfm).transpose(),
                        || {
                            opt("mesh.ply")
                                .map(|p| uw_core::export::read_ply(p).map(|d| d.into_mesh()))
                                .transpose()
                        },
                    )
                },
            )
        },
    );
    let (left, right, left_mask, right_mask, disparity, mesh) =
        (left?, right?, left_mask?, right_mask?, disparity?, mesh?);
    let depth_m = match opt("scene.json") {
        Some(p) => {
            let bytes = uw_core::rig::read_capped(
                &p,
                16 << 20,
                "scene.json is a small record of the scene spec",
            )?;
            let text = String::from_utf8_lossy(&bytes);
            let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
                CoreError::Format { path: p.clone(), reason: format!("not JSON: {e}") }
            })?;
            v.pointer("/spec/depth_m").and_then(|d| d.as_f64())
        }
        None => None,
    };
    Ok((
        rig,
        StereoInput { left, right, left_mask, right_mask },
        GroundTruth { disparity, mesh, depth_m },
    ))
}
