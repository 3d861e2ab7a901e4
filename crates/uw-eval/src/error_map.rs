//! Pictures of error: the signed distance of every reconstructed pixel to the true surface, on
//! the rectified left view (`error.png`), with its histogram and statistics.
//!
//! # Sign convention
//!
//! The distance of a point `p` to the surface is the exact point-to-triangle distance to its
//! closest point `q` (the BVH of [`uw_core::geometry::bvh`], as ICP uses). Its sign says on which
//! side of the surface `p` lies **as seen from the camera**:
//!
//! `e = sign((p − q) · (q − o)) · |p − q|`, `o` the left camera's centre (the origin of the raw
//! left camera frame, where clouds and truth meshes live).
//!
//! **Positive: the point is behind the true surface (farther from the camera); negative: in
//! front of it (nearer).** The sign comes from the viewing direction, never from the mesh's
//! normals or winding, so a truth mesh that is inside out gives the same map. The cloud is taken
//! as reconstructed (no ICP): the map shows the whole error, including the part a rigid
//! misplacement contributes (a calibration bias, the approximate triangulation's depth bias).
//!
//! # The picture
//!
//! [`error_picture`]: the map at the rectified left image's pixels in a diverging colour map
//! symmetric about 0 ([`diverging`]: ColorBrewer's RdBu, blue = in front, white = on the
//! surface, red = behind; values beyond the scale saturate), grey ([`NOT_RECONSTRUCTED`]) where
//! no point was reconstructed, a colour bar in mm, and the histogram of the errors (bins coloured
//! like the map) with the mean, the median and the 95th percentile of |e| drawn and printed.
//! The scale is `±S` with `S` the smallest 1, 2 or 5 × 10ᵏ mm at least 1.25 × the 95th
//! percentile of |e| (or given).

use image::{Rgb, RgbImage};
use nalgebra::Vector3;
use rayon::prelude::*;
use serde::Serialize;
use std::path::Path;
use uw_core::error::{Error, Result};
use uw_core::geometry::bvh::Bvh;
use uw_core::mesh::TriMesh;
use uw_core::plot::{LinePlot, PALETTE, SeriesStyle, TEXT, WHITE, label, label_width, rect};
use uw_pipeline::Reconstruction;

/// Colour of pixels where nothing was reconstructed.
pub const NOT_RECONSTRUCTED: Rgb<u8> = Rgb([128, 128, 128]);

/// ColorBrewer RdBu (11 classes; Brewer, colorbrewer2.org), from -1 (dark blue) to +1 (dark
/// red).
const RDBU: [[u8; 3]; 11] = [
    [5, 48, 97],
    [33, 102, 172],
    [67, 147, 195],
    [146, 197, 222],
    [209, 229, 240],
    [247, 247, 247],
    [253, 219, 199],
    [244, 165, 130],
    [214, 96, 77],
    [178, 24, 43],
    [103, 0, 31],
];

/// The diverging colour of `t` in `[-1, 1]` (clamped; NaN is [`NOT_RECONSTRUCTED`]): RdBu
/// interpolated linearly between its 11 classes, blue for negative, white at 0, red for
/// positive.
pub fn diverging(t: f64) -> Rgb<u8> {
    if t.is_nan() {
        return NOT_RECONSTRUCTED;
    }
    let x = (t.clamp(-1.0, 1.0) + 1.0) * 5.0; // 0 ..= 10
    let i = (x.floor() as usize).min(9);
    let f = x - i as f64;
    let (a, b) = (RDBU[i], RDBU[i + 1]);
    Rgb(std::array::from_fn(|k| (a[k] as f64 + f * (b[k] as f64 - a[k] as f64)).round() as u8))
}

/// Statistics of the signed errors, millimetres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorStats {
    /// Points with an error.
    pub points: usize,
    /// Mean signed error (positive: behind the true surface).
    pub mean_mm: f64,
    /// Median signed error.
    pub median_mm: f64,
    /// 95th percentile of |error|.
    pub p95_abs_mm: f64,
    /// Root mean square error (no ICP, no trimming).
    pub rmse_mm: f64,
}

