//! `uw-recon view`: one frame of a result recording as a picture.
//!
//! `uw-recon view result.mcap --frame 10 --out frame.png` draws, side by side, the rectified
//! left image (`/rectified/left`), the disparity (`/disparity`, Turbo colour map, near = red)
//! and the point cloud (`/cloud`) seen from 35° to the side (orthographic, depth-sorted
//! splats in the points' colours) of the `--frame`-th pair in the recording.
//!
//! `--mode shape` draws that pair's shape instead, as `reconstruct` writes `shape.png`
//! (`uw_core::render::shape_sheet`): the recorded mesh (`/mesh`, decimated by the recording's
//! `--mesh-step`) shaded by its normals from the front, from 35° to the side and from above at
//! one scale with a millimetre scale bar; without a mesh, the cloud as splats (normals by PCA).

use crate::plot::label;
use anyhow::{Context, Result, bail};
use foxglove::messages::{PointCloud, RawImage, SceneUpdate};
use image::{Rgb, RgbImage};
use std::path::PathBuf;
use uw_capture::msgs::{self, Decoded, ImageLimits};
use uw_capture::reader::{Item, ReadOptions, RecordingReader};

/// Arguments of `uw-recon view`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A recording written by `uw-recon process` or `serve`.
    pub input: PathBuf,
    /// Which pair (0: the first in the recording).
    #[arg(long, default_value_t = 0)]
    pub frame: usize,
    /// Output PNG.
    #[arg(long)]
    pub out: PathBuf,
    /// What to draw: overview (rectified left, disparity, cloud) or shape (the mesh shaded from
    /// three sides with a mm scale bar, as shape.png).
    #[arg(long, value_enum, default_value_t = Mode::Overview)]
    pub mode: Mode,
}

/// What `uw-recon view` draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    /// Rectified left image, disparity and cloud side by side.
    Overview,
    /// The shape from the front, 35° to the side and above (the recorded mesh, else the cloud).
    Shape,
}

/// Runs the subcommand.
pub fn run(a: Args) -> Result<()> {
    let mut left: Option<(u64, RgbImage)> = None;
    let mut disp: Option<uw_core::pfm::FloatImage> = None;
    let mut cloud: Option<Vec<([f32; 3], [u8; 3])>> = None;
    let mut mesh: Option<uw_core::mesh::TriMesh> = None;
    let mut seen = 0usize;
    let mut r = RecordingReader::open(&a.input, ReadOptions::default())
        .with_context(|| a.input.display().to_string())?;
    let lim = ImageLimits::default();
    for item in r.by_ref() {
        let Item::Message(m) = item else { continue };
        let what = m.describe();
        match m.channel.topic.as_str() {
            "/rectified/left" => {
                if seen == a.frame + 1 {
                    break;
                }
                seen += 1;
                if seen == a.frame + 1 {
                    let img = msgs::decode_raw_image(
                        &msgs::decode::<RawImage>(&m.data, &what)?,
                        &lim,
                        &what,
                    )?
                    .into_rgb(&what)?;
                    left = Some((m.log_time, img));
                }
            }
            "/disparity" if left.as_ref().is_some_and(|l| l.0 == m.log_time) => {
                if let Decoded::Float(f) =
                    msgs::decode_raw_image(&msgs::decode::<RawImage>(&m.data, &what)?, &lim, &what)?
                {
                    disp = Some(f);
                }
            }
            "/cloud" if left.as_ref().is_some_and(|l| l.0 == m.log_time) => {
                cloud =
                    Some(msgs::cloud_points(&msgs::decode::<PointCloud>(&m.data, &what)?, &what)?);
            }
            "/mesh"
                if a.mode == Mode::Shape && left.as_ref().is_some_and(|l| l.0 == m.log_time) =>
            {
                mesh = Some(msgs::mesh_from_scene_update(
                    &msgs::decode::<SceneUpdate>(&m.data, &what)?,
                    &what,
                )?);
            }
            _ => {}
        }
    }
    let (Some((stamp, left)), Some(disp), Some(cloud)) = (left, disp, cloud) else {
        bail!(
            "{}: no pair {} with /rectified/left, /disparity and /cloud (the recording has {seen} pairs)",
            a.input.display(),
            a.frame
        );
    };
    if a.mode == Mode::Shape {
        return draw_shape(&a, mesh.as_ref(), &cloud);
    }
    let (w, h) = left.dimensions();
    let colour = uw_pipeline::colorize_disparity(&disp);
    let view = render_cloud(&cloud, w, h);
    let top = 22u32;
    let mut out = RgbImage::from_pixel(3 * w + 20, h + top, Rgb([255, 255, 255]));
    for (i, img) in [&left, &colour, &view].into_iter().enumerate() {
        image::imageops::replace(&mut out, img, (i as u32 * (w + 10)) as i64, top as i64);
    }
    let s = if w >= 480 { 2 } else { 1 };
    let black = Rgb([20, 20, 20]);
    label(
        &mut out,
        4,
        4,
        &format!("rectified left (pair {}, t = {:.3} s)", a.frame, stamp as f64 / 1e9 % 1000.0),
        s,
        black,
    );
    label(&mut out, (w + 14) as i64, 4, "disparity (near = red)", s, black);
    label(
        &mut out,
        (2 * w + 24) as i64,
        4,
        &format!("cloud, {} points, 35 deg to the side", cloud.len()),
        s,
        black,
    );
    out.save(&a.out).with_context(|| format!("cannot write {}", a.out.display()))?;
    println!("{}", a.out.display());
    Ok(())
}

