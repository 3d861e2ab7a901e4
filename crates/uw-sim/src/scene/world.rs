//! The scene's objects: the built-in meshes (board, fish, head, seabed; the random bodies of
//! [`crate::objects`]), the world of target and clutter in the left camera frame, ray casting
//! through its [`Bvh`] and the objects' solid textures.

use super::ObjectOverride;
use super::spec::SceneSpec;
use crate::objects::{SceneKind, TextureFamily, TextureSpec, fbm, grid_mesh, smoothstep};
use image::RgbImage;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::path::Path;
use uw_core::camera::Ray;
use uw_core::error::{Error, Result};
use uw_core::geometry::bvh::Bvh;
use uw_core::mesh::TriMesh;

/// Fish: length 0.30 m along x (head at +x), height along y, flattened along z; forked tail fin.
///
/// The body is closed, wound counter-clockwise seen from outside (normals outward); the fins are
/// flat, so each is two-sided: one copy of its triangles (and vertices) facing −z, one facing
/// +z, so whichever side a camera sees has a face turned to it.
pub(crate) fn fish_mesh() -> TriMesh {
    let (l, hmax) = (0.30, 0.045);
    let mut m = grid_mesh(48, 32, |th, ph| {
        let s = th / std::f64::consts::PI; // 0 = nose, 1 = tail
        let x = l * (0.5 - s);
        // Fuller towards the head, thin at the tail stem.
        let prof = (std::f64::consts::PI * s).sin().powf(0.8) * (1.0 - 0.55 * s) + 0.0;
        let hy = hmax * prof.max(0.0) + 0.004 * (s - 0.9).max(0.0) * 10.0 * (1.0 - s) * 10.0;
        let hz = 0.38 * hy;
        Vector3::new(x, hy * ph.sin(), hz * ph.cos())
    });
    // This parametrisation runs (θ, φ) clockwise seen from outside: turn every triangle round.
    m.triangles.iter_mut().for_each(|t| t.swap(1, 2));
    let tx = -l / 2.0;
    let fins = [
        Vector3::new(tx + 0.02, 0.0, 0.0),
        Vector3::new(tx - 0.07, -0.055, 0.0),
        Vector3::new(tx - 0.045, 0.0, 0.0),
        Vector3::new(tx - 0.07, 0.055, 0.0),
        // Dorsal fin.
        Vector3::new(0.04, -hmax * 0.92, 0.0),
        Vector3::new(-0.03, -hmax * 0.80, 0.0),
        Vector3::new(-0.01, -hmax - 0.035, 0.0),
    ];
    // Counter-clockwise seen from −z (x right, y down: (b − a) × (c − a) points to −z).
    let front = [[0u32, 2, 1], [0, 3, 2], [4, 6, 5]];
    for side in 0..2 {
        let base = m.positions.len() as u32;
        m.positions.extend(fins);
        m.triangles.extend(front.iter().map(|t| {
            let t = t.map(|i| base + i);
            if side == 0 { t } else { [t[0], t[2], t[1]] }
        }));
    }
    m
}

/// Head: an ellipsoid (0.16 × 0.21 × 0.18 m) with a nose towards −z (the camera), a chin and
/// two ears at ±x.
fn head_mesh() -> TriMesh {
    let bump = |d: &Vector3<f64>, axis: Vector3<f64>, width: f64, height: f64| {
        let c = d.dot(&axis.normalize()).clamp(-1.0, 1.0);
        height * (-0.5 * (c.acos() / width).powi(2)).exp()
    };
    grid_mesh(48, 64, |th, ph| {
        let d = Vector3::new(th.sin() * ph.cos(), -th.cos(), th.sin() * ph.sin());
        let base = Vector3::new(0.08 * d.x, 0.105 * d.y, 0.09 * d.z);
        let r = bump(&d, Vector3::new(0.0, 0.1, -1.0), 0.18, 0.035)
            + bump(&d, Vector3::new(0.0, 0.9, -0.6), 0.25, 0.012)
            + bump(&d, Vector3::new(1.0, 0.0, 0.1), 0.16, 0.022)
            + bump(&d, Vector3::new(-1.0, 0.0, 0.1), 0.16, 0.022)
            - bump(&d, Vector3::new(0.35, -0.25, -1.0), 0.1, 0.008)
            - bump(&d, Vector3::new(-0.35, -0.25, -1.0), 0.1, 0.008);
        base + d * r
    })
}

