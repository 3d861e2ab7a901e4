//! Triangle meshes: the type, vertex normals, texture coordinates by projection into a camera,
//! the 2.5-D meshes of a disparity map (straight from its grid, [`mesh_from_grid`], or the
//! Delaunay triangulation of its valid pixels, [`mesh_from_disparity`]) and screened Poisson
//! reconstruction of oriented points ([`poisson::screened_poisson`]).
//!
//! Poisson is our own compact implementation (regular grid, CG, marching tetrahedra; see
//! [`poisson`]). The one maintained crate, `poisson_reconstruction` 0.4 (Foresight Mining /
//! dimforge; it is the screened variant, on a hierarchical grid with a CG solve and basic
//! marching cubes), pulls in `nalgebra` 0.33 (a second copy beside our 0.35), `parry3d-f64`,
//! `nalgebra-sparse` and `rayon`: too heavy for this workspace's 2-core CI for one function.

pub mod poisson;

use crate::camera::CameraModel;
use crate::cloud::organised::OrganisedCloud;
use crate::error::{Error, Result};
use crate::triangulate::DisparityCloud;
use image::GrayImage;
use nalgebra::{Isometry3, Point3, Vector3};
use spade::{DelaunayTriangulation, HasPosition, Point2, Triangulation};

/// An indexed triangle mesh. Vertex attributes, when present, have one entry per vertex.
/// Triangles are counter-clockwise seen from the side their normal points to.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriMesh {
    /// Vertex positions, metres.
    pub positions: Vec<Vector3<f64>>,
    /// Unit vertex normals.
    pub normals: Option<Vec<Vector3<f64>>>,
    /// 8-bit sRGB vertex colours.
    pub colors: Option<Vec<[u8; 3]>>,
    /// Texture coordinates `(u, v)` in `[0, 1]`, origin at the **top-left** of the image (glTF
    /// convention; OBJ export flips `v`).
    pub uvs: Option<Vec<[f32; 2]>>,
    /// Vertex indices of each triangle.
    pub triangles: Vec<[u32; 3]>,
}

impl TriMesh {
    /// Checks attribute lengths, index ranges and finiteness.
    pub fn validate(&self) -> Result<()> {
        let n = self.positions.len();
        let check = |name: &str, len: Option<usize>| match len {
            Some(m) if m != n => {
                Err(Error::Mismatch(format!("mesh has {n} vertices but {m} {name}")))
            }
            _ => Ok(()),
        };
        check("normals", self.normals.as_ref().map(Vec::len))?;
        check("colours", self.colors.as_ref().map(Vec::len))?;
        check("texture coordinates", self.uvs.as_ref().map(Vec::len))?;
        if n > u32::MAX as usize {
            return Err(Error::invalid(
                "positions",
                format!("{n} vertices do not fit 32-bit indices"),
            ));
        }
        if let Some(i) = self.positions.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(Error::invalid(
                "positions",
                format!("vertex {i} is not finite ({:?})", self.positions[i]),
            ));
        }
        if let Some((i, t)) =
            self.triangles.iter().enumerate().find(|(_, t)| t.iter().any(|&v| v as usize >= n))
        {
            return Err(Error::invalid(
                "triangles",
                format!("triangle {i} {t:?} indexes past the {n} vertices"),
            ));
        }
        Ok(())
    }

    /// Area-weighted vertex normals (sum of the un-normalised face normals `(b−a)×(c−a)` of the
    /// triangles around each vertex); vertices on no triangle get `(0, 0, 0)`.
    pub fn compute_vertex_normals(&mut self) {
        let mut acc = vec![Vector3::zeros(); self.positions.len()];
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| self.positions[i as usize]);
            let n = (b - a).cross(&(c - a));
            for &i in t {
                acc[i as usize] += n;
            }
        }
        for n in &mut acc {
            let len = n.norm();
            if len > 0.0 {
                *n /= len;
            }
        }
        self.normals = Some(acc);
    }

    /// Sets [`Self::uvs`] by projecting each vertex into `camera` (`cam_from_mesh` maps mesh
    /// coordinates into the camera frame): `u = (x + 0.5) / width`, `v = (y + 0.5) / height`, the
    /// `0.5` because pixel centres are at integers. Vertices that do not project get `(0, 0)`;
    /// returns how many did not.
    pub fn set_uvs_by_projection(
        &mut self,
        camera: &impl CameraModel,
        cam_from_mesh: &Isometry3<f64>,
    ) -> usize {
        let (w, h) = camera.image_size();
        let mut missed = 0;
        let uvs = self
            .positions
            .iter()
            .map(|p| {
                match camera.project(&cam_from_mesh.transform_point(&Point3::from(*p)).coords) {
                    Some(px) => {
                        [((px.x + 0.5) / w as f64) as f32, ((px.y + 0.5) / h as f64) as f32]
                    }
                    None => {
                        missed += 1;
                        [0.0, 0.0]
                    }
                }
            })
            .collect();
        self.uvs = Some(uvs);
        missed
    }

    /// Axis-aligned bounds `(min, max)`; `None` for a mesh without vertices.
    pub fn bounds(&self) -> Option<(Vector3<f64>, Vector3<f64>)> {
        let first = *self.positions.first()?;
        Some(self.positions.iter().fold((first, first), |(lo, hi), p| (lo.inf(p), hi.sup(p))))
    }
}

