//! A small deterministic CPU rasteriser for pictures of shape: triangle meshes (shaded by their
//! normals under one directional light, textured, or in their vertex colours) and point clouds
//! (as square splats), seen orthographically or through a pinhole camera, with a z-buffer.
//! [`sheet`] composes the three-view `shape.png` the write stage puts beside every
//! reconstruction.
//!
//! # Why a CPU rasteriser
//!
//! The pictures are a few 640×480 views of meshes of 10⁴–10⁵ triangles, written once per
//! reconstruction. A scan-converting CPU rasteriser does one such view in milliseconds on two
//! cores (`cargo bench -p uw-core --bench render`), needs no device, gives the same bytes on every
//! machine, and keeps `uw-core` free of `wgpu` (which would also pull a Vulkan loader into
//! every crate that writes outputs). `wgpu` render pipelines on lavapipe would be no faster here.
//!
//! # Method
//!
//! 1. Vertices are moved into the view frame (`view_from_world`: x right, y down, z away from
//!    the viewer, as the OpenCV camera frame) and projected: orthographically
//!    (`u = cx + s·x`, `v = cy + s·y`) or by a pinhole (`u = fx·x/z + cx`, `v = fy·y/z + cy`).
//!    Pixel centres are at integer coordinates (the crate's convention). A triangle with a
//!    vertex nearer than the pinhole's `near_m` is not drawn (no clipping).
//! 2. The image is cut into bands of [`BAND_ROWS`] rows, processed in parallel. A band visits
//!    every triangle whose rows meet it **in index order**, tests the pixel centres in the
//!    triangle's box with three edge functions (top-left rule for centres exactly on an edge)
//!    and keeps a pixel when its depth is strictly nearer than the z-buffer's: of two surfaces at
//!    the same depth the earlier triangle wins. Each pixel's result therefore depends only on
//!    the mesh, never on how bands were scheduled: the bytes are the same on any number of
//!    threads. Depth is `z` (view frame), interpolated linearly on screen for an orthographic
//!    view and as `1/z` for a pinhole (perspective-correct).
//! 3. A second parallel pass shades every covered pixel from its triangle and (perspective-
//!    correct) barycentric coordinates.
//!
//! # Shading
//!
//! [`Surface::Shaded`]: `colour · (ambient + (1 − ambient) · max(0, n·l))` (Lambert plus
//! ambient), `l` the unit direction towards the light in the view frame ([`Light`]). The normal
//! `n` is computed from the positions, and **turned towards the viewer** (flipped when it points
//! away): stored normals and the triangles' winding are never trusted, so an inside-out mesh
//! (or one with mixed winding) shades exactly like a correct one. Smooth shading interpolates
//! vertex normals that are area-weighted sums of the face normals, each face normal first
//! turned towards the viewer, optionally averaged over more rings of neighbours
//! (`smoothing`).

pub mod sheet;

use crate::camera::PinholeCamera;
use crate::error::{Error, Result};
use crate::mesh::TriMesh;
use image::{Rgb, RgbImage};
use nalgebra::{Isometry3, Point3, Vector3};
use rayon::prelude::*;

pub use sheet::{SheetOptions, scale_bar_mm, shape_sheet, shape_sheet_points};

/// Rows per band of the parallel raster pass (module docs, step 2).
pub const BAND_ROWS: usize = 16;

/// How view-frame points become pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Projection {
    /// Parallel projection: `u = cx + px_per_m · x`, `v = cy + px_per_m · y`; depth `z`.
    Orthographic {
        /// Pixels per metre.
        px_per_m: f64,
        /// Column of the view axis.
        cx: f64,
        /// Row of the view axis.
        cy: f64,
    },
    /// Central projection (no distortion): `u = fx·x/z + cx`, `v = fy·y/z + cy`.
    Pinhole {
        /// Focal length along x, pixels.
        fx: f64,
        /// Focal length along y, pixels.
        fy: f64,
        /// Principal point column.
        cx: f64,
        /// Principal point row.
        cy: f64,
        /// Points nearer than this (view-frame `z`, metres) are not drawn.
        near_m: f64,
    },
}