/// Signed errors at the pixels of the rectified left view.
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorMap {
    /// Width of the view, pixels.
    pub width: u32,
    /// Height of the view, pixels.
    pub height: u32,
    /// Signed error per pixel (row-major), mm; NaN where nothing was reconstructed.
    pub error_mm: Vec<f32>,
    /// Their statistics.
    pub stats: ErrorStats,
}

/// Signed distances (metres) of `points` to the surface of `truth`, seen from `viewpoint`
/// (module docs: positive behind the surface). Deterministic on any number of threads (fixed
/// chunks; within a chunk each point's closest triangle seeds the next point's search).
pub fn signed_distances_m(
    points: &[Vector3<f64>],
    truth: &TriMesh,
    viewpoint: &Vector3<f64>,
) -> Result<Vec<f64>> {
    truth.validate()?;
    if truth.triangles.is_empty() {
        return Err(Error::invalid("truth mesh", "has no triangles; nothing to measure against"));
    }
    if let Some(i) = points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(Error::invalid(
            "points",
            format!("point {i} is not finite ({:?}); drop invalid points first", points[i]),
        ));
    }
    let bvh = Bvh::new(truth);
    const CHUNK: usize = 1024;
    let mut out = vec![0.0; points.len()];
    out.par_chunks_mut(CHUNK).zip(points.par_chunks(CHUNK)).for_each(|(out, pts)| {
        let mut hint = None;
        for (o, p) in out.iter_mut().zip(pts) {
            let c = bvh.closest_point(p, f64::INFINITY, hint).expect("a mesh with triangles");
            hint = Some(c.triangle);
            let d = c.dist2.sqrt();
            *o = if (p - c.point).dot(&(c.point - viewpoint)) < 0.0 { -d } else { d };
        }
    });
    Ok(out)
}

/// Statistics of signed errors (mm); `None` without errors.
pub fn error_stats(errors_mm: &[f64]) -> Option<ErrorStats> {
    if errors_mm.is_empty() {
        return None;
    }
    let n = errors_mm.len();
    let mean = errors_mm.iter().sum::<f64>() / n as f64;
    let rmse = (errors_mm.iter().map(|e| e * e).sum::<f64>() / n as f64).sqrt();
    let mut s = errors_mm.to_vec();
    s.sort_by(f64::total_cmp);
    let median = if n % 2 == 1 { s[n / 2] } else { 0.5 * (s[n / 2 - 1] + s[n / 2]) };
    let mut a: Vec<f64> = errors_mm.iter().map(|e| e.abs()).collect();
    a.sort_by(f64::total_cmp);
    // Nearest rank: the smallest value with at least 95 % of the values at or below it.
    let p95 = a[((0.95 * n as f64).ceil() as usize).clamp(1, n) - 1];
    Some(ErrorStats { points: n, mean_mm: mean, median_mm: median, p95_abs_mm: p95, rmse_mm: rmse })
}

/// The error map of `points` (raw left camera frame, metres) reconstructed at the rectified
/// left `pixels` of a `size` view, against `truth` (same frame), seen from `viewpoint`.
/// Fails when the lengths differ, a pixel is outside the view, there are no points, or the
/// truth has no triangles.
pub fn error_map(
    points: &[Vector3<f64>],
    pixels: &[[u32; 2]],
    size: (u32, u32),
    truth: &TriMesh,
    viewpoint: &Vector3<f64>,
) -> Result<ErrorMap> {
    let (w, h) = size;
    if points.len() != pixels.len() {
        return Err(Error::Mismatch(format!(
            "{} points but {} pixels; give each point its rectified left pixel",
            points.len(),
            pixels.len()
        )));
    }
    if points.is_empty() {
        return Err(Error::invalid("points", "nothing was reconstructed; no error map to draw"));
    }
    if let Some(k) = pixels.iter().position(|p| p[0] >= w || p[1] >= h) {
        return Err(Error::invalid(
            "pixels",
            format!("pixel {k} {:?} is outside the {w}x{h} view", pixels[k]),
        ));
    }
    let d = signed_distances_m(points, truth, viewpoint)?;
    let mm: Vec<f64> = d.iter().map(|e| e * 1e3).collect();
    let mut error_mm = vec![f32::NAN; w as usize * h as usize];
    for (p, e) in pixels.iter().zip(&mm) {
        error_mm[p[1] as usize * w as usize + p[0] as usize] = *e as f32;
    }
    let stats = error_stats(&mm).expect("points is not empty");
    Ok(ErrorMap { width: w, height: h, error_mm, stats })
}