/// Seabed in its own frame: heightfield `z = h(x, y)` over 1.4 × 1.1 m (x, y), rocks and ripples.
fn seabed_mesh(seed: u64) -> TriMesh {
    crate::objects::heightfield(140, 110, 1.4, 1.1, |x, y| {
        let rocks = fbm(&Vector3::new(x * 6.0, y * 6.0, 0.5), seed ^ 0x5EAB, 4);
        let ripples =
            0.004 * (x * 70.0 + 3.0 * fbm(&Vector3::new(x * 3.0, y * 3.0, 2.0), seed, 2)).sin();
        -0.08 * (rocks - 0.5).max(-0.1) * 2.0 + ripples
    })
}

fn board_mesh() -> TriMesh {
    let (hw, hh) = (0.15, 0.12);
    TriMesh {
        positions: vec![
            Vector3::new(-hw, -hh, 0.0),
            Vector3::new(hw, -hh, 0.0),
            Vector3::new(hw, hh, 0.0),
            Vector3::new(-hw, hh, 0.0),
        ],
        triangles: vec![[0, 2, 1], [0, 3, 2]],
        ..Default::default()
    }
}

/// One object of the world: its kind (for the built-in textures), texture, pose.
pub(super) struct Object {
    kind: SceneKind,
    /// Seed of its built-in texture.
    seed: u64,
    texture: TextureSpec,
    image: Option<RgbImage>,
    smooth: bool,
    pub(super) object_from_left: Isometry3<f64>,
    /// Scale applied to the mesh (object frame coordinates are divided by it for textures, so a
    /// scaled object keeps its texture's look).
    scale: f64,
    tex_bounds: (Vector3<f64>, Vector3<f64>),
}

pub(super) struct World {
    pub(super) seed: u64,
    pub(super) bvh: Bvh,
    /// All objects' triangles in the left frame, with vertex normals for smooth objects.
    mesh: TriMesh,
    /// Object of each triangle (0: the target).
    tri_object: Vec<u16>,
    pub(super) objects: Vec<Object>,
    /// The target's triangles only (left frame).
    pub(super) target_mesh: TriMesh,
    /// Smallest z of the target, metres.
    pub(super) target_front_z: f64,
    /// Horizontal extent of the target, metres.
    pub(super) target_x: (f64, f64),
    pub(super) mesh_scale: f64,
}

pub(super) struct SurfaceHit {
    pub(super) t: f64,
    pub(super) p: Vector3<f64>,
    /// Unit normal facing the ray's origin.
    pub(super) n: Vector3<f64>,
    pub(super) albedo: [f64; 3],
    /// Whether the hit is on the target.
    pub(super) target: bool,
}

/// A built-in object's mesh in its own frame, its default rotation, whether it is smooth, and
/// the scale that brings a mesh file to 0.30 m.
fn object_mesh(kind: &SceneKind, seed: u64) -> Result<(TriMesh, UnitQuaternion<f64>, bool, f64)> {
    let yaw = |deg: f64| UnitQuaternion::from_axis_angle(&Vector3::y_axis(), deg.to_radians());
    Ok(match kind {
        SceneKind::Board => (board_mesh(), yaw(15.0), false, 1.0),
        SceneKind::Fish => (fish_mesh(), yaw(20.0), true, 1.0),
        SceneKind::Head => (head_mesh(), yaw(-15.0), true, 1.0),
        // Tilted back by 30°: the top of the image sees farther seabed.
        SceneKind::Seabed => (
            seabed_mesh(seed),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), (-30f64).to_radians()),
            true,
            1.0,
        ),
        SceneKind::Blob => (crate::objects::blob_mesh(seed), UnitQuaternion::identity(), true, 1.0),
        SceneKind::Terrain => {
            (crate::objects::terrain_mesh(seed), UnitQuaternion::identity(), true, 1.0)
        }
        SceneKind::Screen => {
            (crate::objects::screen_mesh(), UnitQuaternion::identity(), false, 1.0)
        }
        SceneKind::Mesh(path) => {
            let mut mesh = uw_core::export::mesh_io::load_mesh(path)?;
            let (lo, hi) = mesh.bounds().ok_or_else(|| {
                Error::invalid("scene", format!("the mesh {} has no vertices", path.display()))
            })?;
            let ext = (hi - lo).max();
            if !(ext > 0.0 && ext.is_finite()) {
                return Err(Error::invalid(
                    "scene",
                    format!("the mesh {} has a degenerate extent {ext}", path.display()),
                ));
            }
            let scale = 0.30 / ext;
            let c = (lo + hi) / 2.0;
            mesh.positions.iter_mut().for_each(|p| *p = (*p - c) * scale);
            (mesh, UnitQuaternion::identity(), true, scale)
        }
    })
}

