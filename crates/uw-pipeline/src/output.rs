//! The write stage: every output of a reconstruction in standard formats, and its JSON record.

use crate::reconstruct::Reconstruction;
use image::{GrayImage, Luma, Rgb, RgbImage};
use std::path::{Path, PathBuf};
use uw_core::error::{Error, Result};
use uw_core::export::{GlbOptions, PlyOptions, write_glb, write_obj, write_ply_cloud, write_ply_mesh};
use uw_core::pfm::FloatImage;

/// Colour map for disparity images (Google's Turbo, polynomial approximation), `t` in `[0, 1]`.
fn turbo(t: f64) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    let r = 0.13572138 + t * (4.61539260 + t * (-42.66032258 + t * (132.13108234 + t * (-152.94239396 + t * 59.28637943))));
    let g = 0.09140261 + t * (2.19418839 + t * (4.84296658 + t * (-14.18503333 + t * (4.27729857 + t * 2.82956604))));
    let b = 0.10667330 + t * (12.64194608 + t * (-60.58204836 + t * (110.36276771 + t * (-89.90310912 + t * 27.34824973))));
    [r, g, b].map(|c| (255.0 * c.clamp(0.0, 1.0)).round() as u8)
}

/// A colour-mapped disparity image: the 1st..99th percentile of valid disparities spread over
/// the Turbo map (near = red), invalid pixels black.
pub fn colorize_disparity(disparity: &FloatImage) -> RgbImage {
    let mut v: Vec<f32> = disparity.as_raw().iter().copied().filter(|d| d.is_finite()).collect();
    let (w, h) = disparity.dimensions();
    if v.is_empty() {
        return RgbImage::new(w, h);
    }
    v.sort_by(f32::total_cmp);
    let lo = v[v.len() / 100] as f64;
    let hi = v[(v.len() * 99 / 100).min(v.len() - 1)] as f64;
    let span = (hi - lo).max(1e-6);
    RgbImage::from_fn(w, h, |x, y| {
        let d = disparity.get_pixel(x, y).0[0];
        if d.is_finite() { Rgb(turbo((d as f64 - lo) / span)) } else { Rgb([0, 0, 0]) }
    })
}

/// Writes the outputs of a reconstruction into `dir` (created if needed) and returns the paths:
/// `cloud.ply` (binary, colours + normals), `mesh.ply`, `mesh.obj` + `mesh.mtl` + `mesh.png`
/// (texture: [`Reconstruction::texture`]), `mesh.glb` (textured, glTF axes), `poisson.ply` /
/// `poisson.glb` (with Poisson), `disparity.pfm`, `disparity.png` (colour-mapped),
/// `confidence.png`, `rectified_left.png`, `rectified_right.png`, and `summary.json` when a
/// summary is given.
pub fn write_outputs(recon: &Reconstruction, dir: &Path, summary: Option<&serde_json::Value>) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Io { path: dir.into(), source })?;
    let mut files = Vec::new();
    let ply = PlyOptions::default();
    let p = dir.join("cloud.ply");
    write_ply_cloud(&p, &recon.cloud, &ply)?;
    files.push(p);
    if let Some(mesh) = &recon.mesh {
        let p = dir.join("mesh.ply");
        write_ply_mesh(&p, mesh, &ply)?;
        files.push(p);
        files.extend(write_obj(dir.join("mesh.obj"), mesh, Some(&recon.texture))?);
        let p = dir.join("mesh.glb");
        write_glb(&p, mesh, &GlbOptions { texture: Some(&recon.texture), ..Default::default() })?;
        files.push(p);
    }
    if let Some(mesh) = &recon.poisson_mesh {
        let p = dir.join("poisson.ply");
        write_ply_mesh(&p, mesh, &ply)?;
        files.push(p);
        if !mesh.positions.is_empty() {
            let p = dir.join("poisson.glb");
            write_glb(&p, mesh, &GlbOptions { texture: Some(&recon.texture), ..Default::default() })?;
            files.push(p);
        }
    }
    let p = dir.join("disparity.pfm");
    uw_core::pfm::write_pfm(&p, &recon.disparity.disparity)?;
    files.push(p);
    let mut png = |name: &str, save: &dyn Fn(&Path) -> image::ImageResult<()>| -> Result<()> {
        let p = dir.join(name);
        save(&p).map_err(|source| Error::Image { path: p.clone(), source })?;
        files.push(p);
        Ok(())
    };
    png("disparity.png", &|p| colorize_disparity(&recon.disparity.disparity).save(p))?;
    let conf = &recon.disparity.confidence;
    png("confidence.png", &|p| {
        GrayImage::from_fn(conf.width(), conf.height(), |x, y| Luma([(255.0 * conf.get_pixel(x, y).0[0].clamp(0.0, 1.0)).round() as u8])).save(p)
    })?;
    png("rectified_left.png", &|p| recon.rectified_left.save(p))?;
    png("rectified_right.png", &|p| recon.rectified_right.save(p))?;
    if let Some(s) = summary {
        let p = dir.join("summary.json");
        let text = serde_json::to_string_pretty(s).map_err(|e| Error::Format { path: p.clone(), reason: e.to_string() })?;
        std::fs::write(&p, text + "\n").map_err(|source| Error::Io { path: p.clone(), source })?;
        files.push(p);
    }
    Ok(files)
}

/// A JSON record of a reconstruction (no arrays): matcher, range, sizes, stage timings, exact
/// triangulation figures.
pub fn summary_json(recon: &Reconstruction) -> serde_json::Value {
    let timings: serde_json::Map<String, serde_json::Value> = recon.timings.iter().map(|(k, v)| (k.clone(), serde_json::json!(v))).collect();
    serde_json::json!({
        "matcher": recon.matcher,
        "segmenter": recon.segmenter,
        "restorer": recon.restorer,
        "min_disparity": recon.disparity_range.0,
        "num_disparities": recon.disparity_range.1,
        "searched_min_disparity": recon.searched_range.0,
        "searched_num_disparities": recon.searched_range.1,
        "image_size": [recon.rectified_left.width(), recon.rectified_left.height()],
        "points": recon.cloud.len(),
        "mesh_triangles": recon.mesh.as_ref().map(|m| m.triangles.len()),
        "poisson_triangles": recon.poisson_mesh.as_ref().map(|m| m.triangles.len()),
        "exact_triangulation": recon.exact,
        "focal_px": recon.rectification.focal_px(),
        "baseline_m": recon.rectification.baseline_m,
        "calibration_depth_m": recon.calibration_depth_m,
        "stage_seconds": timings,
        "seconds": recon.seconds,
    })
}