/// [`error_map`] of a reconstruction's cloud at its pixels ([`Reconstruction::pixels`]) on its
/// rectified left view, against the truth mesh (raw left camera frame), seen from the left
/// camera's centre.
pub fn reconstruction_error_map(recon: &Reconstruction, truth: &TriMesh) -> Result<ErrorMap> {
    error_map(
        &recon.cloud.positions,
        &recon.pixels,
        recon.rectified_left.dimensions(),
        truth,
        &Vector3::zeros(),
    )
}

/// The colour scale's half-range for `stats`: the smallest 1, 2 or 5 × 10ᵏ mm at least 1.25 ×
/// the 95th percentile of |e| (at least 0.01 mm).
pub fn auto_scale_mm(stats: &ErrorStats) -> f64 {
    let raw = (1.25 * stats.p95_abs_mm).max(0.01);
    let p = 10f64.powf(raw.log10().floor());
    let m = raw / p;
    let k = if m <= 1.0 + 1e-12 {
        1.0
    } else if m <= 2.0 + 1e-12 {
        2.0
    } else if m <= 5.0 + 1e-12 {
        5.0
    } else {
        10.0
    };
    k * p
}

/// `error.png`, and where its map lies in it.
#[derive(Debug, Clone)]
pub struct ErrorPicture {
    /// The picture.
    pub image: RgbImage,
    /// Top-left corner of the map in the picture: the map's pixel `(x, y)` is the picture's
    /// `(x + origin.0, y + origin.1)`.
    pub map_origin: (u32, u32),
    /// The colour scale: `±scale_mm` are the ends of the map.
    pub scale_mm: f64,
}

/// The map alone in [`diverging`] colours (`±scale_mm` the ends), grey where NaN.
pub fn colorize(map: &ErrorMap, scale_mm: f64) -> RgbImage {
    RgbImage::from_fn(map.width, map.height, |x, y| {
        let e = map.error_mm[(y * map.width + x) as usize];
        diverging(e as f64 / scale_mm)
    })
}

/// Text scale of the pictures' labels for a view `w` pixels wide.
fn text_scale(w: u32) -> u32 {
    if w >= 480 { 2 } else { 1 }
}

/// A vertical colour bar `bar_w × bar_h` for `±scale_mm`, with ticks at ±S, ±S/2, 0 labelled
/// in mm to its right; drawn with its top-left at `(x, y)`.
fn draw_colour_bar(
    img: &mut RgbImage,
    x: i64,
    y: i64,
    bar_w: i64,
    bar_h: i64,
    scale_mm: f64,
    s: u32,
) {
    for r in 0..bar_h {
        // Top = +S (behind, red), bottom = -S.
        let t = 1.0 - 2.0 * r as f64 / (bar_h - 1).max(1) as f64;
        rect(img, x, y + r, x + bar_w - 1, y + r, diverging(t));
    }
    let ink = Rgb([40, 40, 40]);
    for (x0, y0, x1, y1) in [
        (x - 1, y - 1, x + bar_w, y - 1),
        (x - 1, y + bar_h, x + bar_w, y + bar_h),
        (x - 1, y - 1, x - 1, y + bar_h),
        (x + bar_w, y - 1, x + bar_w, y + bar_h),
    ] {
        rect(img, x0, y0, x1, y1, ink);
    }
    let decimals = if scale_mm >= 2.0 {
        0
    } else if scale_mm >= 0.2 {
        1
    } else {
        2
    };
    for k in [-2i32, -1, 0, 1, 2] {
        let v = scale_mm * k as f64 / 2.0;
        let r = ((1.0 - k as f64 / 2.0) / 2.0 * (bar_h - 1) as f64).round() as i64;
        rect(img, x + bar_w, y + r, x + bar_w + 4, y + r, ink);
        let text = if k == 0 { "0".to_string() } else { format!("{v:+.decimals$}") };
        label(img, x + bar_w + 7, y + r - 7 * s as i64 / 2, &text, s, TEXT);
    }
    label(img, x, y + bar_h + 6, "mm", s, TEXT);
}