fn load_texture_image(path: &Path) -> Result<RgbImage> {
    Ok(uw_core::image_io::read_png(path, &uw_core::image_io::PngLimits::default())?.to_rgb8())
}

impl World {
    pub(super) fn build(
        spec: &SceneSpec,
        baseline_m: f64,
        object: Option<&ObjectOverride>,
    ) -> Result<World> {
        let mut parts: Vec<(TriMesh, Object)> = Vec::new();
        // The target: its own mesh and pose, or the frame's override (a sequence's fish).
        let (mesh, left_from_object, smooth, file_scale, pose_scale) = match object {
            Some(o) => (o.mesh.clone(), o.left_from_object, true, 1.0, 1.0),
            None => {
                let (mesh, rot, smooth, file_scale) = object_mesh(&spec.scene, spec.seed)?;
                let (left_from_object, pose_scale) = match &spec.pose {
                    Some(p) => (p.isometry(), p.scale),
                    None => (
                        Isometry3::from_parts(
                            Translation3::new(baseline_m / 2.0, 0.0, spec.depth_m),
                            rot,
                        ),
                        1.0,
                    ),
                };
                (mesh, left_from_object, smooth, file_scale, pose_scale)
            }
        };
        let texture = match (&spec.texture, &spec.target_texture) {
            (Some(path), _) => TextureSpec {
                family: TextureFamily::Image,
                image: Some(path.clone()),
                ..TextureSpec::default_for_kind()
            },
            (None, Some(t)) => t.clone(),
            (None, None) => TextureSpec::default_for_kind(),
        };
        parts.push((
            mesh,
            Object::new(
                spec.scene.clone(),
                spec.seed,
                texture,
                smooth,
                left_from_object,
                pose_scale,
            )?,
        ));
        for (i, c) in spec.clutter.iter().enumerate() {
            let (mesh, _, smooth, _) = object_mesh(&c.kind, c.seed)?;
            let obj = Object::new(
                c.kind.clone(),
                c.seed,
                c.texture.clone(),
                smooth,
                c.pose.isometry(),
                c.pose.scale,
            )
            .map_err(|e| Error::invalid(format!("clutter[{i}]"), e.to_string()))?;
            parts.push((mesh, obj));
        }
        let mut all = TriMesh::default();
        let mut normals = Vec::new();
        let mut tri_object = Vec::new();
        let mut objects = Vec::new();
        let mut target_mesh = TriMesh::default();
        for (k, (mut mesh, mut obj)) in parts.into_iter().enumerate() {
            obj.tex_bounds = mesh.bounds().unwrap_or((Vector3::zeros(), Vector3::zeros()));
            let left_from_object = obj.object_from_left.inverse();
            mesh.positions.iter_mut().for_each(|p| {
                *p = left_from_object.transform_point(&(*p * obj.scale).into()).coords
            });
            mesh.normals = None;
            mesh.compute_vertex_normals();
            mesh.validate().map_err(|e| {
                if k == 0 {
                    e
                } else {
                    Error::invalid(format!("clutter[{}]", k - 1), e.to_string())
                }
            })?;
            if k == 0 {
                target_mesh = mesh.clone();
                if !obj.smooth {
                    target_mesh.normals = None;
                }
            }
            let base = all.positions.len() as u32;
            all.positions.extend(&mesh.positions);
            normals.extend(mesh.normals.unwrap_or_default());
            all.triangles.extend(mesh.triangles.iter().map(|t| t.map(|i| i + base)));
            tri_object.extend(std::iter::repeat_n(k as u16, mesh.triangles.len()));
            objects.push(obj);
        }
        all.normals = Some(normals);
        let (lo, hi) = target_mesh.bounds().unwrap_or((Vector3::zeros(), Vector3::zeros()));
        Ok(World {
            seed: spec.seed,
            bvh: Bvh::new(&all),
            mesh: all,
            tri_object,
            objects,
            target_mesh,
            target_front_z: lo.z,
            target_x: (lo.x, hi.x),
            mesh_scale: file_scale * pose_scale,
        })
    }