/// Options of [`mesh_from_disparity`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisparityMeshOptions {
    /// A triangle is dropped when one of its edges is longer (3-D) than this fraction of the
    /// nearer endpoint's distance from the camera: a depth discontinuity. Neighbouring pixels on
    /// a surface facing the camera are about `depth / f` apart (ratio `1/f`, ~0.001); a jump from
    /// 0.5 m to 0.6 m across one pixel gives 0.2.
    pub max_edge_depth_ratio: f64,
    /// A triangle is dropped when one of its edges spans more than this many pixels in the
    /// image: it bridges a hole of invalid disparities.
    pub max_edge_px: f64,
}

impl Default for DisparityMeshOptions {
    fn default() -> Self {
        DisparityMeshOptions { max_edge_depth_ratio: 0.05, max_edge_px: 3.0 }
    }
}

#[derive(Debug, Clone, Copy)]
struct PixelVertex {
    pos: Point2<f64>,
    index: u32,
}

impl HasPosition for PixelVertex {
    type Scalar = f64;
    fn position(&self) -> Point2<f64> {
        self.pos
    }
}

/// 2.5-D mesh of a triangulated disparity map: the Delaunay triangulation (spade) of the valid
/// pixels' image positions, lifted to their 3-D points, without the triangles that cross a depth
/// discontinuity or a hole (see [`DisparityMeshOptions`]) or that lie outside `mask` (non-zero =
/// inside; a triangle is kept when its three vertices and its centroid pixel are inside).
///
/// Vertices are the cloud's points in its order (colours copied), `uvs` are the pixel positions
/// in the left rectified image (see [`TriMesh::uvs`]), `normals` the area-weighted vertex
/// normals, and triangles are oriented to face the camera (the origin of the cloud's frame).
/// Vertices left on no triangle stay in the mesh (so indices match the cloud).
pub fn mesh_from_disparity(
    cloud: &DisparityCloud,
    image_size: (u32, u32),
    mask: Option<&GrayImage>,
    opts: &DisparityMeshOptions,
) -> Result<TriMesh> {
    let pts = &cloud.cloud.positions;
    if pts.len() != cloud.pixels.len() {
        return Err(Error::Mismatch(format!(
            "{} points but {} pixels in the disparity cloud",
            pts.len(),
            cloud.pixels.len()
        )));
    }
    if let Some(m) = mask
        && m.dimensions() != image_size
    {
        return Err(Error::Mismatch(format!(
            "mask is {}x{} but the image is {}x{}",
            m.width(),
            m.height(),
            image_size.0,
            image_size.1
        )));
    }
    crate::error::ensure_positive("max_edge_depth_ratio", opts.max_edge_depth_ratio)?;
    crate::error::ensure_positive("max_edge_px", opts.max_edge_px)?;
    let inside = |x: u32, y: u32| {
        mask.is_none_or(|m| x < m.width() && y < m.height() && m.get_pixel(x, y).0[0] != 0)
    };
    let verts: Vec<PixelVertex> = cloud
        .pixels
        .iter()
        .enumerate()
        .filter(|(_, p)| inside(p[0], p[1]))
        .map(|(i, p)| PixelVertex { pos: Point2::new(p[0] as f64, p[1] as f64), index: i as u32 })
        .collect();
    let mut triangles = Vec::new();
    if verts.len() >= 3 {
        let dt = DelaunayTriangulation::<PixelVertex>::bulk_load(verts).map_err(|e| {
            Error::Numerical(format!(
                "Delaunay triangulation of the disparity pixels failed: {e:?}"
            ))
        })?;
        let max_px2 = opts.max_edge_px * opts.max_edge_px;
        for face in dt.inner_faces() {
            let vs = face.vertices();
            let idx = vs.map(|v| v.data().index);
            let px = vs.map(|v| v.data().pos);
            let p = idx.map(|i| pts[i as usize]);
            let edge_ok = |a: usize, b: usize| {
                let dx = px[a].x - px[b].x;
                let dy = px[a].y - px[b].y;
                let near = p[a].norm().min(p[b].norm());
                dx * dx + dy * dy <= max_px2
                    && (p[a] - p[b]).norm() <= opts.max_edge_depth_ratio * near
            };
            if !(edge_ok(0, 1) && edge_ok(1, 2) && edge_ok(2, 0)) {
                continue;
            }
            let cx = ((px[0].x + px[1].x + px[2].x) / 3.0).round() as u32;
            let cy = ((px[0].y + px[1].y + px[2].y) / 3.0).round() as u32;
            if !inside(cx, cy) {
                continue;
            }
            let n = (p[1] - p[0]).cross(&(p[2] - p[0]));
            // The camera sits at the origin: face it.
            triangles.push(if n.dot(&-p[0]) >= 0.0 { idx } else { [idx[0], idx[2], idx[1]] });
        }
    }
    Ok(lift(pts, cloud.cloud.colors.as_deref(), &cloud.pixels, image_size, triangles))
}

