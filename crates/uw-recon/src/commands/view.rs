//! `uw-recon view`: one frame of a result recording as a picture.
//!
//! `uw-recon view result.mcap --frame 10 --out frame.png` draws, side by side, the rectified
//! left image (`/rectified/left`), the disparity (`/disparity`, Turbo colour map, near = red)
//! and the point cloud (`/cloud`) seen from 35° to the side (orthographic, depth-sorted
//! splats in the points' colours) of the `--frame`-th pair in the recording.

use crate::plot::label;
use anyhow::{Context, Result, bail};
use foxglove::messages::{PointCloud, RawImage};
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
}

/// Runs the subcommand.
pub fn run(a: Args) -> Result<()> {
    let mut left: Option<(u64, RgbImage)> = None;
    let mut disp: Option<uw_core::pfm::FloatImage> = None;
    let mut cloud: Option<Vec<([f32; 3], [u8; 3])>> = None;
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