/// `--mode shape`: the recorded mesh (or, without one, the cloud) from three sides.
fn draw_shape(
    a: &Args,
    mesh: Option<&uw_core::mesh::TriMesh>,
    cloud: &[([f32; 3], [u8; 3])],
) -> Result<()> {
    use uw_core::render::{SheetOptions, Splats, shape_sheet, shape_sheet_points};
    let opts = SheetOptions::default();
    let img = match mesh.filter(|m| !m.triangles.is_empty()) {
        Some(m) => shape_sheet(
            m,
            &format!("pair {}: recorded mesh of {} triangles", a.frame, m.triangles.len()),
            &opts,
        )?,
        None if cloud.is_empty() => bail!(
            "{}: pair {} has neither a /mesh nor a non-empty /cloud to draw",
            a.input.display(),
            a.frame
        ),
        None => {
            let pos: Vec<nalgebra::Vector3<f64>> = cloud
                .iter()
                .map(|(p, _)| nalgebra::Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64))
                .collect();
            // The recording carries no normals: PCA over 12 neighbours (their sign is unused).
            let normals = (pos.len() >= 12)
                .then(|| uw_core::cloud::estimate_normals(&pos, 12, &nalgebra::Vector3::zeros()))
                .transpose()?;
            let splats =
                Splats { positions: &pos, colors: None, normals: normals.as_deref(), radius_px: 1 };
            shape_sheet_points(
                &splats,
                &format!("pair {}: cloud of {} points (no /mesh recorded)", a.frame, pos.len()),
                &opts,
            )?
        }
    };
    img.save(&a.out).with_context(|| format!("cannot write {}", a.out.display()))?;
    println!("{}", a.out.display());
    Ok(())
}

/// The cloud seen from 35° to the side of the camera, around its centroid: orthographic
/// projection scaled to fit `w x h`, far points drawn first (2-pixel splats).
fn render_cloud(pts: &[([f32; 3], [u8; 3])], w: u32, h: u32) -> RgbImage {
    let mut img = RgbImage::from_pixel(w, h, Rgb([235, 238, 242]));
    if pts.is_empty() {
        return img;
    }
    let n = pts.len() as f64;
    let c = pts.iter().fold([0.0f64; 3], |a, (p, _)| {
        [a[0] + p[0] as f64 / n, a[1] + p[1] as f64 / n, a[2] + p[2] as f64 / n]
    });
    let (sa, ca) = 35f64.to_radians().sin_cos();
    // Rotate about the vertical (y) axis through the centroid; x right, y down on screen.
    let mut v: Vec<(f64, f64, f64, [u8; 3])> = pts
        .iter()
        .map(|(p, col)| {
            let (x, y, z) = (p[0] as f64 - c[0], p[1] as f64 - c[1], p[2] as f64 - c[2]);
            (ca * x - sa * z, y, sa * x + ca * z, *col)
        })
        .collect();
    let ext = v.iter().fold(1e-6f64, |m, p| m.max(p.0.abs()).max(p.1.abs()));
    let scale = 0.45 * (w.min(h) as f64) / ext;
    v.sort_by(|a, b| b.2.total_cmp(&a.2));
    for (x, y, _, col) in v {
        let (px, py) = ((w as f64 / 2.0 + scale * x) as i64, (h as f64 / 2.0 + scale * y) as i64);
        for dy in 0..2 {
            for dx in 0..2 {
                let (qx, qy) = (px + dx, py + dy);
                if qx >= 0 && qy >= 0 && (qx as u32) < w && (qy as u32) < h {
                    img.put_pixel(qx as u32, qy as u32, Rgb(col));
                }
            }
        }
    }
    img
}
