//! `shape.png`: a mesh (or cloud) shaded from the front, from 35° to the side and from above,
//! side by side at one scale, each view with a millimetre scale bar.
//!
//! The three views are orthographic, so the scale bar holds everywhere in a view, and share one
//! scale (the largest that fits all three), so sizes compare across them. In the geometry's
//! frame (the left camera's: x right, y down, z forward):
//!
//! - **front**: looking along +z, as the camera does (x right, y down on the picture);
//! - **35° to the side**: the viewer turned 35° to the right (+x) about the vertical axis through
//!   the geometry's centre, looking at its right flank;
//! - **from above**: looking down (+y); far (+z) is at the top of the picture, x to the right.

use super::{Light, Splats, Surface, View, render_mesh, render_points, view_extent};
use crate::error::{Error, Result};
use crate::mesh::TriMesh;
use crate::plot::{TEXT, WHITE, label, label_width, rect};
use image::{Rgb, RgbImage};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Options of [`shape_sheet`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SheetOptions {
    /// Size of each of the three views, pixels (default 480×400).
    pub panel: (u32, u32),
    /// Colour of the shaded surface (default a light warm grey).
    pub color: Rgb<u8>,
    /// Background of a view (default a light blue-grey).
    pub background: Rgb<u8>,
    /// Normal smoothing of [`Surface::Shaded`] (0 flat, 1 vertex normals, k: over k rings).
    /// Default 3: a reconstruction's 2.5-D mesh has one vertex per pixel, and the facets of its
    /// sub-millimetre noise would hide the shape (its noise still shows; the error map shows
    /// it in mm).
    pub smoothing: u32,
    /// The light, in each view's frame (default [`Light::default`]: from the upper left).
    pub light: Light,
}

impl Default for SheetOptions {
    fn default() -> Self {
        SheetOptions {
            panel: (480, 400),
            color: Rgb([226, 218, 204]),
            background: Rgb([236, 240, 245]),
            smoothing: 3,
            light: Light::default(),
        }
    }
}

/// The rotations `view_from_world` of the three views (module docs), and their titles.
pub fn sheet_rotations() -> [(Rotation3<f64>, &'static str); 3] {
    let (s, c) = 35f64.to_radians().sin_cos();
    let rows =
        |m: [[f64; 3]; 3]| Rotation3::from_matrix_unchecked(Matrix3::from_row_slice(&m.concat()));
    [
        (Rotation3::identity(), "front"),
        (rows([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]), "35 deg to the side"),
        (rows([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]), "from above"),
    ]
}

/// The scale bar's length: the largest 1, 2 or 5 × 10ᵏ mm that is at most `max_px` pixels long
/// at `px_per_m` (at least 1 µm).
pub fn scale_bar_mm(px_per_m: f64, max_px: f64) -> f64 {
    let max_mm = (max_px / px_per_m * 1e3).max(1e-3);
    let p = 10f64.powf(max_mm.log10().floor());
    let m = max_mm / p;
    let k = if m >= 5.0 {
        5.0
    } else if m >= 2.0 {
        2.0
    } else {
        1.0
    };
    k * p
}

fn format_mm(mm: f64) -> String {
    if mm >= 1.0 { format!("{mm:.0} mm") } else { format!("{mm} mm") }
}

/// What the sheet draws: a mesh or a cloud.
enum Geometry<'a> {
    Mesh(&'a TriMesh),
    Points(Splats<'a>),
}

/// The three-view picture of `mesh` (module docs): views shaded by their normals (turned
/// towards the viewer, so an inside-out mesh looks right), one scale, a scale bar in mm in each
/// view, a title line. Fails on a mesh without triangles or with invalid data.
pub fn shape_sheet(mesh: &TriMesh, title: &str, opts: &SheetOptions) -> Result<RgbImage> {
    mesh.validate()?;
    if mesh.triangles.is_empty() {
        return Err(Error::invalid("mesh", "has no triangles; nothing to draw in shape.png"));
    }
    sheet(Geometry::Mesh(mesh), &mesh.positions, title, opts)
}

/// [`shape_sheet`] of a point cloud drawn as splats (shaded by its normals where it has them,
/// else in `opts.color`).
pub fn shape_sheet_points(
    splats: &Splats<'_>,
    title: &str,
    opts: &SheetOptions,
) -> Result<RgbImage> {
    sheet(Geometry::Points(*splats), splats.positions, title, opts)
}

fn sheet(
    geom: Geometry<'_>,
    positions: &[Vector3<f64>],
    title: &str,
    opts: &SheetOptions,
) -> Result<RgbImage> {
    let (pw, ph) = opts.panel;
    if !(64..=4096).contains(&pw) || !(64..=4096).contains(&ph) {
        return Err(Error::invalid(
            "sheet panel",
            format!("{pw}x{ph} must be within 64x64 ..= 4096x4096 pixels"),
        ));
    }
    let views = sheet_rotations();
    // The geometry's centre (bounding box), then each view's extent around it.
    let (lo, hi) = view_extent(positions, &Isometry3::identity())?;
    let centre = (lo + hi) / 2.0;
    let poses: Vec<Isometry3<f64>> = views
        .iter()
        .map(|(r, _)| {
            // x ↦ R (x − c): the centre at the view frame's origin.
            Isometry3::from_parts(
                Translation3::from(-(r * centre)),
                UnitQuaternion::from_rotation_matrix(r),
            )
        })
        .collect();
    let extents: Vec<(Vector3<f64>, Vector3<f64>)> =
        poses.iter().map(|p| view_extent(positions, p)).collect::<Result<_>>()?;
    let margin = 0.08 * pw.min(ph) as f64;
    let bar_room = 34.0; // the scale bar and its label under the geometry
    let s = extents
        .iter()
        .map(|(lo, hi)| {
            let e = hi - lo;
            let sx = (pw as f64 - 2.0 * margin) / e.x.max(1e-9);
            let sy = (ph as f64 - 2.0 * margin - bar_room) / e.y.max(1e-9);
            sx.min(sy)
        })
        .fold(f64::INFINITY, f64::min);
    let ts = if pw >= 400 { 2 } else { 1 };
    let head = 12 * ts + 8 * ts; // title line
    let cap = 9 * ts + 6; // view captions
    let gap = 8u32;
    let (w, h) = (3 * pw + 2 * gap, head + cap + ph);
    let mut out = RgbImage::from_pixel(w, h, WHITE);
    label(&mut out, 4, 4, title, ts, TEXT);
    let bar_mm = scale_bar_mm(s, 0.3 * pw as f64);
    let bar_px = (bar_mm * 1e-3 * s).round() as i64;
    for (i, ((_, name), pose)) in views.iter().zip(&poses).enumerate() {
        let (elo, ehi) = extents[i];
        // Centre the geometry in the space above the scale bar.
        let mut c = (elo + ehi) / 2.0;
        c.y += bar_room / 2.0 / s;
        let view = View::orthographic_centred(*pose, c, s, pw, ph);
        let frame = match &geom {
            Geometry::Mesh(m) => render_mesh(
                m,
                &view,
                &Surface::Shaded { color: opts.color, smoothing: opts.smoothing },
                &opts.light,
                opts.background,
            )?,
            Geometry::Points(p) => render_points(
                p,
                &view,
                &Surface::Shaded { color: opts.color, smoothing: 1 },
                &opts.light,
                opts.background,
            )?,
        };
        let mut panel = frame.image;
        // Scale bar: bottom left, 3 px thick with end ticks.
        let (x0, y0) = (12i64, ph as i64 - 14);
        let ink = Rgb([30, 30, 30]);
        rect(&mut panel, x0, y0 - 1, x0 + bar_px, y0 + 1, ink);
        rect(&mut panel, x0, y0 - 6, x0 + 1, y0 + 1, ink);
        rect(&mut panel, x0 + bar_px - 1, y0 - 6, x0 + bar_px, y0 + 1, ink);
        let text = format_mm(bar_mm);
        label(&mut panel, x0 + bar_px + 8, y0 - 7 * ts as i64 / 2 - 1, &text, ts, ink);
        let px = (i as u32 * (pw + gap)) as i64;
        image::imageops::replace(&mut out, &panel, px, (head + cap) as i64);
        let tw = label_width(name, ts) as i64;
        label(&mut out, px + (pw as i64 - tw) / 2, (head + 2) as i64, name, ts, TEXT);
    }
    Ok(out)
}