/// Where the picture is taken from and how big it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Maps the geometry's frame into the view frame (x right, y down, z away from the viewer).
    pub view_from_world: Isometry3<f64>,
    /// Projection of the view frame onto the image.
    pub projection: Projection,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

impl View {
    /// The view of a pinhole camera (its distortion is ignored: give an undistorted, e.g.
    /// rectified, camera) placed by `cam_from_world`. Points nearer than 1 mm are not drawn.
    pub fn pinhole(camera: &PinholeCamera, cam_from_world: Isometry3<f64>) -> View {
        View {
            view_from_world: cam_from_world,
            projection: Projection::Pinhole {
                fx: camera.fx,
                fy: camera.fy,
                cx: camera.cx,
                cy: camera.cy,
                near_m: 1e-3,
            },
            width: camera.width,
            height: camera.height,
        }
    }

    /// An orthographic view whose scale and centre fit `points` (any frame; `view_from_world`
    /// rotates them into the view frame) into `width × height` with `margin` (a fraction of the
    /// smaller side) free on every side. Fails on no points or a non-finite point.
    pub fn orthographic_fit(
        points: &[Vector3<f64>],
        view_from_world: Isometry3<f64>,
        width: u32,
        height: u32,
        margin: f64,
    ) -> Result<View> {
        let (lo, hi) = view_extent(points, &view_from_world)?;
        let m = margin.clamp(0.0, 0.45) * width.min(height) as f64;
        let ext = hi - lo;
        let sx = (width as f64 - 2.0 * m) / ext.x.max(1e-12);
        let sy = (height as f64 - 2.0 * m) / ext.y.max(1e-12);
        let s = sx.min(sy);
        Ok(View::orthographic_centred(view_from_world, (lo + hi) / 2.0, s, width, height))
    }

    /// An orthographic view at `px_per_m` with the view-frame point `centre_view` (only its x and
    /// y matter) at the middle of the image.
    pub fn orthographic_centred(
        view_from_world: Isometry3<f64>,
        centre_view: Vector3<f64>,
        px_per_m: f64,
        width: u32,
        height: u32,
    ) -> View {
        View {
            view_from_world,
            projection: Projection::Orthographic {
                px_per_m,
                cx: (width as f64 - 1.0) / 2.0 - px_per_m * centre_view.x,
                cy: (height as f64 - 1.0) / 2.0 - px_per_m * centre_view.y,
            },
            width,
            height,
        }
    }

    /// Checks the size (1..=16384 per side) and that the projection is finite with positive
    /// scale / focal lengths.
    pub fn validate(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 || self.width > 16_384 || self.height > 16_384 {
            return Err(Error::invalid(
                "view size",
                format!("{}x{} must be within 1..=16384 per side", self.width, self.height),
            ));
        }
        let ok = match self.projection {
            Projection::Orthographic { px_per_m, cx, cy } => {
                px_per_m.is_finite() && px_per_m > 0.0 && cx.is_finite() && cy.is_finite()
            }
            Projection::Pinhole { fx, fy, cx, cy, near_m } => {
                [fx, fy, cx, cy, near_m].iter().all(|v| v.is_finite())
                    && fx > 0.0
                    && fy > 0.0
                    && near_m > 0.0
            }
        };
        let pose_ok = self.view_from_world.translation.vector.iter().all(|v| v.is_finite())
            && self.view_from_world.rotation.coords.iter().all(|v| v.is_finite());
        if !ok || !pose_ok {
            return Err(Error::invalid(
                "view projection",
                format!(
                    "{:?} with pose {:?}: scale or focal lengths must be finite and > 0, the pose finite",
                    self.projection, self.view_from_world
                ),
            ));
        }
        Ok(())
    }

    /// `(u, v, z)` of a view-frame point: pixel column, row and view depth; `None` behind a
    /// pinhole's near plane.
    #[inline]
    pub fn project_view(&self, p: &Vector3<f64>) -> Option<[f64; 3]> {
        match self.projection {
            Projection::Orthographic { px_per_m, cx, cy } => {
                Some([cx + px_per_m * p.x, cy + px_per_m * p.y, p.z])
            }
            Projection::Pinhole { fx, fy, cx, cy, near_m } => {
                (p.z >= near_m).then(|| [fx * p.x / p.z + cx, fy * p.y / p.z + cy, p.z])
            }
        }
    }

