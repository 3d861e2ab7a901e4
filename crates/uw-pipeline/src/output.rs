//! The write stage: every output of a reconstruction in standard formats, and its JSON record.

use crate::reconstruct::Reconstruction;
use image::{GrayImage, Luma, Rgb, RgbImage};
use std::path::{Path, PathBuf};
use uw_core::error::{Error, Result};
use uw_core::export::ply::{encode_ply_cloud, encode_ply_mesh};
use uw_core::export::{GlbOptions, PlyOptions, encode_glb, encode_png, write_obj_with_png};
use uw_core::pfm::FloatImage;

/// Colour map for disparity images (Google's Turbo, polynomial approximation), `t` in `[0, 1]`.
fn turbo(t: f64) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    let r = 0.13572138
        + t * (4.61539260
            + t * (-42.66032258 + t * (132.13108234 + t * (-152.94239396 + t * 59.28637943))));
    let g = 0.09140261
        + t * (2.19418839
            + t * (4.84296658 + t * (-14.18503333 + t * (4.27729857 + t * 2.82956604))));
    let b = 0.10667330
        + t * (12.64194608
            + t * (-60.58204836 + t * (110.36276771 + t * (-89.90310912 + t * 27.34824973))));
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

/// `shape.png` of a reconstruction ([`uw_core::render::shape_sheet`]): its 2.5-D mesh (or,
/// without one, the Poisson mesh) shaded from the front, from 35° to the side and from above at
/// one scale with a millimetre scale bar; without a mesh, the cloud as splats shaded by its
/// normals. Shading turns every normal towards the viewer, so it does not depend on the
/// orientation of stored normals or triangles. `None` for an empty cloud and no mesh.
pub fn shape_picture(recon: &Reconstruction) -> Result<Option<RgbImage>> {
    use uw_core::render::{SheetOptions, Splats, shape_sheet, shape_sheet_points};
    let opts = SheetOptions::default();
    let title = |kind: &str, n: usize, unit: &str| {
        format!(
            "{}: {kind} of {n} {unit}, {} points; orthographic, one scale",
            recon.matcher,
            recon.cloud.len()
        )
    };
    let grid = recon.mesh.as_ref().filter(|m| !m.triangles.is_empty());
    let poisson = recon.poisson_mesh.as_ref().filter(|m| !m.triangles.is_empty());
    match (grid, poisson) {
        (Some(m), _) => {
            Ok(Some(shape_sheet(m, &title("mesh", m.triangles.len(), "triangles"), &opts)?))
        }
        (None, Some(m)) => {
            Ok(Some(shape_sheet(m, &title("Poisson mesh", m.triangles.len(), "triangles"), &opts)?))
        }
        (None, None) if recon.cloud.is_empty() => Ok(None),
        (None, None) => {
            let splats = Splats {
                positions: &recon.cloud.positions,
                colors: None,
                normals: recon.cloud.normals.as_deref(),
                radius_px: 1,
            };
            let t = title("cloud", recon.cloud.len(), "splats");
            Ok(Some(shape_sheet_points(&splats, &t, &opts)?))
        }
    }
}