    pub(super) fn intersect(&self, ray: &Ray, t_max: f64) -> Option<SurfaceHit> {
        let h = self.bvh.intersect(ray, 1e-9, t_max)?;
        let tri = self.mesh.triangles[h.triangle as usize];
        let k = self.tri_object[h.triangle as usize] as usize;
        let obj = &self.objects[k];
        let [a, b, c] = tri.map(|i| self.mesh.positions[i as usize]);
        let geo = (b - a).cross(&(c - a)).normalize();
        let mut n = match (&self.mesh.normals, obj.smooth) {
            (Some(ns), true) => {
                let (u, v) = h.uv;
                let s = ns[tri[0] as usize] * (1.0 - u - v)
                    + ns[tri[1] as usize] * u
                    + ns[tri[2] as usize] * v;
                if s.norm() > 1e-12 { s.normalize() } else { geo }
            }
            _ => geo,
        };
        if n.dot(&ray.dir) > 0.0 {
            n = -n;
        }
        let p = ray.at(h.t);
        Some(SurfaceHit { t: h.t, p, n, albedo: obj.albedo(&p), target: k == 0 })
    }
}

impl Object {
    fn new(
        kind: SceneKind,
        seed: u64,
        texture: TextureSpec,
        smooth: bool,
        left_from_object: Isometry3<f64>,
        scale: f64,
    ) -> Result<Object> {
        texture.validate("texture")?;
        let image = match (&texture.family, &texture.image) {
            (TextureFamily::Image, Some(p)) => Some(load_texture_image(p)?),
            _ => None,
        };
        Ok(Object {
            kind,
            seed,
            texture,
            image,
            smooth,
            object_from_left: left_from_object.inverse(),
            scale,
            tex_bounds: (Vector3::zeros(), Vector3::zeros()),
        })
    }

    /// Solid texture in the object frame (unscaled coordinates).
    fn albedo(&self, p_left: &Vector3<f64>) -> [f64; 3] {
        let q = self.object_from_left.transform_point(&(*p_left).into()).coords / self.scale;
        if let Some(img) = &self.image {
            let (lo, hi) = self.tex_bounds;
            let u = ((q.x - lo.x) / (hi.x - lo.x).max(1e-12)).clamp(0.0, 1.0);
            let v = ((q.y - lo.y) / (hi.y - lo.y).max(1e-12)).clamp(0.0, 1.0);
            let (w, h) = img.dimensions();
            let px = img
                .get_pixel(((u * w as f64) as u32).min(w - 1), ((v * h as f64) as u32).min(h - 1))
                .0;
            return px.map(|c| srgb_to_linear(c as f64 / 255.0));
        }
        if self.texture.family != TextureFamily::Default {
            return crate::objects::procedural_albedo(&self.texture, &q);
        }
        let s = self.seed;
        let n1 = fbm(&(q * 25.0), s ^ 1, 4);
        let n2 = fbm(&(q * 140.0), s ^ 2, 2);
        let n3 = fbm(&(q * 9.0), s ^ 3, 3);
        match self.kind {
            SceneKind::Board
            | SceneKind::Mesh(_)
            | SceneKind::Blob
            | SceneKind::Terrain
            | SceneKind::Screen => {
                let g = 0.15 + 0.75 * (0.55 * n1 + 0.45 * n2);
                [g * (0.7 + 0.6 * n3), g, g * (1.3 - 0.6 * n3)]
            }
            SceneKind::Fish => {
                let back = smoothstep(0.03, -0.03, q.y); // 1 on top (y < 0)
                let stripes = 0.5 + 0.5 * (q.x * 90.0 + 6.0 * n3).sin();
                let scales = 0.85 + 0.3 * n2;
                let g = (0.75 - 0.45 * back - 0.2 * stripes * back) * scales;
                [g * 0.9, g, g * (1.0 + 0.2 * back)]
            }
            SceneKind::Head => {
                let g = 0.55 + 0.25 * n1 + 0.1 * n2;
                [g, g * 0.75, g * 0.62]
            }
            SceneKind::Seabed => {
                let pebbles = smoothstep(0.62, 0.7, fbm(&(q * 60.0), s ^ 4, 2));
                let g = 0.35 + 0.35 * n1 + 0.15 * n2 - 0.2 * pebbles;
                [g * 1.05, g, g * 0.8]
            }
        }
    }
}