    /// [`Self::project_view`] of a point in the geometry's frame.
    pub fn project(&self, p_world: &Vector3<f64>) -> Option<[f64; 3]> {
        self.project_view(&self.view_from_world.transform_point(&Point3::from(*p_world)).coords)
    }

    /// Unit vector from the view-frame point `p` towards the viewer.
    #[inline]
    fn towards_viewer(&self, p: &Vector3<f64>) -> Vector3<f64> {
        match self.projection {
            Projection::Orthographic { .. } => Vector3::new(0.0, 0.0, -1.0),
            Projection::Pinhole { .. } => (-p).try_normalize(0.0).unwrap_or(-Vector3::z()),
        }
    }

    fn is_perspective(&self) -> bool {
        matches!(self.projection, Projection::Pinhole { .. })
    }
}

/// Bounds `(min, max)` of `points` in the view frame.
pub fn view_extent(
    points: &[Vector3<f64>],
    view_from_world: &Isometry3<f64>,
) -> Result<(Vector3<f64>, Vector3<f64>)> {
    if points.is_empty() {
        return Err(Error::invalid("points", "nothing to draw: no vertices or points"));
    }
    if let Some(i) = points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(Error::invalid(
            "points",
            format!("point {i} is not finite ({:?}); drop invalid points first", points[i]),
        ));
    }
    let r = view_from_world.rotation.to_rotation_matrix().into_inner();
    let t = view_from_world.translation.vector;
    let first = r * points[0] + t;
    Ok(points.iter().fold((first, first), |(lo, hi), p| {
        let q = r * p + t;
        (lo.inf(&q), hi.sup(&q))
    }))
}

/// The one directional light of [`Surface::Shaded`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Light {
    /// Direction from the surface towards the light, view frame (normalised when used).
    /// Default: from the upper left, in front: `(-0.4, -0.5, -1)`.
    pub direction_view: Vector3<f64>,
    /// Share of the colour every lit-or-not point gets, in `[0, 1]`. Default 0.25.
    pub ambient: f64,
}

impl Default for Light {
    fn default() -> Self {
        Light { direction_view: Vector3::new(-0.4, -0.5, -1.0), ambient: 0.25 }
    }
}

/// How covered pixels are coloured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Surface<'a> {
    /// Lambert + ambient under [`Light`] from normals computed from the positions and turned
    /// towards the viewer (module docs). Points use their own normals, turned to the viewer
    /// (without normals they are flat `colour`).
    Shaded {
        /// The material's colour.
        color: Rgb<u8>,
        /// 0: flat (per-face) shading; 1: smooth, interpolated vertex normals, each the
        /// area-weighted sum of its faces' normals; `k > 1`: those vertex normals averaged
        /// `k − 1` more times over the triangles around each vertex (a shading aid for
        /// per-pixel meshes whose sub-millimetre noise would otherwise dominate the picture;
        /// the positions are untouched).
        smoothing: u32,
    },
    /// The mesh's texture coordinates into this image (top-left origin, nearest texel), unlit.
    Textured(&'a RgbImage),
    /// The vertex (or point) colours, interpolated, unlit.
    VertexColors,
}

/// A rendered picture and its buffers.
#[derive(Debug, Clone)]
pub struct Frame {
    /// The picture.
    pub image: RgbImage,
    /// View-frame depth per pixel (row-major), metres; `inf` where nothing was drawn.
    pub depth: Vec<f32>,
    /// Triangle (or point) index drawn at each pixel; `u32::MAX` where nothing was drawn.
    pub index: Vec<u32>,
}

impl Frame {
    /// Pixels something was drawn at.
    pub fn covered(&self) -> usize {
        self.index.iter().filter(|&&i| i != u32::MAX).count()
    }
}

const NONE: u32 = u32::MAX;

/// Projected vertex: pixel column, row, view depth, and whether it projects at all.
#[derive(Debug, Clone, Copy)]
struct Screen {
    u: f64,
    v: f64,
    z: f64,
    ok: bool,
}

/// Per-pixel result of the raster pass: depth, triangle, perspective-correct barycentrics of
/// vertices 1 and 2.
#[derive(Debug, Clone, Copy)]
struct Fragment {
    z: f64,
    tri: u32,
    b1: f32,
    b2: f32,
}