/// Writes the outputs of a reconstruction into `dir` (created if needed) and returns the paths:
/// `cloud.ply` (binary, colours + normals), `mesh.ply`, `mesh.obj` + `mesh.mtl` + `mesh.png`
/// (texture: [`Reconstruction::texture`]), `mesh.glb` (textured, glTF axes), `poisson.ply` /
/// `poisson.glb` (with Poisson), `disparity.pfm`, `disparity.png` (colour-mapped),
/// `confidence.png`, `rectified_left.png`, `rectified_right.png`, `shape.png` (the shape from
/// three sides: [`shape_picture`]; not for an empty reconstruction), and `summary.json` when a
/// summary is given.
///
/// Both threads work throughout: the PNGs are encoded in parallel (the texture once, and not
/// at all when it is the rectified left image, for `mesh.png` and both GLBs) while `shape.png`
/// is drawn, then the files are written in parallel, each encoder itself parallel over its
/// records.
pub fn write_outputs(
    recon: &Reconstruction,
    dir: &Path,
    summary: Option<&serde_json::Value>,
) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Io { path: dir.into(), source })?;
    let conf = &recon.disparity.confidence;
    let textured = recon.mesh.is_some()
        || recon.poisson_mesh.as_ref().is_some_and(|m| !m.positions.is_empty());
    let texture_is_left = recon.texture == recon.rectified_left;
    // The PNGs: 0 disparity, 1 confidence, 2 rectified left, 3 rectified right, 4 the texture
    // (when it is needed and is not the rectified left image).
    let jobs: Vec<usize> = (0..4).chain((textured && !texture_is_left).then_some(4)).collect();
    let (pngs, shape) = uw_core::par::join(
        || {
            uw_core::par::par_map(&jobs, |&j| match j {
                0 => encode_png(&colorize_disparity(&recon.disparity.disparity)),
                1 => encode_png(&GrayImage::from_fn(conf.width(), conf.height(), |x, y| {
                    Luma([(255.0 * conf.get_pixel(x, y).0[0].clamp(0.0, 1.0)).round() as u8])
                })),
                2 => encode_png(&recon.rectified_left),
                3 => encode_png(&recon.rectified_right),
                _ => encode_png(&recon.texture),
            })
        },
        || shape_picture(recon)?.map(|img| encode_png(&img)).transpose(),
    );
    let pngs = pngs.into_iter().collect::<Result<Vec<_>>>()?;
    let shape = shape?;
    let texture_png: &[u8] = pngs.get(4).unwrap_or(&pngs[2]);

    let ply = PlyOptions::default();
    let write = |name: &str, bytes: &[u8]| -> Result<Vec<PathBuf>> {
        let p = dir.join(name);
        std::fs::write(&p, bytes).map_err(|source| Error::Io { path: p.clone(), source })?;
        Ok(vec![p])
    };
    let glb = GlbOptions {
        texture: Some(&recon.texture),
        texture_png: Some(texture_png),
        ..Default::default()
    };
    // Each file (group), in the order the paths are returned; written in parallel.
    let jobs: Vec<usize> = (0..9).collect();
    let files = uw_core::par::par_map(&jobs, |&j| match j {
        0 => write("cloud.ply", &encode_ply_cloud(&recon.cloud, &ply)?),
        1 => match &recon.mesh {
            Some(mesh) => {
                let mut f = write("mesh.ply", &encode_ply_mesh(mesh, &ply)?)?;
                f.extend(write_obj_with_png(dir.join("mesh.obj"), mesh, Some(texture_png))?);
                f.extend(write("mesh.glb", &encode_glb(mesh, &glb)?)?);
                Ok(f)
            }
            None => Ok(Vec::new()),
        },
        2 => match &recon.poisson_mesh {
            Some(mesh) => {
                let mut f = write("poisson.ply", &encode_ply_mesh(mesh, &ply)?)?;
                if !mesh.positions.is_empty() {
                    f.extend(write("poisson.glb", &encode_glb(mesh, &glb)?)?);
                }
                Ok(f)
            }
            None => Ok(Vec::new()),
        },
        3 => {
            let p = dir.join("disparity.pfm");
            uw_core::pfm::write_pfm(&p, &recon.disparity.disparity)?;
            Ok(vec![p])
        }
        4 => write("disparity.png", &pngs[0]),
        5 => write("confidence.png", &pngs[1]),
        6 => write("rectified_left.png", &pngs[2]),
        7 => write("rectified_right.png", &pngs[3]),
        _ => match &shape {
            Some(png) => write("shape.png", png),
            None => Ok(Vec::new()),
        },
    });
    let mut files = files.into_iter().collect::<Result<Vec<_>>>()?.concat();
    if let Some(s) = summary {
        let p = dir.join("summary.json");
        let text = serde_json::to_string_pretty(s)
            .map_err(|e| Error::Format { path: p.clone(), reason: e.to_string() })?;
        std::fs::write(&p, text + "\n").map_err(|source| Error::Io { path: p.clone(), source })?;
        files.push(p);
    }
    Ok(files)
}

/// A JSON record of a reconstruction (no arrays): `mask` (where this pair's masks came from:
/// `given`, `unet` or `none`), `texture` (`recovered` or `raw`), `config` (the pipeline's
/// [`crate::Config`], when it was built from one), matcher (and for the learned ones `model`,
/// `backend`, `backend_requested`, `aggregate`), segmenter and restorer (with their `model`,
/// `backend`, ... under `segmenter_details` / `restorer_details`), `mask_iou` (mask used
/// against the true mask, `null` without either), range, sizes, stage timings (`segment`,
/// `texture` when they ran), exact triangulation figures.
pub fn summary_json(recon: &Reconstruction) -> serde_json::Value {
    let timings: serde_json::Map<String, serde_json::Value> =
        recon.timings.iter().map(|(k, v)| (k.clone(), serde_json::json!(v))).collect();
    let mut s = serde_json::json!({
        "matcher": recon.matcher,
        "segmenter": recon.segmenter,
        "restorer": recon.restorer,
        "eraser": recon.eraser,
        "mask": recon.masks_from.name(),
        "texture": if recon.restorer.is_some() { "recovered" } else { "raw" },
        "segmenter_details": recon.segmenter_details,
        "restorer_details": recon.restorer_details,
        "mask_iou": recon.mask_iou,
        "min_disparity": recon.disparity_range.0,
        "num_disparities": recon.disparity_range.1,
        "searched_min_disparity": recon.searched_range.0,
        "searched_num_disparities": recon.searched_range.1,
        "image_size": [recon.rectified_left.width(), recon.rectified_left.height()],
        "points": recon.cloud.len(),
        "mesh_triangles": recon.mesh.as_ref().map(|m| m.triangles.len()),
        "poisson_triangles": recon.poisson_mesh.as_ref().map(|m| m.triangles.len()),
        "triangulation": if recon.exact.is_some() { "exact" } else { "approximate" },
        "exact_triangulation": recon.exact,
        "refine": recon.refine,
        "focal_px": recon.rectification.focal_px(),
        "baseline_m": recon.rectification.baseline_m,
        "calibration_depth_m": recon.calibration_depth_m,
        "stage_seconds": timings,
        "seconds": recon.seconds,
    });
    if let Some(c) = &recon.config {
        s["config"] = serde_json::to_value(c.as_ref()).expect("a Config serialises");
    }
    if let Some(d) = recon.matcher_details.as_object() {
        for (k, v) in d {
            if k != "matcher" {
                s[k.as_str()] = v.clone();
            }
        }
    }
    s
}