/// `error.png` (module docs): the map with its colour bar beside the histogram. `scale_mm`
/// fixes the colour scale (default [`auto_scale_mm`]); `title` heads the picture.
pub fn error_picture(map: &ErrorMap, scale_mm: Option<f64>, title: &str) -> Result<ErrorPicture> {
    let scale = scale_mm.unwrap_or_else(|| auto_scale_mm(&map.stats));
    if !(scale.is_finite() && scale > 0.0) {
        return Err(Error::invalid("scale_mm", format!("{scale} must be finite and > 0")));
    }
    let (w, h) = (map.width, map.height);
    let s = text_scale(w);
    let line = 11 * s;
    let head = 3 * line + 6;
    let bar_room = 40 + 8 * 6 * s; // bar + tick labels like "+0.5"
    let hist_w = w.max(480);
    let hist_h = h.max(360);
    let (pw, ph) = (w + bar_room + hist_w + 16, head + hist_h.max(h + 2 * line + 8));
    let mut img = RgbImage::from_pixel(pw, ph, WHITE);
    label(&mut img, 6, 4, title, s, TEXT);
    label(
        &mut img,
        6,
        4 + line as i64,
        "signed distance to the true surface, mm (as reconstructed, no ICP)",
        s,
        TEXT,
    );
    label(
        &mut img,
        6,
        4 + 2 * line as i64,
        "red +: behind it (farther from the camera)  blue -: in front  grey: not reconstructed",
        s,
        TEXT,
    );
    let origin = (4u32, head);
    image::imageops::replace(&mut img, &colorize(map, scale), origin.0 as i64, origin.1 as i64);
    let bar_h = (h as i64 * 3 / 4).max(40);
    draw_colour_bar(
        &mut img,
        (origin.0 + w + 14) as i64,
        (head + (h - bar_h as u32) / 2) as i64,
        20,
        bar_h,
        scale,
        s,
    );
    let hist = histogram(map, scale, hist_w, hist_h)?;
    image::imageops::replace(&mut img, &hist, (w + bar_room + 12) as i64, head as i64);
    Ok(ErrorPicture { image: img, map_origin: origin, scale_mm: scale })
}

/// The histogram of the errors over `±scale_mm` (41 bins coloured like the map; errors beyond
/// the scale counted in the end bins), share of points in %, with the mean, median and ±95th
/// percentile of |e| as vertical lines named with their values.
fn histogram(map: &ErrorMap, scale_mm: f64, w: u32, h: u32) -> Result<RgbImage> {
    const BINS: usize = 41;
    let bw = 2.0 * scale_mm / BINS as f64;
    let mut counts = [0usize; BINS];
    let mut n = 0usize;
    for e in map.error_mm.iter().filter(|e| e.is_finite()) {
        let k = (((*e as f64) + scale_mm) / bw).floor().clamp(0.0, (BINS - 1) as f64) as usize;
        counts[k] += 1;
        n += 1;
    }
    let share: Vec<f64> = counts.iter().map(|c| 100.0 * *c as f64 / n.max(1) as f64).collect();
    let top = share.iter().fold(0.0f64, |a, b| a.max(*b)).max(1e-3) * 1.45;
    let st = &map.stats;
    let mut p = LinePlot::new(format!("{} points, RMSE {:.3} mm", st.points, st.rmse_mm))
        .size(w, h)
        .x_label(format!("signed error (mm); beyond +-{scale_mm} in the end bins"))
        .y_label("share of points (%)")
        .x_range(-scale_mm, scale_mm)
        .y_range(0.0, top);
    for (k, v) in share.iter().enumerate() {
        let x = -scale_mm + (k as f64 + 0.5) * bw;
        p = p.series("", &[x], &[*v], SeriesStyle::bars(bw).color(diverging(x / scale_mm)));
    }
    let vline = |p: LinePlot, name: String, x: f64, c: Rgb<u8>| {
        p.series(name, &[x, x], &[0.0, top], SeriesStyle::line().color(c))
    };
    let clamp = |x: f64| x.clamp(-scale_mm, scale_mm);
    p = vline(p, format!("mean {:+.3} mm", st.mean_mm), clamp(st.mean_mm), PALETTE[6]);
    p = vline(p, format!("median {:+.3} mm", st.median_mm), clamp(st.median_mm), PALETTE[5]);
    p = vline(
        p,
        format!("95 % within +-{:.3} mm", st.p95_abs_mm),
        clamp(st.p95_abs_mm),
        PALETTE[2],
    );
    p = vline(p, String::new(), clamp(-st.p95_abs_mm), PALETTE[2]);
    p.render()
}