const EMPTY: Fragment = Fragment { z: f64::INFINITY, tri: NONE, b1: 0.0, b2: 0.0 };

#[inline]
fn edge(ax: f64, ay: f64, bx: f64, by: f64, px: f64, py: f64) -> f64 {
    (bx - ax) * (py - ay) - (by - ay) * (px - ax)
}

/// Whether a pixel centre exactly on edge `a -> b` of a positively oriented triangle belongs
/// to it (top-left rule in a y-down image: left edges go up, top edges go right).
#[inline]
fn owns_edge(ax: f64, ay: f64, bx: f64, by: f64) -> bool {
    let (dx, dy) = (bx - ax, by - ay);
    dy < 0.0 || (dy == 0.0 && dx > 0.0)
}

/// Renders `mesh` seen by `view`: every triangle two-sided, z-buffered (module docs).
///
/// Fails when the view is invalid, the mesh is invalid (indices, finiteness) or has no
/// triangles, or the surface needs an attribute the mesh lacks (`Textured`: `uvs`;
/// `VertexColors`: `colors`).
pub fn render_mesh(
    mesh: &TriMesh,
    view: &View,
    surface: &Surface<'_>,
    light: &Light,
    background: Rgb<u8>,
) -> Result<Frame> {
    view.validate()?;
    mesh.validate()?;
    if mesh.triangles.is_empty() {
        return Err(Error::invalid("mesh", "has no triangles; nothing to render"));
    }
    match surface {
        Surface::Textured(tex) => {
            if mesh.uvs.is_none() {
                return Err(Error::invalid(
                    "mesh",
                    "has no texture coordinates; render it Shaded or give it uvs",
                ));
            }
            if tex.width() == 0 || tex.height() == 0 {
                return Err(Error::invalid("texture", "is empty (0 pixels)"));
            }
        }
        Surface::VertexColors if mesh.colors.is_none() => {
            return Err(Error::invalid(
                "mesh",
                "has no vertex colours; render it Shaded or Textured instead",
            ));
        }
        _ => {}
    }
    let (w, h) = (view.width as usize, view.height as usize);
    // 1. Vertices into the view frame and onto the image.
    let rot = view.view_from_world.rotation.to_rotation_matrix().into_inner();
    let t = view.view_from_world.translation.vector;
    let pos: Vec<Vector3<f64>> = mesh.positions.par_iter().map(|p| rot * p + t).collect();
    let scr: Vec<Screen> = pos
        .par_iter()
        .map(|p| match view.project_view(p) {
            Some([u, v, z]) => Screen { u, v, z, ok: true },
            None => Screen { u: 0.0, v: 0.0, z: 0.0, ok: false },
        })
        .collect();
    // Rows each triangle covers (empty range when it is not drawn).
    let rows: Vec<(i64, i64)> = mesh
        .triangles
        .par_iter()
        .map(|tri| {
            let [a, b, c] = tri.map(|i| scr[i as usize]);
            if !(a.ok && b.ok && c.ok) {
                return (1, 0);
            }
            let y0 = a.v.min(b.v).min(c.v).ceil().max(0.0);
            let y1 = a.v.max(b.v).max(c.v).floor().min(h as f64 - 1.0);
            if y0 > y1 { (1, 0) } else { (y0 as i64, y1 as i64) }
        })
        .collect();

    // 2. Raster pass, one band of rows at a time.
    let perspective = view.is_perspective();
    let mut frags = vec![EMPTY; w * h];
    frags.par_chunks_mut(BAND_ROWS * w).enumerate().for_each(|(band, out)| {
        let by0 = (band * BAND_ROWS) as i64;
        let by1 = by0 + (out.len() / w) as i64 - 1;
        for (k, tri) in mesh.triangles.iter().enumerate() {
            let (ty0, ty1) = rows[k];
            if ty1 < by0 || ty0 > by1 {
                continue;
            }
            let [a, mut b, mut c] = tri.map(|i| scr[i as usize]);
            let mut swapped = false;
            let mut area = edge(a.u, a.v, b.u, b.v, c.u, c.v);
            if area == 0.0 || !area.is_finite() {
                continue;
            }
            if area < 0.0 {
                std::mem::swap(&mut b, &mut c);
                area = -area;
                swapped = true;
            }
            let x0 = a.u.min(b.u).min(c.u).ceil().max(0.0) as i64;
            let x1 = a.u.max(b.u).max(c.u).floor().min(w as f64 - 1.0) as i64;
            let (y0, y1) = (ty0.max(by0), ty1.min(by1));
            let own = [
                owns_edge(b.u, b.v, c.u, c.v),
                owns_edge(c.u, c.v, a.u, a.v),
                owns_edge(a.u, a.v, b.u, b.v),
            ];
            let inv_area = 1.0 / area;
            for y in y0..=y1 {
                let py = y as f64;
                let row = &mut out[((y - by0) as usize) * w..((y - by0) as usize + 1) * w];
                for x in x0..=x1 {
                    let px = x as f64;
                    let e0 = edge(b.u, b.v, c.u, c.v, px, py);
                    let e1 = edge(c.u, c.v, a.u, a.v, px, py);
                    let e2 = edge(a.u, a.v, b.u, b.v, px, py);
                    let inside = |e: f64, own: bool| e > 0.0 || (e == 0.0 && own);
                    if !(inside(e0, own[0]) && inside(e1, own[1]) && inside(e2, own[2])) {
                        continue;
                    }
                    let (l0, l1, l2) = (e0 * inv_area, e1 * inv_area, e2 * inv_area);
                    let (z, m1, m2) = if perspective {
                        let (q0, q1, q2) = (l0 / a.z, l1 / b.z, l2 / c.z);
                        let s = q0 + q1 + q2;
                        (1.0 / s, q1 / s, q2 / s)
                    } else {
                        (l0 * a.z + l1 * b.z + l2 * c.z, l1, l2)
                    };
                    let f = &mut row[x as usize];
                    if z < f.z {
                        // Barycentrics of the mesh's own vertices 1 and 2.
                        let (b1, b2) = if swapped { (m2, m1) } else { (m1, m2) };
                        *f = Fragment { z, tri: k as u32, b1: b1 as f32, b2: b2 as f32 };
                    }
                }
            }
        }
    });

    // 3. Shading pass.
    let light_dir = light.direction_view.try_normalize(0.0).unwrap_or(-Vector3::z());
    let ambient = light.ambient.clamp(0.0, 1.0);
    let face_normal = |k: usize| {
        let [a, b, c] = mesh.triangles[k].map(|i| pos[i as usize]);
        (b - a).cross(&(c - a))
    };
    let vertex_normals: Option<Vec<Vector3<f64>>> = match surface {
        Surface::Shaded { smoothing, .. } if *smoothing > 0 => {
            // Face normals turned towards the viewer at the face's centroid, area-weighted.
            let mut acc = vec![Vector3::zeros(); pos.len()];
            for (k, tri) in mesh.triangles.iter().enumerate() {
                let n = face_normal(k);
                let centre =
                    (pos[tri[0] as usize] + pos[tri[1] as usize] + pos[tri[2] as usize]) / 3.0;
                let n = if n.dot(&view.towards_viewer(&centre)) < 0.0 { -n } else { n };
                for &i in tri {
                    acc[i as usize] += n;
                }
            }
            // Further rings: each vertex gets the sum of the unit normals of the vertices of
            // the triangles around it (sequential over triangles: the same sums on any pool).
            for _ in 1..*smoothing {
                let unit: Vec<Vector3<f64>> = acc
                    .iter()
                    .map(|n| n.try_normalize(0.0).unwrap_or_else(Vector3::zeros))
                    .collect();
                acc.iter_mut().for_each(|n| *n = Vector3::zeros());
                for tri in &mesh.triangles {
                    let s = unit[tri[0] as usize] + unit[tri[1] as usize] + unit[tri[2] as usize];
                    for &i in tri {
                        acc[i as usize] += s;
                    }
                }
            }
            Some(acc)
        }
        _ => None,
    };
    let mut image = RgbImage::from_pixel(view.width, view.height, background);
    let buf: &mut [u8] = &mut image;
    buf.par_chunks_mut(3 * w).zip(frags.par_chunks(w)).for_each(|(row, fr)| {
        for (px, f) in row.chunks_exact_mut(3).zip(fr) {
            if f.tri == NONE {
                continue;
            }
            let k = f.tri as usize;
            let tri = mesh.triangles[k];
            let (b1, b2) = (f.b1 as f64, f.b2 as f64);
            let b0 = 1.0 - b1 - b2;
            let col = match surface {
                Surface::Shaded { color, smoothing } => {
                    let p = pos[tri[0] as usize] * b0
                        + pos[tri[1] as usize] * b1
                        + pos[tri[2] as usize] * b2;
                    let n = match &vertex_normals {
                        Some(vn) if *smoothing > 0 => {
                            vn[tri[0] as usize] * b0
                                + vn[tri[1] as usize] * b1
                                + vn[tri[2] as usize] * b2
                        }
                        _ => face_normal(k),
                    };
                    lambert(*color, &n, &view.towards_viewer(&p), &light_dir, ambient)
                }
                Surface::Textured(tex) => {
                    let uv = mesh.uvs.as_ref().expect("checked above");
                    let [u0, v0] = uv[tri[0] as usize];
                    let [u1, v1] = uv[tri[1] as usize];
                    let [u2, v2] = uv[tri[2] as usize];
                    let u = u0 as f64 * b0 + u1 as f64 * b1 + u2 as f64 * b2;
                    let v = v0 as f64 * b0 + v1 as f64 * b1 + v2 as f64 * b2;
                    // uv = (x + 0.5) / width: texel x = floor(u · width).
                    let tx =
                        ((u * tex.width() as f64).floor().max(0.0) as u32).min(tex.width() - 1);
                    let ty =
                        ((v * tex.height() as f64).floor().max(0.0) as u32).min(tex.height() - 1);
                    *tex.get_pixel(tx, ty)
                }
                Surface::VertexColors => {
                    let c = mesh.colors.as_ref().expect("checked above");
                    let [c0, c1, c2] = tri.map(|i| c[i as usize]);
                    Rgb(std::array::from_fn(|j| {
                        (c0[j] as f64 * b0 + c1[j] as f64 * b1 + c2[j] as f64 * b2)
                            .round()
                            .clamp(0.0, 255.0) as u8
                    }))
                }
            };
            px.copy_from_slice(&col.0);
        }
    });
    let depth = frags.iter().map(|f| f.z as f32).collect();
    let index = frags.iter().map(|f| f.tri).collect();
    Ok(Frame { image, depth, index })
}