/// The mesh of a disparity grid's points straight from the grid
/// ([`OrganisedCloud::grid_triangles`]: two triangles per 2x2 quad of valid pixels, none across
/// a depth discontinuity of [`DisparityMeshOptions::max_edge_depth_ratio`], none with a pixel
/// outside `mask`), with the vertices, colours, UVs and normals that [`mesh_from_disparity`]
/// gives. [`DisparityMeshOptions::max_edge_px`] does not apply: grid edges span 1 or √2 pixels,
/// so no triangle bridges a hole. O(pixels), no triangulation to build: several times faster
/// than the Delaunay mesh.
pub fn mesh_from_grid(
    org: &OrganisedCloud<'_>,
    colors: Option<&[[u8; 3]]>,
    mask: Option<&GrayImage>,
    opts: &DisparityMeshOptions,
) -> Result<TriMesh> {
    if let Some(c) = colors
        && c.len() != org.len()
    {
        return Err(Error::Mismatch(format!("{} colours for {} points", c.len(), org.len())));
    }
    let triangles = org.grid_triangles(opts.max_edge_depth_ratio, mask)?;
    let (w, h) = org.size();
    Ok(lift(org.positions(), colors, org.pixels(), (w as u32, h as u32), triangles))
}

/// The mesh of `triangles` over the grid points `positions` (seen through `pixels` of an image of
/// `image_size`): colours copied, UVs the pixel centres, area-weighted vertex normals.
fn lift(
    positions: &[Vector3<f64>],
    colors: Option<&[[u8; 3]]>,
    pixels: &[[u32; 2]],
    image_size: (u32, u32),
    triangles: Vec<[u32; 3]>,
) -> TriMesh {
    let (w, h) = (image_size.0 as f64, image_size.1 as f64);
    let mut mesh = TriMesh {
        positions: positions.to_vec(),
        normals: None,
        colors: colors.map(<[_]>::to_vec),
        uvs: Some(
            pixels
                .iter()
                .map(|p| [((p[0] as f64 + 0.5) / w) as f32, ((p[1] as f64 + 0.5) / h) as f32])
                .collect(),
        ),
        triangles,
    };
    mesh.compute_vertex_normals();
    mesh
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::PointCloud;

    /// A 40x30 "disparity cloud" of two fronto-parallel planes (left half at 0.5 m, right half at
    /// 0.8 m) seen by a pinhole with f = 100 px, with a 4x4 hole of invalid pixels.
    fn two_planes() -> DisparityCloud {
        let (f, cx, cy) = (100.0, 20.0, 15.0);
        let mut c = DisparityCloud { cloud: PointCloud::default(), pixels: Vec::new() };
        for y in 0..30u32 {
            for x in 0..40u32 {
                if (10..14).contains(&x) && (10..14).contains(&y) {
                    continue;
                }
                let z = if x < 20 { 0.5 } else { 0.8 };
                c.cloud.positions.push(Vector3::new(
                    (x as f64 - cx) * z / f,
                    (y as f64 - cy) * z / f,
                    z,
                ));
                c.pixels.push([x, y]);
            }
        }
        c
    }

    /// No kept triangle crosses the depth jump or the hole; every triangle faces the camera;
    /// vertex normals are (0, 0, −1) on the planes' interiors; nearly all of each plane is covered.
    #[test]
    fn delaunay_mesh_drops_discontinuities_and_holes() {
        let c = two_planes();
        let m = mesh_from_disparity(&c, (40, 30), None, &DisparityMeshOptions::default()).unwrap();
        m.validate().unwrap();
        for t in &m.triangles {
            let p = t.map(|i| m.positions[i as usize]);
            let z = p.map(|p| p.z);
            assert!(z.iter().all(|&v| v == z[0]), "triangle across the jump: {z:?}");
            let n = (p[1] - p[0]).cross(&(p[2] - p[0]));
            assert!(n.dot(&-p[0]) > 0.0, "triangle faces away from the camera");
            for &i in t {
                let [x, y] = c.pixels[i as usize];
                assert!(!((10..14).contains(&x) && (10..14).contains(&y)));
            }
        }
        // Grid of 20x30 and 20x30 pixels: 2·19·29 triangles per plane, minus those at the hole.
        let full = 2 * (2 * 19 * 29);
        assert!(
            m.triangles.len() > full - 60 && m.triangles.len() < full,
            "{} triangles",
            m.triangles.len()
        );
        let normals = m.normals.as_ref().unwrap();
        let i = c.pixels.iter().position(|p| *p == [5, 5]).unwrap();
        assert!((normals[i] - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
        let uv = m.uvs.as_ref().unwrap()[i];
        assert_eq!(uv, [5.5 / 40.0, 5.5 / 30.0]);
    }

    /// With a mask covering only the left half, no triangle touches the right half.
    #[test]
    fn mask_restricts_the_mesh() {
        let c = two_planes();
        let mask = GrayImage::from_fn(40, 30, |x, _| image::Luma([if x < 20 { 255 } else { 0 }]));
        let m = mesh_from_disparity(&c, (40, 30), Some(&mask), &DisparityMeshOptions::default())
            .unwrap();
        assert!(!m.triangles.is_empty());
        assert!(m.triangles.iter().flatten().all(|&i| c.pixels[i as usize][0] < 20));
        let bad = GrayImage::new(3, 3);
        assert!(
            mesh_from_disparity(&c, (40, 30), Some(&bad), &DisparityMeshOptions::default())
                .is_err()
        );
    }

    fn grid_mesh(c: &DisparityCloud, mask: Option<&GrayImage>) -> TriMesh {
        let org = OrganisedCloud::new(&c.cloud.positions, &c.pixels, (40, 30)).unwrap();
        mesh_from_grid(&org, c.cloud.colors.as_deref(), mask, &DisparityMeshOptions::default())
            .unwrap()
    }

    /// Edges of `m` (sorted vertex pairs) with the number of triangles using each.
    fn edge_uses(m: &TriMesh) -> std::collections::HashMap<(u32, u32), usize> {
        let mut uses = std::collections::HashMap::new();
        for t in &m.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *uses.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            }
        }
        uses
    }

    /// The grid mesh of the two planes: one vertex per point; every triangle within one 2x2
    /// pixel quad, on one plane (none across the 0.3 m jump or touching the hole) and facing
    /// the camera; exactly two triangles per complete quad, one per quad with three corners at
    /// the hole's corners (2·19·29 per plane − 2·25 for the 5x5 quads touching the hole + 4);
    /// every edge used by at most two triangles, and a hole-free plane's only single-use edges
    /// are its rim (2·(19 + 29) of them): no gaps inside a surface. UVs and interior normals as
    /// the Delaunay mesh has them.
    #[test]
    fn grid_mesh_is_closed_within_surfaces_and_drops_discontinuities() {
        let c = two_planes();
        let m = grid_mesh(&c, None);
        m.validate().unwrap();
        assert_eq!(m.positions, c.cloud.positions);
        assert_eq!(m.triangles.len(), 2 * (2 * 19 * 29) - 2 * 25 + 4);
        for t in &m.triangles {
            let p = t.map(|i| m.positions[i as usize]);
            assert!(p.iter().all(|q| q.z == p[0].z), "triangle across the jump: {p:?}");
            let n = (p[1] - p[0]).cross(&(p[2] - p[0]));
            assert!(n.dot(&-p[0]) > 0.0, "triangle faces away from the camera");
            let px = t.map(|i| c.pixels[i as usize]);
            let (x0, y0) =
                (px.iter().map(|q| q[0]).min().unwrap(), px.iter().map(|q| q[1]).min().unwrap());
            assert!(
                px.iter().all(|q| q[0] - x0 <= 1 && q[1] - y0 <= 1),
                "triangle outside one quad: {px:?}"
            );
        }
        let uses = edge_uses(&m);
        assert!(uses.values().all(|&u| u <= 2));
        // The right plane (x >= 20) has no hole: its single-use edges are its rim.
        let rim = uses
            .iter()
            .filter(|&(&(a, b), &u)| {
                u == 1 && c.pixels[a as usize][0] >= 20 && c.pixels[b as usize][0] >= 20
            })
            .count();
        assert_eq!(rim, 2 * (19 + 29));
        let d = mesh_from_disparity(&c, (40, 30), None, &DisparityMeshOptions::default()).unwrap();
        assert_eq!(m.uvs, d.uvs);
        let i = c.pixels.iter().position(|p| *p == [5, 5]).unwrap();
        assert!((m.normals.as_ref().unwrap()[i] - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
    }

    /// A quad with one corner across a depth jump keeps the one triangle of the other three
    /// corners (the diagonal that keeps more triangles wins); with a mask, no triangle has a
    /// pixel outside it; a mask of another size and a non-positive ratio are errors.
    #[test]
    fn grid_mesh_keeps_what_it_can_at_an_edge_and_obeys_the_mask() {
        let mut c = two_planes();
        // Lift pixel (30, 20) 0.2 m nearer: its 4 quads lose it but keep their other triangle.
        let i = c.pixels.iter().position(|p| *p == [30, 20]).unwrap();
        c.cloud.positions[i] *= 0.6 / 0.8;
        let m = grid_mesh(&c, None);
        assert!(m.triangles.iter().all(|t| !t.contains(&(i as u32))));
        assert_eq!(m.triangles.len(), 2 * (2 * 19 * 29) - 2 * 25 + 4 - 4);
        let mask = GrayImage::from_fn(40, 30, |x, _| image::Luma([if x < 20 { 255 } else { 0 }]));
        let m = grid_mesh(&two_planes(), Some(&mask));
        assert_eq!(m.triangles.len(), 2 * 19 * 29 - 2 * 25 + 4);
        assert!(m.triangles.iter().flatten().all(|&i| c.pixels[i as usize][0] < 20));
        let org = OrganisedCloud::new(&c.cloud.positions, &c.pixels, (40, 30)).unwrap();
        assert!(
            mesh_from_grid(
                &org,
                None,
                Some(&GrayImage::new(3, 3)),
                &DisparityMeshOptions::default()
            )
            .is_err()
        );
        let bad = DisparityMeshOptions { max_edge_depth_ratio: 0.0, ..Default::default() };
        assert!(mesh_from_grid(&org, None, None, &bad).is_err());
        assert!(
            mesh_from_grid(&org, Some(&[[0, 0, 0]]), None, &DisparityMeshOptions::default())
                .is_err()
        );
    }

    /// Projection UVs of a vertex on the optical axis are the image centre's pixel + 0.5.
    #[test]
    fn uvs_by_projection() {
        let cam = crate::camera::PinholeCamera::ideal(64, 48, 50.0);
        let mut m = TriMesh {
            positions: vec![Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.0, 0.0, -1.0)],
            ..Default::default()
        };
        let missed = m.set_uvs_by_projection(&cam, &Isometry3::identity());
        assert_eq!(missed, 1);
        let uv = m.uvs.unwrap()[0];
        assert!(
            (uv[0] - (cam.cx as f32 + 0.5) / 64.0).abs() < 1e-7
                && (uv[1] - (cam.cy as f32 + 0.5) / 48.0).abs() < 1e-7
        );
    }
}
