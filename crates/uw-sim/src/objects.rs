//! Scene objects beyond the built-in target: random meshes (blobs), heightfield patches
//! (terrain), planar screens and walls, their poses, and procedural textures.
//!
//! # Objects
//!
//! - `blob`: a star-shaped random body, a sphere of radius 0.11 m whose radius is modulated by
//!   fractal noise on the sphere (±45 %), so every seed gives another potato, stone or coral;
//! - `terrain`: a 0.40 × 0.30 m heightfield patch facing the camera, relief up to 6 cm;
//! - `screen`: a 1.2 × 0.9 m plane facing the camera, as the paper's monitor behind the tank (as
//!   clutter: a tank wall).
//!
//! All are in their own frame (the object's centre at the origin, facing −z, the camera), placed
//! by an [`ObjectPose`] and scaled uniformly.
//!
//! # Textures
//!
//! A [`TextureSpec`] is a solid texture (a function of the point in the object's frame, so both
//! views see the same surface): fractal noise, marble veins, stripes, a 3-D checker, Voronoi cells
//! with dark borders, spots, or a PNG image projected along the object's z axis onto its bounding
//! box. Each has a feature size, a mean albedo, a contrast and a colour tint; the result is a
//! linear RGB albedo in `[0.02, 0.95]`.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use uw_core::error::{Error, Result};
use uw_core::mesh::TriMesh;

/// The target object.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SceneKind {
    /// A textured planar board.
    Board,
    /// A fish-like body with a tail fin.
    Fish,
    /// A head-like shape with nose and ears.
    Head,
    /// A seabed heightfield filling the view.
    Seabed,
    /// A triangle mesh from an OBJ or PLY file.
    Mesh(PathBuf),
    /// A random star-shaped body ([`crate::objects`]), shaped by the seed.
    Blob,
    /// A relief patch facing the camera, shaped by the seed.
    Terrain,
    /// A 1.2 × 0.9 m plane facing the camera (a screen behind the tank, a wall).
    Screen,
}

impl SceneKind {
    /// Parses `board|fish|head|seabed|blob|terrain|screen|mesh:PATH`.
    pub fn parse(s: &str) -> Result<Self> {
        Ok(match s {
            "board" => SceneKind::Board,
            "fish" => SceneKind::Fish,
            "head" => SceneKind::Head,
            "seabed" => SceneKind::Seabed,
            "blob" => SceneKind::Blob,
            "terrain" => SceneKind::Terrain,
            "screen" => SceneKind::Screen,
            _ if s.starts_with("mesh:") && s.len() > 5 => SceneKind::Mesh(PathBuf::from(&s[5..])),
            _ => {
                return Err(Error::invalid(
                    "scene",
                    format!(
                        "unknown scene {s:?}; use board, fish, head, seabed, blob, terrain, screen or mesh:PATH"
                    ),
                ));
            }
        })
    }

    /// The name as [`SceneKind::parse`] accepts it.
    pub fn name(&self) -> String {
        match self {
            SceneKind::Board => "board".into(),
            SceneKind::Fish => "fish".into(),
            SceneKind::Head => "head".into(),
            SceneKind::Seabed => "seabed".into(),
            SceneKind::Blob => "blob".into(),
            SceneKind::Terrain => "terrain".into(),
            SceneKind::Screen => "screen".into(),
            SceneKind::Mesh(p) => format!("mesh:{}", p.display()),
        }
    }
}

/// Pose and size of an object in the left camera frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObjectPose {
    /// Position of the object's centre, metres, left camera frame.
    pub centre_m: [f64; 3],
    /// Rotation: yaw (about y), pitch (about x), roll (about z), degrees; the rotation matrix is
    /// `R_y(yaw) · R_x(pitch) · R_z(roll)`.
    pub rotation_deg: [f64; 3],
    /// Uniform scale of the object's built-in size.
    #[serde(default = "one")]
    pub scale: f64,
}

fn one() -> f64 {
    1.0
}

