//! One view of the scene: the per-pixel renderer (sub-pixel samples with their times in the
//! exposure and lens points, shading, bubbles, vignetting, forward scatter, sensor) and the
//! camera scaled to the output size.

use super::lights::{Lights, view_bubbles};
use super::spec::SceneSpec;
use super::world::World;
use crate::render::{RayGrid, finish_sensor, gaussian_blur};
use image::{GrayImage, ImageBuffer, Luma, RgbImage};
use nalgebra::{Isometry3, Vector2};
use uw_core::camera::{CameraModel, Ray};
use uw_core::par::par_rows;
use uw_core::pfm::FloatImage;
use uw_core::refraction::Housing;
use uw_core::rng::Rng;

/// Scales a camera to `size` (see [`SceneSpec::size`]).
pub(super) fn resize_housing(h: &Housing, size: Option<(u32, u32)>) -> Housing {
    let Some((w, hh)) = size else { return *h };
    let mut cam = h.camera.scaled(w as f64 / h.camera.width as f64);
    cam.width = w;
    cam.cy += (hh as f64 - cam.height as f64) / 2.0;
    cam.height = hh;
    Housing { camera: cam, port: h.port }
}

fn to_rgb8(channels: [GrayImage; 3]) -> RgbImage {
    let (w, h) = channels[0].dimensions();
    let mut data = Vec::with_capacity(w as usize * h as usize * 3);
    for i in 0..(w * h) as usize {
        for c in &channels {
            data.push(c.as_raw()[i]);
        }
    }
    RgbImage::from_raw(w, h, data).expect("3 channels of w*h")
}

/// One rendered view: 8-bit RGB with and without pattern and bubbles, and the bubble coverage
/// (0..1 per pixel, before the optics and sensor).
pub(super) struct View {
    pub(super) full: RgbImage,
    pub(super) clean: RgbImage,
    pub(super) no_bubbles: Option<RgbImage>,
    pub(super) coverage: FloatImage,
}