/// `colour · (ambient + (1 − ambient) · max(0, n̂·l))` with `n` turned towards the viewer; a
/// zero normal gets the ambient term only.
#[inline]
fn lambert(
    color: Rgb<u8>,
    n: &Vector3<f64>,
    to_viewer: &Vector3<f64>,
    light: &Vector3<f64>,
    ambient: f64,
) -> Rgb<u8> {
    let n = n.try_normalize(0.0).unwrap_or_else(Vector3::zeros);
    let n = if n.dot(to_viewer) < 0.0 { -n } else { n };
    let k = ambient + (1.0 - ambient) * n.dot(light).max(0.0);
    Rgb(color.0.map(|c| (c as f64 * k).round().clamp(0.0, 255.0) as u8))
}

/// A point cloud to draw as splats.
#[derive(Debug, Clone, Copy)]
pub struct Splats<'a> {
    /// Positions in the geometry's frame, metres.
    pub positions: &'a [Vector3<f64>],
    /// Per-point colours (for [`Surface::VertexColors`]).
    pub colors: Option<&'a [[u8; 3]]>,
    /// Per-point normals (for [`Surface::Shaded`]; their sign is ignored).
    pub normals: Option<&'a [Vector3<f64>]>,
    /// Half-size of a splat: each point covers the `(2r + 1)²` pixels around its nearest pixel.
    pub radius_px: u32,
}