fn srgb_to_linear(c: f64) -> f64 {
    if c <= 0.04045 { c / 12.92 } else { ((c + 0.055) / 1.055).powf(2.4) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::test_support::{board_plane, rig, spec, tmpdir};
    use crate::scene::{BubblePreset, PatternKind, render_scene};
    use uw_core::camera::CameraModel;

    /// Property: in every built-in object's truth mesh (the target, left camera frame), each
    /// face the camera sees first along the ray to its centroid is wound counter-clockwise seen
    /// from the camera (its face normal `(b − a) × (c − a)` points to the camera), and each of
    /// its stored vertex normals (objects that store them) points to the face's side, within 90
    /// degrees of the face normal (100 % of faces; a flat two-sided part is a pair of opposite
    /// faces, of which the one turned to the camera is checked). The stored normals are not
    /// required to face the camera themselves: next to a bump's silhouette a smooth normal turns
    /// past the view direction on faces seen at a grazing angle (the blob has 10 such faces of
    /// 1786, cosine 0.11-0.38, their normals within 52 degrees of the face's). The closed
    /// objects are oriented outward as a whole: signed volume > 0.
    #[test]
    fn truth_meshes_face_the_camera_where_it_sees_them() {
        for kind in [
            SceneKind::Board,
            SceneKind::Fish,
            SceneKind::Head,
            SceneKind::Seabed,
            SceneKind::Blob,
            SceneKind::Terrain,
            SceneKind::Screen,
        ] {
            let s = spec(kind.clone(), PatternKind::Dots, BubblePreset::None, (96, 80));
            let world = World::build(&s, 0.1, None).unwrap();
            let m = &world.target_mesh;
            // Objects without stored normals (flat-shaded) have only their faces to check.
            let normals = m.normals.clone();
            let face = |t: &[u32; 3]| {
                let [a, b, c] = t.map(|i| m.positions[i as usize]);
                ((b - a).cross(&(c - a)), (a + b + c) / 3.0)
            };
            let (mut seen, mut bad) = (0, Vec::new());
            let step = (m.triangles.len() / 4000).max(1);
            for (k, t) in m.triangles.iter().enumerate().step_by(step) {
                let (n, c) = face(t);
                if n.norm() < 1e-14 {
                    continue;
                }
                let ray = uw_core::camera::Ray { origin: Vector3::zeros(), dir: c.normalize() };
                let Some(hit) = world.bvh.intersect(&ray, 1e-9, f64::INFINITY) else { continue };
                if (hit.t - c.norm()).abs() > 1e-9 * c.norm() {
                    continue; // hidden behind another face
                }
                // A face sharing this centroid but facing the other way: a two-sided part.
                let twin_faces_camera = m.triangles.iter().any(|u| {
                    let (nu, cu) = face(u);
                    (cu - c).norm() < 1e-12 && nu.dot(&-c) > 0.0
                });
                if n.dot(&-c) < 0.0 && twin_faces_camera {
                    continue;
                }
                seen += 1;
                // Cosine between the face normal and the direction to the camera.
                let cos = n.dot(&-c) / (n.norm() * c.norm());
                // Each stored normal on its face's side, within 90 degrees of the face normal
                // (an inverted normal field, 180 degrees off, fails this; measured, smooth normals
                // turn at most 79 degrees from a face on the bumpy blob, 17-37 on the others).
                let turned = normals.as_ref().is_some_and(|ns| {
                    t.iter().any(|&i| {
                        let v = ns[i as usize];
                        v.dot(&n) <= 0.0
                    })
                });
                if cos <= 0.0 || turned {
                    bad.push((k, cos));
                }
            }
            // The board is a few large triangles; the other objects have thousands.
            let sampled = m.triangles.len().div_ceil(step);
            assert!(
                seen >= 20.min(sampled / 2).max(1),
                "{kind:?}: only {seen} of {sampled} faces visible"
            );
            assert!(
                bad.is_empty(),
                "{kind:?}: {} of {seen} visible faces face away: {bad:?}",
                bad.len()
            );
            if matches!(kind, SceneKind::Head | SceneKind::Blob) {
                let vol: f64 = m
                    .triangles
                    .iter()
                    .map(|t| {
                        let [a, b, c] = t.map(|i| m.positions[i as usize]);
                        a.dot(&b.cross(&c)) / 6.0
                    })
                    .sum();
                assert!(vol > 0.0, "{kind:?}: signed volume {vol}");
            }
        }
        // The fish body alone (without its flat fins) is closed and outward.
        let fish = fish_mesh();
        let body = 48 * 32 * 2; // grid_mesh(48, 32): two triangles per cell
        let vol: f64 = fish.triangles[..body]
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| fish.positions[i as usize]);
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum();
        assert!(vol > 0.0, "fish body signed volume {vol}");
    }

    #[test]
    fn every_builtin_object_and_a_mesh_file_render_with_a_plausible_mask() {
        // Property: fish, head and an OBJ cube cover 2-80 % of a 96x80 left image, the seabed
        // over 90 %; depths on the mask are within 0.3 m of depth_m (seabed: 0.2..1.2 m).
        let dir = tmpdir("mesh");
        std::fs::create_dir_all(&dir).unwrap();
        let obj = dir.join("cube.obj");
        std::fs::write(
            &obj,
            "v -1 -1 -1\nv 1 -1 -1\nv 1 1 -1\nv -1 1 -1\nv -1 -1 1\nv 1 -1 1\nv 1 1 1\nv -1 1 1\n\
            f 1 2 3 4\nf 5 8 7 6\nf 1 5 6 2\nf 2 6 7 3\nf 3 7 8 4\nf 4 8 5 1\n",
        )
        .unwrap();
        for kind in [SceneKind::Fish, SceneKind::Head, SceneKind::Seabed, SceneKind::Mesh(obj)] {
            let mut s = spec(kind.clone(), PatternKind::Wave, BubblePreset::None, (96, 80));
            s.rectify = false;
            let r = render_scene(&rig(), &s).unwrap();
            let on: Vec<f32> = r
                .mask
                .pixels()
                .zip(r.depth.pixels())
                .filter(|(m, _)| m.0[0] == 255)
                .map(|(_, d)| d.0[0])
                .collect();
            let frac = on.len() as f64 / (96.0 * 80.0);
            if kind == SceneKind::Seabed {
                assert!(frac > 0.9, "seabed covers {frac}");
                assert!(on.iter().all(|&d| (0.2..1.2).contains(&d)));
            } else {
                assert!(frac > 0.02 && frac < 0.8, "{} covers {frac}", kind.name());
                assert!(on.iter().all(|&d| (d as f64 - 0.6).abs() < 0.3), "{}", kind.name());
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn image_texture_is_mapped_onto_the_board() {
        // Property: with a texture whose left half is red and right half blue, board pixels
        // left of the board centre are redder (R > B) and right of it bluer (B > R) in the clean
        // image, for more than 90 % of the board pixels away from the centre line.
        let dir = tmpdir("tex");
        std::fs::create_dir_all(&dir).unwrap();
        let tex = dir.join("tex.png");
        RgbImage::from_fn(64, 64, |x, _| {
            if x < 32 { image::Rgb([250, 20, 20]) } else { image::Rgb([20, 20, 250]) }
        })
        .save(&tex)
        .unwrap();
        let mut s = spec(SceneKind::Board, PatternKind::None, BubblePreset::None, (96, 80));
        s.texture = Some(tex);
        s.rectify = false;
        s.water.attenuation_rgb_per_m = [0.2, 0.2, 0.2];
        let r = render_scene(&rig(), &s).unwrap();
        let (_, _, left_from_object) = board_plane(&r);
        let phys = r.rig.physical.unwrap();
        let cx = phys.left.project(&left_from_object.translation.vector).unwrap().x;
        let (mut ok, mut n) = (0, 0);
        for (x, y, m) in r.mask.enumerate_pixels() {
            if m.0[0] != 255 || (x as f64 - cx).abs() < 4.0 {
                continue;
            }
            let p = r.clean_left.get_pixel(x, y).0;
            n += 1;
            if (x as f64) < cx && p[0] > p[2] || (x as f64) > cx && p[2] > p[0] {
                ok += 1;
            }
        }
        assert!(n > 500 && ok as f64 > 0.9 * n as f64, "{ok}/{n}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