impl ObjectPose {
    /// `left_from_object` (without the scale).
    pub fn isometry(&self) -> Isometry3<f64> {
        let [yaw, pitch, roll] = self.rotation_deg.map(f64::to_radians);
        let rot = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), pitch)
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll);
        Isometry3::from_parts(Translation3::from(Vector3::from(self.centre_m)), rot)
    }

    /// Checks the fields; errors name `what`.
    pub fn validate(&self, what: &str) -> uw_core::Result<()> {
        for (i, v) in self.centre_m.iter().chain(&self.rotation_deg).enumerate() {
            uw_core::error::ensure_finite(
                &format!("{what}.{}", if i < 3 { "centre_m" } else { "rotation_deg" }),
                *v,
            )?;
        }
        if !(self.scale > 0.01 && self.scale < 100.0) {
            return Err(uw_core::Error::invalid(
                format!("{what}.scale"),
                format!("must be within 0.01..100, got {}", self.scale),
            ));
        }
        Ok(())
    }
}

/// Families of procedural textures (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TextureFamily {
    /// The object kind's own texture (fish stripes, head skin, seabed pebbles, board noise).
    Default,
    /// Fractal value noise.
    Noise,
    /// Marble: sine veins bent by noise.
    Marble,
    /// Parallel stripes, wobbled by noise.
    Stripes,
    /// A 3-D checker.
    Checker,
    /// Voronoi cells with dark borders (pebbles, scales, tiles).
    Cells,
    /// Round spots on a jittered grid.
    Spots,
    /// The PNG in [`TextureSpec::image`].
    Image,
}

impl TextureFamily {
    /// All procedural families (not `Default` or `Image`).
    pub const PROCEDURAL: [TextureFamily; 6] = [
        TextureFamily::Noise,
        TextureFamily::Marble,
        TextureFamily::Stripes,
        TextureFamily::Checker,
        TextureFamily::Cells,
        TextureFamily::Spots,
    ];
}

/// A texture (see the module documentation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TextureSpec {
    /// The family.
    pub family: TextureFamily,
    /// Feature size, metres.
    pub scale_m: f64,
    /// Mean albedo (0..1).
    pub mean: f64,
    /// Albedo swing around the mean (0..1).
    pub contrast: f64,
    /// Colour: multiplies the albedo per channel (R, G, B).
    pub tint: [f64; 3],
    /// Seed of the texture's noise.
    pub seed: u64,
    /// For [`TextureFamily::Image`]: the PNG.
    #[serde(default)]
    pub image: Option<PathBuf>,
}

impl TextureSpec {
    /// The object kind's own texture.
    pub fn default_for_kind() -> Self {
        TextureSpec {
            family: TextureFamily::Default,
            scale_m: 0.02,
            mean: 0.5,
            contrast: 0.5,
            tint: [1.0; 3],
            seed: 0,
            image: None,
        }
    }

    /// Checks the fields; errors name `what`.
    pub fn validate(&self, what: &str) -> uw_core::Result<()> {
        for (name, v, lo, hi) in [
            ("scale_m", self.scale_m, 1e-4, 10.0),
            ("mean", self.mean, 0.0, 1.0),
            ("contrast", self.contrast, 0.0, 1.0),
        ] {
            if !(v.is_finite() && v >= lo && v <= hi) {
                return Err(uw_core::Error::invalid(
                    format!("{what}.{name}"),
                    format!("must be within {lo}..{hi}, got {v}"),
                ));
            }
        }
        if self.tint.iter().any(|t| !(t.is_finite() && (0.0..=2.0).contains(t))) {
            return Err(uw_core::Error::invalid(
                format!("{what}.tint"),
                format!("each channel must be within 0..2, got {:?}", self.tint),
            ));
        }
        if self.family == TextureFamily::Image && self.image.is_none() {
            return Err(uw_core::Error::invalid(
                format!("{what}.image"),
                "family `image` needs an image path",
            ));
        }
        Ok(())
    }
}

/// An object behind (or beside) the target, lit by the same lights and pattern, not part of the
/// target mask.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClutterObject {
    /// Kind (any [`SceneKind`]; `seabed` and `screen` make floors and walls).
    pub kind: SceneKind,
    /// Pose and scale.
    pub pose: ObjectPose,
    /// Texture.
    pub texture: TextureSpec,
    /// Seed of the object's shape (blob, terrain, seabed).
    pub seed: u64,
}