/// Renders one view.
pub(super) fn render_view(
    cam: &Housing,
    left_from_cam: &Isometry3<f64>,
    world: &World,
    lights: &Lights<'_>,
    spec: &SceneSpec,
    view: u64,
) -> View {
    let grid = RayGrid::new(cam);
    let vb = view_bubbles(cam, left_from_cam, world, lights);
    let exposure_s = lights.bubbles.as_ref().map_or(0.0, |b| b.exposure_s);
    let has_bubbles = lights.bubbles.is_some();
    let (w, h) = cam.image_size();
    let s = spec.supersample as usize;
    let inv = 1.0 / s as f64;
    let mut buf = vec![[0f32; 10]; w as usize * h as usize];
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let half_diag2 = cx * cx + cy * cy;
    par_rows(&mut buf, w as usize, |y, row| {
        let mut rng =
            Rng::fork(spec.seed ^ 0x5CE7E, view.wrapping_mul(1 << 24).wrapping_add(y as u64));
        // Times and lens points come from their own stream, so that a render without bubbles
        // uses exactly the same sub-pixel jitter as before bubbles were moving.
        let mut trng =
            Rng::fork(spec.seed ^ 0x71AE, view.wrapping_mul(1 << 24).wrapping_add(y as u64));
        let mut scratch = Vec::new();
        let mut order: Vec<usize> = (0..s * s).collect();
        for (x, o) in row.iter_mut().enumerate() {
            let mut acc = [0.0f64; 10];
            let cands: &[u32] =
                vb.as_ref().map_or(&[], |v| v.tiles.at(Vector2::new(x as f64, y as f64)));
            if has_bubbles {
                // Stratified times, in an order shuffled against the sub-pixel positions.
                for i in (1..order.len()).rev() {
                    order.swap(i, trng.below(i as u64 + 1) as usize);
                }
            }
            for sy in 0..s {
                for sx in 0..s {
                    let (fx, fy) =
                        ((sx as f64 + rng.uniform()) * inv, (sy as f64 + rng.uniform()) * inv);
                    let ray_c = grid.ray(x as u32, y as u32, fx, fy).or_else(|| {
                        cam.backproject(Vector2::new(x as f64 - 0.5 + fx, y as f64 - 0.5 + fy))
                    });
                    let Some(rc) = ray_c else { continue };
                    let ray = Ray {
                        origin: left_from_cam.transform_point(&rc.origin.into()).coords,
                        dir: left_from_cam.transform_vector(&rc.dir),
                    };
                    // One time in the exposure per sample (the bubbles and their shadows move).
                    let tau = has_bubbles.then(|| {
                        exposure_s
                            * ((order[sy * s + sx] as f64 + trng.uniform()) / (s * s) as f64 - 0.5)
                    });
                    let (full, clean, free, t) = match world.intersect(&ray, f64::INFINITY) {
                        Some(hit) => {
                            let (f, c, fr) = lights.shade(world, &hit, tau);
                            (f, c, fr, hit.t)
                        }
                        None => {
                            let v = lights.veil(f64::INFINITY).map(|b| b + lights.background);
                            (v, v, v, f64::INFINITY)
                        }
                    };
                    let (full, cov) = match (tau, &vb) {
                        (Some(tau), Some(v)) if !cands.is_empty() => {
                            let (ux, uy) = loop {
                                let (a, b) = (trng.range(-1.0, 1.0), trng.range(-1.0, 1.0));
                                if a * a + b * b <= 1.0 {
                                    break (a, b);
                                }
                            };
                            lights.composite(
                                world,
                                v,
                                &ray,
                                t,
                                cands,
                                tau,
                                (ux, uy),
                                full,
                                &mut scratch,
                            )
                        }
                        _ => (full, 0.0),
                    };
                    for k in 0..3 {
                        acc[k] += full[k];
                        acc[k + 3] += clean[k];
                        acc[k + 6] += free[k];
                    }
                    acc[9] += cov;
                }
            }
            let vig = if spec.effects.vignetting > 0.0 {
                let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                1.0 - spec.effects.vignetting * (dx * dx + dy * dy) / half_diag2
            } else {
                1.0
            };
            let norm = vig / (s * s) as f64;
            for k in 0..9 {
                o[k] = (acc[k] * norm) as f32;
            }
            o[9] = (acc[9] / (s * s) as f64) as f32;
        }
    });
    let fs_sigma = spec.water.forward_scatter_sigma_px * w as f64 / 640.0;
    let finish = |offset: usize| -> RgbImage {
        let chans: [GrayImage; 3] = std::array::from_fn(|k| {
            let mut img: ImageBuffer<Luma<f32>, Vec<f32>> =
                ImageBuffer::from_raw(w, h, buf.iter().map(|p| p[offset + k]).collect())
                    .expect("w*h");
            if spec.water.forward_scatter > 0.0 && fs_sigma > 0.0 {
                let b = gaussian_blur(&img, fs_sigma);
                let f = spec.water.forward_scatter as f32;
                img.pixels_mut()
                    .zip(b.pixels())
                    .for_each(|(p, q)| p.0[0] = (1.0 - f) * p.0[0] + f * q.0[0]);
            }
            finish_sensor(img, &spec.effects, spec.seed, view * 3 + k as u64)
        });
        to_rgb8(chans)
    };
    let coverage = FloatImage::from_raw(w, h, buf.iter().map(|p| p[9]).collect()).expect("w*h");
    let no_bubbles = spec.also_without_bubbles.then(|| finish(6));
    View { full: finish(0), clean: finish(3), no_bubbles, coverage }
}

/// Coverage (0..1) as an 8-bit image.
pub(super) fn coverage_u8(c: &FloatImage) -> GrayImage {
    GrayImage::from_raw(
        c.width(),
        c.height(),
        c.as_raw().iter().map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect(),
    )
    .expect("w*h")
}