/// Renders a cloud as square splats, z-buffered like [`render_mesh`] (a band visits the points
/// in index order; the strictly nearest wins), so the bytes do not depend on the thread count.
/// [`Surface::Shaded`] uses the points' normals (turned towards the viewer) or, without them,
/// the flat colour; [`Surface::VertexColors`] needs colours; [`Surface::Textured`] is refused
/// (points have no texture coordinates).
pub fn render_points(
    splats: &Splats<'_>,
    view: &View,
    surface: &Surface<'_>,
    light: &Light,
    background: Rgb<u8>,
) -> Result<Frame> {
    view.validate()?;
    let n = splats.positions.len();
    for (name, len) in
        [("colours", splats.colors.map(<[_]>::len)), ("normals", splats.normals.map(<[_]>::len))]
    {
        if let Some(m) = len
            && m != n
        {
            return Err(Error::Mismatch(format!("cloud has {n} points but {m} {name}")));
        }
    }
    if let Some(i) = splats.positions.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(Error::invalid(
            "points",
            format!("point {i} is not finite ({:?})", splats.positions[i]),
        ));
    }
    // What a covered pixel gets: a shaded colour or the point's own.
    let own_colours: Option<&[[u8; 3]]> = match surface {
        Surface::Textured(_) => {
            return Err(Error::invalid(
                "surface",
                "points have no texture coordinates; draw them Shaded or in VertexColors",
            ));
        }
        Surface::VertexColors => Some(splats.colors.ok_or_else(|| {
            Error::invalid("points", "have no colours; draw them Shaded instead")
        })?),
        Surface::Shaded { .. } => None,
    };
    let material = match surface {
        Surface::Shaded { color, .. } => *color,
        _ => Rgb([0, 0, 0]),
    };
    let (w, h) = (view.width as usize, view.height as usize);
    let r = splats.radius_px.min(64) as i64;
    let rot = view.view_from_world.rotation.to_rotation_matrix().into_inner();
    let t = view.view_from_world.translation.vector;
    let pos: Vec<Vector3<f64>> = splats.positions.par_iter().map(|p| rot * p + t).collect();
    // Nearest pixel and depth of each point (None: not drawn).
    let px: Vec<Option<(i64, i64, f64)>> = pos
        .par_iter()
        .map(|p| {
            let [u, v, z] = view.project_view(p)?;
            let (x, y) = (u.round(), v.round());
            (x.is_finite() && y.is_finite()).then_some((x as i64, y as i64, z))
        })
        .collect();
    let mut frags = vec![EMPTY; w * h];
    frags.par_chunks_mut(BAND_ROWS * w).enumerate().for_each(|(band, out)| {
        let by0 = (band * BAND_ROWS) as i64;
        let by1 = by0 + (out.len() / w) as i64 - 1;
        for (k, p) in px.iter().enumerate() {
            let Some((x, y, z)) = *p else { continue };
            if y + r < by0 || y - r > by1 || x + r < 0 || x - r >= w as i64 {
                continue;
            }
            for yy in (y - r).max(by0)..=(y + r).min(by1) {
                for xx in (x - r).max(0)..=(x + r).min(w as i64 - 1) {
                    let f = &mut out[(yy - by0) as usize * w + xx as usize];
                    if z < f.z {
                        *f = Fragment { z, tri: k as u32, b1: 0.0, b2: 0.0 };
                    }
                }
            }
        }
    });
    let light_dir = light.direction_view.try_normalize(0.0).unwrap_or(-Vector3::z());
    let ambient = light.ambient.clamp(0.0, 1.0);
    let mut image = RgbImage::from_pixel(view.width, view.height, background);
    let buf: &mut [u8] = &mut image;
    buf.par_chunks_mut(3 * w).zip(frags.par_chunks(w)).for_each(|(row, fr)| {
        for (out, f) in row.chunks_exact_mut(3).zip(fr) {
            if f.tri == NONE {
                continue;
            }
            let k = f.tri as usize;
            let col = match (own_colours, splats.normals) {
                (Some(c), _) => Rgb(c[k]),
                (None, Some(nr)) => {
                    let n = rot * nr[k];
                    lambert(material, &n, &view.towards_viewer(&pos[k]), &light_dir, ambient)
                }
                (None, None) => material,
            };
            out.copy_from_slice(&col.0);
        }
    });
    let depth = frags.iter().map(|f| f.z as f32).collect();
    let index = frags.iter().map(|f| f.tri).collect();
    Ok(Frame { image, depth, index })
}

#[cfg(test)]
mod tests;