// ---------------------------------------------------------------------------------------------
// Noise (shared with the scene's own textures).

#[inline]
pub(crate) fn hash(mut x: u64) -> u64 {
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

#[inline]
fn lattice_hash(i: i64, j: i64, k: i64, seed: u64) -> u64 {
    hash(
        seed ^ hash(
            (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                ^ hash(
                    (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
                        ^ (k as u64).wrapping_mul(0x1656_67B1_9E37_79F9),
                ),
        ),
    )
}

#[inline]
pub(crate) fn lattice(i: i64, j: i64, k: i64, seed: u64) -> f64 {
    (lattice_hash(i, j, k, seed) >> 11) as f64 / (1u64 << 53) as f64
}

/// Value noise in `[0, 1]`: trilinear interpolation (smoothstep weights) of lattice values.
pub(crate) fn value_noise(p: &Vector3<f64>, seed: u64) -> f64 {
    let f = p.map(f64::floor);
    let (i, j, k) = (f.x as i64, f.y as i64, f.z as i64);
    let s = (p - f).map(|t| t * t * (3.0 - 2.0 * t));
    let mut acc = 0.0;
    for (dk, wz) in [(0, 1.0 - s.z), (1, s.z)] {
        for (dj, wy) in [(0, 1.0 - s.y), (1, s.y)] {
            for (di, wx) in [(0, 1.0 - s.x), (1, s.x)] {
                acc += wx * wy * wz * lattice(i + di, j + dj, k + dk, seed);
            }
        }
    }
    acc
}

/// Fractal value noise (`octaves` octaves, gain ½, lacunarity 2) in `[0, 1]`.
pub(crate) fn fbm(p: &Vector3<f64>, seed: u64, octaves: u32) -> f64 {
    let (mut acc, mut amp, mut norm, mut q) = (0.0, 1.0, 0.0, *p);
    for o in 0..octaves {
        acc += amp * value_noise(&q, seed.wrapping_add(o as u64 * 0x51_7CC1));
        norm += amp;
        amp *= 0.5;
        q *= 2.0;
    }
    acc / norm
}

pub(crate) fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Distances to the nearest and second-nearest jittered lattice point (Worley noise) and the
/// nearest point's hash.
fn worley(p: &Vector3<f64>, seed: u64) -> (f64, f64, u64) {
    let f = p.map(f64::floor);
    let (mut d1, mut d2, mut id) = (f64::INFINITY, f64::INFINITY, 0);
    for dk in -1..=1i64 {
        for dj in -1..=1i64 {
            for di in -1..=1i64 {
                let (i, j, k) = (f.x as i64 + di, f.y as i64 + dj, f.z as i64 + dk);
                let h = lattice_hash(i, j, k, seed);
                let jit = Vector3::new(
                    (h & 0xFFFF) as f64 / 65535.0,
                    ((h >> 16) & 0xFFFF) as f64 / 65535.0,
                    ((h >> 32) & 0xFFFF) as f64 / 65535.0,
                );
                let q =
                    Vector3::new(i as f64, j as f64, k as f64) + jit * 0.9 + Vector3::repeat(0.05);
                let d = (q - p).norm();
                if d < d1 {
                    (d2, d1, id) = (d1, d, h);
                } else if d < d2 {
                    d2 = d;
                }
            }
        }
    }
    (d1, d2, id)
}

/// Evaluates a procedural texture at `q` (object frame, metres): linear RGB albedo. `Default`
/// and `Image` are handled by the caller (they need the object kind or the image).
pub(crate) fn procedural_albedo(t: &TextureSpec, q: &Vector3<f64>) -> [f64; 3] {
    let s = t.seed;
    let u = q / t.scale_m;
    // Pattern value in [0, 1] and a second, smoother field for colour variation.
    let v = match t.family {
        TextureFamily::Noise | TextureFamily::Default | TextureFamily::Image => fbm(&u, s ^ 11, 5),
        TextureFamily::Marble => {
            let w = fbm(&(u * 0.5), s ^ 12, 4);
            0.5 + 0.5 * (std::f64::consts::TAU * (u.x + 0.4 * u.y) + 7.0 * w).sin()
        }
        TextureFamily::Stripes => {
            let ang = (hash(s ^ 13) >> 11) as f64 / (1u64 << 53) as f64 * std::f64::consts::PI;
            let c = u.x * ang.cos() + u.y * ang.sin() + 0.3 * u.z;
            let w = fbm(&(u * 0.3), s ^ 14, 3);
            smoothstep(-0.3, 0.3, (std::f64::consts::TAU * c + 3.0 * w).sin())
        }
        TextureFamily::Checker => {
            let c = (u.x.floor() + u.y.floor() + u.z.floor()) as i64;
            0.1 + 0.8 * (c.rem_euclid(2) as f64) + 0.1 * fbm(&(u * 4.0), s ^ 15, 2)
        }
        TextureFamily::Cells => {
            let (d1, d2, id) = worley(&u, s ^ 16);
            let cell = (id >> 11) as f64 / (1u64 << 53) as f64;
            let border = smoothstep(0.0, 0.12, d2 - d1);
            (0.15 + 0.85 * cell) * border
        }
        TextureFamily::Spots => {
            let (d1, _, id) = worley(&u, s ^ 17);
            let on = id & 3 != 0;
            let sz = 0.18 + 0.2 * ((id >> 8) & 0xFF) as f64 / 255.0;
            if on { 1.0 - smoothstep(sz - 0.05, sz, d1) } else { 0.0 }
        }
    };
    let tone = fbm(&(u * 0.25), s ^ 18, 2);
    let g = t.mean + t.contrast * (v - 0.5) * 2.0 * 0.5;
    std::array::from_fn(|k| {
        let shift = 1.0 + 0.25 * (tone - 0.5) * if k == 1 { -1.0 } else { 1.0 };
        (g * t.tint[k] * shift).clamp(0.02, 0.95)
    })
}

// ---------------------------------------------------------------------------------------------
// Meshes.

/// A UV-sphere-like grid mesh of `rings × segs` from a surface function `f(theta, phi)`.
pub(crate) fn grid_mesh(
    rings: usize,
    segs: usize,
    f: impl Fn(f64, f64) -> Vector3<f64>,
) -> TriMesh {
    let mut m = TriMesh::default();
    for i in 0..=rings {
        let th = std::f64::consts::PI * i as f64 / rings as f64;
        for j in 0..segs {
            let ph = std::f64::consts::TAU * j as f64 / segs as f64;
            m.positions.push(f(th, ph));
        }
    }
    for i in 0..rings {
        for j in 0..segs {
            let (a, b) = ((i * segs + j) as u32, (i * segs + (j + 1) % segs) as u32);
            let (c, d) = (a + segs as u32, b + segs as u32);
            m.triangles.push([a, c, b]);
            m.triangles.push([b, c, d]);
        }
    }
    m
}

/// A heightfield `z = h(x, y)` over `nx × ny` cells of a `w × h` rectangle centred at the origin.
pub(crate) fn heightfield(
    nx: usize,
    ny: usize,
    w: f64,
    h: f64,
    height: impl Fn(f64, f64) -> f64,
) -> TriMesh {
    let mut m = TriMesh::default();
    for j in 0..=ny {
        for i in 0..=nx {
            let (x, y) = (-w / 2.0 + w * i as f64 / nx as f64, -h / 2.0 + h * j as f64 / ny as f64);
            m.positions.push(Vector3::new(x, y, height(x, y)));
        }
    }
    for j in 0..ny {
        for i in 0..nx {
            let a = (j * (nx + 1) + i) as u32;
            let (b, c, d) = (a + 1, a + nx as u32 + 1, a + nx as u32 + 2);
            m.triangles.push([a, c, b]);
            m.triangles.push([b, c, d]);
        }
    }
    m
}

/// A random star-shaped body (see the module documentation).
pub(crate) fn blob_mesh(seed: u64) -> TriMesh {
    let stretch = Vector3::new(
        1.0 + 0.5 * lattice(1, 0, 0, seed ^ 0xB10B),
        0.6 + 0.5 * lattice(2, 0, 0, seed ^ 0xB10B),
        0.6 + 0.4 * lattice(3, 0, 0, seed ^ 0xB10B),
    );
    grid_mesh(40, 64, |th, ph| {
        let d = Vector3::new(th.sin() * ph.cos(), -th.cos(), th.sin() * ph.sin());
        let n = fbm(&(d * 1.6 + Vector3::repeat(5.0)), seed ^ 0xB10C, 4);
        let bumps = fbm(&(d * 6.0 + Vector3::repeat(9.0)), seed ^ 0xB10D, 2);
        let r = 0.11 * (1.0 + 0.9 * (n - 0.5) + 0.12 * (bumps - 0.5));
        d.component_mul(&stretch) * r
    })
}

/// A relief patch facing −z (see the module documentation).
pub(crate) fn terrain_mesh(seed: u64) -> TriMesh {
    heightfield(80, 60, 0.40, 0.30, |x, y| {
        let n = fbm(&Vector3::new(x * 8.0, y * 8.0, 0.3), seed ^ 0x7E44, 5);
        -0.06 * (n - 0.3).max(0.0)
    })
}

/// A plane facing −z (see the module documentation).
pub(crate) fn screen_mesh() -> TriMesh {
    let (hw, hh) = (0.6, 0.45);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn procedural_textures_vary_and_stay_in_range() {
        // Property: every procedural family gives albedos within [0.02, 0.95] and a standard
        // deviation of the green albedo over 2000 random points above 0.03 (a visible texture);
        // the same spec gives the same values, another seed other values.
        let mut rng = uw_core::rng::Rng::new(1);
        let pts: Vec<Vector3<f64>> = (0..2000)
            .map(|_| Vector3::new(rng.range(-0.1, 0.1), rng.range(-0.1, 0.1), rng.range(-0.1, 0.1)))
            .collect();
        for fam in TextureFamily::PROCEDURAL {
            let t = TextureSpec {
                family: fam,
                scale_m: 0.015,
                mean: 0.5,
                contrast: 0.7,
                tint: [1.0, 0.9, 0.8],
                seed: 4,
                image: None,
            };
            let g: Vec<f64> = pts.iter().map(|p| procedural_albedo(&t, p)[1]).collect();
            assert!(g.iter().all(|v| (0.02..=0.95).contains(v)), "{fam:?}");
            let m = g.iter().sum::<f64>() / g.len() as f64;
            let sd = (g.iter().map(|v| (v - m).powi(2)).sum::<f64>() / g.len() as f64).sqrt();
            assert!(sd > 0.03, "{fam:?}: sd {sd}");
            assert_eq!(procedural_albedo(&t, &pts[0]), procedural_albedo(&t, &pts[0]));
            let other = TextureSpec { seed: 5, ..t.clone() };
            assert!(
                pts.iter()
                    .take(50)
                    .any(|p| procedural_albedo(&other, p) != procedural_albedo(&t, p)),
                "{fam:?}"
            );
        }
    }

    #[test]
    fn blobs_differ_per_seed_and_stay_within_their_size() {
        // Property: a blob's vertices lie within 0.05-0.3 m of its centre; two seeds give
        // different shapes.
        let (a, b) = (blob_mesh(1), blob_mesh(2));
        assert!(a.positions.iter().all(|p| p.norm() > 0.03 && p.norm() < 0.3));
        assert_ne!(a.positions, b.positions);
        a.validate().unwrap();
        terrain_mesh(3).validate().unwrap();
        let p =
            ObjectPose { centre_m: [0.0, 0.0, 0.5], rotation_deg: [90.0, 0.0, 0.0], scale: 1.0 };
        // Yaw 90° maps the object's x axis onto −z of the left frame.
        let v = p.isometry().rotation * Vector3::x();
        assert!((v - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12, "{v:?}");
    }
}