/// `error.png` of a reconstruction against its truth mesh, written to `path`; returns the
/// statistics (for the summary) and the map. This is the one function `reconstruct`, `demo`,
/// `suite` and `process` call.
pub fn write_error_png(
    recon: &Reconstruction,
    truth: &TriMesh,
    path: &Path,
) -> Result<(ErrorStats, ErrorMap)> {
    let map = reconstruction_error_map(recon, truth)?;
    let title =
        format!("{} on the rectified left view ({}x{})", recon.matcher, map.width, map.height);
    let pic = error_picture(&map, None, &title)?;
    save_png(&pic.image, path)?;
    Ok((map.stats, map))
}

/// The file name of the error picture in an output folder.
pub const ERROR_PNG: &str = "error.png";

/// [`write_error_png`] into `dir/error.png` when there is a truth mesh and the cloud is not
/// empty (else nothing is written and `None` returned): what `reconstruct`, `demo` and
/// `process --folders` call beside [`uw_pipeline::write_outputs`].
pub fn write_error_png_into(
    dir: &Path,
    recon: &Reconstruction,
    truth: Option<&TriMesh>,
) -> Result<Option<(std::path::PathBuf, ErrorStats)>> {
    let Some(mesh) = truth.filter(|_| !recon.cloud.is_empty()) else { return Ok(None) };
    let p = dir.join(ERROR_PNG);
    let (stats, _) = write_error_png(recon, mesh, &p)?;
    Ok(Some((p, stats)))
}

/// The reconstruction's mesh shaded in the rectified left camera's own perspective (so that
/// it lines up with the error map pixel for pixel) beside its error map and colour bar, both
/// cropped to the reconstructed pixels (plus a margin): the picture the README opens with.
/// Without a mesh, the cloud is drawn as splats.
pub fn shape_error_picture(
    recon: &Reconstruction,
    map: &ErrorMap,
    title: &str,
) -> Result<RgbImage> {
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};
    use uw_core::render::{Light, Splats, Surface, View, render_mesh, render_points};
    let rect = &recon.rectification;
    let view = View::pinhole(
        &rect.left,
        Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_rotation_matrix(&rect.rect_from_left),
        ),
    );
    let surf = Surface::Shaded {
        color: Rgb([226, 218, 204]),
        smoothing: uw_core::render::SheetOptions::default().smoothing,
    };
    let bg = Rgb([236, 240, 245]);
    let shaded = match recon.mesh.as_ref().filter(|m| !m.triangles.is_empty()) {
        Some(m) => render_mesh(m, &view, &surf, &Light::default(), bg)?,
        None => render_points(
            &Splats {
                positions: &recon.cloud.positions,
                colors: None,
                normals: recon.cloud.normals.as_deref(),
                radius_px: 1,
            },
            &view,
            &surf,
            &Light::default(),
            bg,
        )?,
    }
    .image;
    // Both views cropped to the reconstructed pixels' box with a margin of 6 % of the view.
    let (x0, y0, w, h) = crop_box(map);
    let crop = |img: &RgbImage| image::imageops::crop_imm(img, x0, y0, w, h).to_image();
    let (shaded, errors) = (crop(&shaded), crop(&colorize(map, auto_scale_mm(&map.stats))));
    let s = text_scale(2 * w);
    let line = 11 * s;
    let head = 2 * line + 6;
    let scale = auto_scale_mm(&map.stats);
    let bar_room = 40 + 8 * 6 * s;
    let width = 2 * w + 12 + bar_room;
    let notes = [
        "red: behind the true surface (farther from the camera), blue: in front, grey: not reconstructed".to_string(),
        format!(
            "as reconstructed (no ICP): mean {:+.2} mm, median {:+.2} mm, 95 % within +-{:.2} mm",
            map.stats.mean_mm, map.stats.median_mm, map.stats.p95_abs_mm
        ),
    ];
    // Notes at the caption's scale if they fit, else smaller.
    let ns = if notes.iter().all(|n| label_width(n, s) + 8 <= width) { s } else { 1 };
    let mut img = RgbImage::from_pixel(width, head + h + 2 * 11 * ns + 10, WHITE);
    label(&mut img, 6, 4, title, s, TEXT);
    let caption = |img: &mut RgbImage, x: u32, text: &str| {
        let tw = label_width(text, s).min(w);
        label(img, (x + (w - tw) / 2) as i64, 4 + line as i64, text, s, TEXT);
    };
    caption(&mut img, 4, "shaded (left camera's view)");
    caption(&mut img, w + 12, "signed error (mm)");
    image::imageops::replace(&mut img, &shaded, 4, head as i64);
    image::imageops::replace(&mut img, &errors, (w + 12) as i64, head as i64);
    let bar_h = (h as i64 * 3 / 4).max(40);
    draw_colour_bar(
        &mut img,
        (2 * w + 22) as i64,
        (head + (h - bar_h as u32) / 2) as i64,
        20,
        bar_h,
        scale,
        s,
    );
    for (i, n) in notes.iter().enumerate() {
        label(&mut img, 6, (head + h + 6 + i as u32 * 11 * ns) as i64, n, ns, TEXT);
    }
    Ok(img)
}

/// `(x, y, width, height)` of the box around the map's reconstructed pixels, grown by 6 % of
/// the view's larger side (at least 120 x 80 px, within the view); the whole view without any.
fn crop_box(map: &ErrorMap) -> (u32, u32, u32, u32) {
    let (w, h) = (map.width, map.height);
    let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0, 0);
    for (i, e) in map.error_mm.iter().enumerate() {
        if e.is_finite() {
            let (x, y) = (i as u32 % w, i as u32 / w);
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        }
    }
    if x0 > x1 {
        return (0, 0, w, h);
    }
    let m = (w.max(h) as f64 * 0.06).round() as u32;
    let grow = |lo: u32, hi: u32, min: u32, size: u32| {
        let (mut a, mut b) = (lo.saturating_sub(m), (hi + m).min(size - 1));
        while b - a + 1 < min.min(size) {
            a = a.saturating_sub(1);
            b = (b + 1).min(size - 1);
        }
        (a, b - a + 1)
    };
    let (x, cw) = grow(x0, x1, 120, w);
    let (y, ch) = grow(y0, y1, 80, h);
    (x, y, cw, ch)
}

/// Writes a PNG, naming the file in errors.
pub fn save_png(img: &RgbImage, path: &Path) -> Result<()> {
    img.save_with_format(path, image::ImageFormat::Png)
        .map_err(|source| Error::Image { path: path.into(), source })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A square of side 2 m centred at `(0, 0, z)`, facing the camera (two triangles; `flip`
    /// reverses their winding).
    fn plane(z: f64, flip: bool) -> TriMesh {
        let positions = vec![
            Vector3::new(-1.0, -1.0, z),
            Vector3::new(1.0, -1.0, z),
            Vector3::new(1.0, 1.0, z),
            Vector3::new(-1.0, 1.0, z),
        ];
        let mut triangles = vec![[0, 1, 2], [0, 2, 3]];
        if flip {
            triangles.iter_mut().for_each(|t| t.swap(1, 2));
        }
        TriMesh { positions, triangles, ..Default::default() }
    }

    /// Points on the rays of a 64x48 pinhole (f = 60 px) through every pixel where `keep`, at
    /// depth `z(x, y)`.
    fn cloud(
        z: impl Fn(u32, u32) -> f64,
        keep: impl Fn(u32, u32) -> bool,
    ) -> (Vec<Vector3<f64>>, Vec<[u32; 2]>) {
        let (mut pts, mut px) = (Vec::new(), Vec::new());
        for y in 0..48 {
            for x in 0..64 {
                if keep(x, y) {
                    let zz = z(x, y);
                    pts.push(Vector3::new(
                        (x as f64 - 31.5) / 60.0 * zz,
                        (y as f64 - 23.5) / 60.0 * zz,
                        zz,
                    ));
                    px.push([x, y]);
                }
            }
        }
        (pts, px)
    }

    #[test]
    fn a_plane_moved_1_mm_back_is_plus_1_mm_everywhere_and_drawn_in_that_colour() {
        // Property: points on the plane z = 0.501 m against the truth z = 0.5 m (1 mm behind it,
        // farther from the camera) have signed error +1 mm (within 1e-9 mm) at every pixel,
        // whatever the truth's winding; the statistics are +1 / +1 / 1 mm; in error.png every
        // reconstructed pixel has the colour of +1 mm on the scale (within 1 level) and is red
        // (behind), every other map pixel is grey; moved 1 mm forward, the sign flips.
        let keep = |x: u32, y: u32| !(x + y).is_multiple_of(3);
        let (pts, px) = cloud(|_, _| 0.501, keep);
        for flip in [false, true] {
            let map = error_map(&pts, &px, (64, 48), &plane(0.5, flip), &Vector3::zeros()).unwrap();
            for (i, e) in map.error_mm.iter().enumerate() {
                let (x, y) = (i as u32 % 64, i as u32 / 64);
                if keep(x, y) {
                    assert!((*e as f64 - 1.0).abs() < 1e-6, "({x}, {y}): {e}");
                } else {
                    assert!(e.is_nan());
                }
            }
            let s = map.stats;
            assert!((s.mean_mm - 1.0).abs() < 1e-6 && (s.median_mm - 1.0).abs() < 1e-6);
            assert!((s.p95_abs_mm - 1.0).abs() < 1e-6 && (s.rmse_mm - 1.0).abs() < 1e-6);
            let pic = error_picture(&map, None, "plane").unwrap();
            assert_eq!(pic.scale_mm, 2.0); // 1.25 x 1 mm -> 2 mm
            let want = diverging(0.5);
            let (ox, oy) = pic.map_origin;
            for y in 0..48 {
                for x in 0..64 {
                    let got = *pic.image.get_pixel(ox + x, oy + y);
                    if keep(x, y) {
                        for k in 0..3 {
                            assert!((got.0[k] as i32 - want.0[k] as i32).abs() <= 1, "({x}, {y})");
                        }
                        assert!(got.0[0] > got.0[2] + 50, "+1 mm must be red: {got:?}");
                    } else {
                        assert_eq!(got, NOT_RECONSTRUCTED, "({x}, {y})");
                    }
                }
            }
        }
        let (pts, px) = cloud(|_, _| 0.499, |_, _| true);
        let map = error_map(&pts, &px, (64, 48), &plane(0.5, false), &Vector3::zeros()).unwrap();
        assert!((map.stats.mean_mm + 1.0).abs() < 1e-6, "{:?}", map.stats);
    }

    #[test]
    fn each_pixel_has_the_colour_of_its_own_error() {
        // Property: with the error ramping from -1.5 to +1.5 mm across the columns, decoding the
        // colour of every map pixel back to a value (nearest colour of the map's scale, 0.5 %
        // steps) gives that pixel's error within 2 % of the scale (the map's colours are
        // rounded to 8 bits and RdBu is flat near its ends).
        let e_mm = |x: u32| -1.5 + 3.0 * x as f64 / 63.0;
        let (pts, px) = cloud(|x, _| 0.5 + e_mm(x) * 1e-3, |_, _| true);
        let map = error_map(&pts, &px, (64, 48), &plane(0.5, false), &Vector3::zeros()).unwrap();
        let pic = error_picture(&map, Some(2.0), "ramp").unwrap();
        let table: Vec<(f64, Rgb<u8>)> =
            (-200..=200).map(|k| (k as f64 / 200.0, diverging(k as f64 / 200.0))).collect();
        let decode = |c: Rgb<u8>| {
            table
                .iter()
                .min_by_key(|(_, t)| {
                    (0..3).map(|k| (t.0[k] as i32 - c.0[k] as i32).pow(2)).sum::<i32>()
                })
                .unwrap()
                .0
                * 2.0
        };
        for y in (0..48).step_by(7) {
            for x in 0..64 {
                // A point at depth z on the ray is z - 0.5 from the plane along z.
                let got = decode(*pic.image.get_pixel(pic.map_origin.0 + x, pic.map_origin.1 + y));
                assert!((got - e_mm(x)).abs() < 0.04, "({x}, {y}): {got} vs {}", e_mm(x));
            }
        }
    }

    #[test]
    fn statistics_are_the_mean_median_and_95th_percentile() {
        // Property: exact values on a small sample (nearest-rank percentile).
        let e: Vec<f64> = (1..=20).map(|i| i as f64 - 10.0).collect(); // -9 ..= 10
        let s = error_stats(&e).unwrap();
        assert_eq!(s.points, 20);
        assert!((s.mean_mm - 0.5).abs() < 1e-12);
        assert!((s.median_mm - 0.5).abs() < 1e-12);
        assert_eq!(s.p95_abs_mm, 9.0); // |e| sorted: 0,1,1,...; rank 19 of 20
        assert!(error_stats(&[]).is_none());
        assert_eq!(auto_scale_mm(&ErrorStats { p95_abs_mm: 0.7, ..s }), 1.0);
        assert_eq!(auto_scale_mm(&ErrorStats { p95_abs_mm: 1.7, ..s }), 5.0);
        assert_eq!(auto_scale_mm(&ErrorStats { p95_abs_mm: 0.12, ..s }), 0.2);
    }

    #[test]
    fn the_colour_map_is_symmetric_white_at_zero_and_saturates() {
        // Property: 0 is RdBu's white; ±t are mirror classes; values beyond ±1 take the end
        // colours; NaN is grey.
        assert_eq!(diverging(0.0), Rgb([247, 247, 247]));
        assert_eq!(diverging(1.0), Rgb([103, 0, 31]));
        assert_eq!(diverging(-7.0), Rgb([5, 48, 97]));
        assert_eq!(diverging(f64::NAN), NOT_RECONSTRUCTED);
        assert_eq!(diverging(0.4), Rgb([244, 165, 130]));
        assert_eq!(diverging(-0.4), Rgb([146, 197, 222]));
    }

    #[test]
    fn the_crop_holds_every_reconstructed_pixel_with_a_margin() {
        // Property: the box contains every finite pixel with 6 % of the larger side around it
        // where the view allows, and stays inside the view; an empty map keeps the whole view.
        let (w, h) = (200u32, 300u32);
        let mut e = vec![f32::NAN; (w * h) as usize];
        for (x, y) in [(50, 40), (120, 160), (199, 45)] {
            e[(y * w + x) as usize] = 1.0;
        }
        let stats = error_stats(&[1.0]).unwrap();
        let map = ErrorMap { width: w, height: h, error_mm: e, stats };
        let (x, y, cw, ch) = crop_box(&map);
        assert_eq!((x, y), (50 - 18, 40 - 18));
        assert_eq!((x + cw, y + ch), (200, 160 + 18 + 1));
        // A single pixel: at least 120 x 80 around it.
        let mut one = vec![f32::NAN; (w * h) as usize];
        one[(150 * w + 100) as usize] = 0.0;
        let (x, y, cw, ch) = crop_box(&ErrorMap { error_mm: one, ..map.clone() });
        assert!(cw >= 120 && ch >= 80 && x <= 100 && y <= 150 && x + cw > 100 && y + ch > 150);
        let empty = ErrorMap { error_mm: vec![f32::NAN; (w * h) as usize], ..map };
        assert_eq!(crop_box(&empty), (0, 0, w, h));
    }

    #[test]
    fn bad_input_is_an_error_naming_it() {
        let (pts, px) = cloud(|_, _| 0.5, |_, _| true);
        let t = plane(0.5, false);
        let o = Vector3::zeros();
        let e = error_map(&pts, &px[1..], (64, 48), &t, &o).unwrap_err().to_string();
        assert!(e.contains("pixels"), "{e}");
        let e = error_map(&pts, &px, (10, 10), &t, &o).unwrap_err().to_string();
        assert!(e.contains("outside the 10x10 view"), "{e}");
        let e = error_map(&[], &[], (10, 10), &t, &o).unwrap_err().to_string();
        assert!(e.contains("nothing was reconstructed"), "{e}");
        let e = error_map(&pts, &px, (64, 48), &TriMesh::default(), &o).unwrap_err().to_string();
        assert!(e.contains("no triangles"), "{e}");
        let map = error_map(&pts, &px, (64, 48), &t, &o).unwrap();
        assert!(error_picture(&map, Some(0.0), "").is_err());
    }
}
