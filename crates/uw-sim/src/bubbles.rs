//! Bubbles: air-stone plumes, the optics of an air sphere in water, defocus, motion within the
//! exposure, and the shadows bubbles cast in the light of the projector and the lamp.
//!
//! # Plumes
//!
//! A bubble preset ([`BubblePreset`]) is a set of air stones on the tank floor, below the field
//! of view, in a band of distances: *near* (0.10-0.20 m from the camera, out of focus) or *far*
//! (2-8 cm in front of the target's nearest point, nearly in focus). Each stone emits bubbles at a
//! constant rate; they rise at their terminal speed, so a stone's plume holds a constant number
//! of bubbles per metre of height, spread laterally by a Gaussian whose width grows linearly with
//! the height above the stone (`σ(h) = σ₀ + α h`): the plume is densest near its source.
//! Bubble diameters are log-normal (median 2-2.5 mm, clamped to 0.5-6 mm); the rise speed of a
//! bubble of diameter `d` is `v(d) = 0.24 m/s · (1 − exp(−(d / 1.3 mm)^1.5))` (about 0.05 m/s at
//! 0.5 mm, 0.20 m/s at 2 mm, 0.24 m/s above 4 mm: air in still water), and bubbles above 1.5 mm
//! wobble sideways (±0.04 m/s). `much` presets are bubble curtains (several stones across the
//! view, many bubbles), `little` ones a single stone. [`Bubble::centre_m`] is the position at
//! mid-exposure; during the exposure (`exposure_ms`) a bubble moves by its velocity times the
//! time offset, which gives motion blur (one time sample per sub-pixel sample).
//!
//! # Optics of one bubble (exact, per ray)
//!
//! A camera ray meeting a bubble of radius `r` at incidence `θᵢ` is split by the Fresnel
//! equations (unpolarised, water `n_w` to air): the reflected part `R(θᵢ)` (total reflection for
//! `sin θᵢ > 1/n_w`, the outer 34 % of the disc's radius) and the part transmitted through the air
//! sphere, refracted twice (`(1 − R)²`), which leaves the bubble deviated away from the axis by
//! `2(θₜ − θᵢ)` (an air sphere in water is a diverging lens). Both continue into the scene
//! (one bounce: they see the objects, lit as usual, and the water; not other bubbles); a
//! direction that misses everything sees the water's veil plus daylight from the surface
//! above (`k_a · max(0, −y)^1.5`). So a bubble shows a minified, distorted view of its
//! surroundings inside a ring that mirrors them, and one hardly sees the target through it.
//!
//! # Defocus
//!
//! The camera is a thin lens of aperture radius 4 mm focused at the target depth: a point at ray
//! distance `t` is blurred into a disc of radius `a(t) = A |t_f − t| / t_f` in object space. A
//! bubble with `a ≤ r` is rendered exactly with the ray re-aimed through a random point of the
//! aperture (one per sample); a bubble with `a > r` (near the camera) is a disc of radius `a`
//! around the ray whose opacity is the fraction of the aperture cone it blocks
//! (`area(disc r ∩ disc a) / (π a²)`) and whose colour is the bubble's mean exact radiance
//! (stratified over its disc, once per view).
//!
//! # Shadows
//!
//! The projector (aperture radius 3 mm) and the lamp (a 2 cm radius disc) are extended lights: a
//! bubble between a surface point and the light blocks the fraction of the light's cone it covers
//! (the same disc overlap), so bubbles near the target cast sharp shadows and bubbles near the
//! lamp or the projector none to speak of. Light of the projector that passes through a bubble
//! is not lost: it is bent (diverged), and lands inside and around the bubble's shadow,
//! dimmed and carrying the pattern of the pixels that went through the bubble (the bent pattern).
//! For each surface point near the shadow, the impact parameter `b` of the projector ray that
//! the bubble bends onto it is solved for (the geometry is planar: projector, bubble centre and
//! point), and the irradiance is the flux through the bubble's annulus at `b` spread over the
//! annulus it lands on, `E_b T(b) b db / (ρ dρ)`, projected onto the surface. Only projector
//! light is bent; lamp light is blocked.

use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};
use uw_core::camera::{CameraModel, Ray};
use uw_core::error::{Error, Result};
use uw_core::refraction::Housing;
use uw_core::rng::Rng;

/// Bubble presets of the paper: amount x place.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BubblePreset {
    /// No bubbles.
    None,
    /// A few bubbles near the camera (defocused).
    LittleNear,
    /// A few bubbles near the target (sharp).
    LittleFar,
    /// Many bubbles near the camera.
    MuchNear,
    /// Many bubbles near the target.
    MuchFar,
}

impl BubblePreset {
    /// The name [`BubblePreset::parse`] accepts.
    pub fn name(self) -> &'static str {
        match self {
            BubblePreset::None => "none",
            BubblePreset::LittleNear => "little-near",
            BubblePreset::LittleFar => "little-far",
            BubblePreset::MuchNear => "much-near",
            BubblePreset::MuchFar => "much-far",
        }
    }

    /// Parses `none|little-near|little-far|much-near|much-far`.
    pub fn parse(s: &str) -> Result<Self> {
        Ok(match s {
            "none" => BubblePreset::None,
            "little-near" => BubblePreset::LittleNear,
            "little-far" => BubblePreset::LittleFar,
            "much-near" => BubblePreset::MuchNear,
            "much-far" => BubblePreset::MuchFar,
            _ => {
                return Err(Error::invalid(
                    "bubbles",
                    format!(
                        "unknown bubble preset {s:?}; use none, little-near, little-far, much-near or much-far"
                    ),
                ));
            }
        })
    }
}

/// One bubble: a sphere of air in the left camera frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Bubble {
    /// Centre at mid-exposure, metres, left camera frame.
    pub centre_m: [f64; 3],
    /// Radius, metres.
    pub radius_m: f64,
    /// Velocity (rise and wobble), m/s, left camera frame (`y` down: rising is negative `y`).
    #[serde(default)]
    pub velocity_m_s: [f64; 3],
    /// Placed in the near band (out of focus) or the far band (in front of the target).
    pub near: bool,
}

impl Bubble {
    /// Centre at time `tau_s` from mid-exposure.
    #[inline]
    pub fn centre_at(&self, tau_s: f64) -> Vector3<f64> {
        Vector3::new(
            self.centre_m[0] + self.velocity_m_s[0] * tau_s,
            self.centre_m[1] + self.velocity_m_s[1] * tau_s,
            self.centre_m[2] + self.velocity_m_s[2] * tau_s,
        )
    }

    /// Distance moved during an exposure of `exposure_s`, metres.
    pub fn travel_m(&self, exposure_s: f64) -> f64 {
        Vector3::from(self.velocity_m_s).norm() * exposure_s
    }
}

/// The air stones of a preset (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlumeParams {
    /// Air stones across the view.
    pub stones: usize,
    /// Bubbles per metre of rise, per stone.
    pub bubbles_per_m: f64,
    /// Median bubble diameter, metres.
    pub median_diameter_m: f64,
    /// Standard deviation of `ln d`.
    pub sigma_ln_d: f64,
    /// Lateral spread at the stone, metres (`σ₀`).
    pub spread_at_source_m: f64,
    /// Growth of the lateral spread per metre of height (`α`).
    pub spread_per_m: f64,
    /// Near the camera (out of focus) or near the target.
    pub near: bool,
}

impl BubblePreset {
    /// The plume of a preset; `None` for [`BubblePreset::None`].
    pub fn plume(self) -> Option<PlumeParams> {
        let (stones, bubbles_per_m, median_mm, near) = match self {
            BubblePreset::None => return None,
            BubblePreset::LittleNear => (1, 250.0, 2.0, true),
            BubblePreset::MuchNear => (4, 1500.0, 2.5, true),
            BubblePreset::LittleFar => (1, 1200.0, 2.0, false),
            BubblePreset::MuchFar => (5, 9000.0, 2.5, false),
        };
        Some(PlumeParams {
            stones,
            bubbles_per_m,
            median_diameter_m: median_mm * 1e-3,
            sigma_ln_d: 0.55,
            spread_at_source_m: if near { 0.006 } else { 0.012 },
            spread_per_m: 0.12,
            near,
        })
    }
}

/// Terminal rise speed of an air bubble of diameter `d_m` in still water, m/s (see the module
/// documentation).
pub fn rise_speed_m_s(d_m: f64) -> f64 {
    0.24 * (1.0 - (-(d_m / 1.3e-3).powf(1.5)).exp())
}

/// Where the bubbles may go: the view's extent and the target's front.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PlumeSite {
    /// Horizontal half-tangents of the view (x / z at the left and right image edges).
    pub tan_x: (f64, f64),
    /// Vertical half-tangents (y / z at the top and bottom edges).
    pub tan_y: (f64, f64),
    /// Smallest z of the target, metres.
    pub target_front_z: f64,
    /// Horizontal extent (x) of the target, metres.
    pub target_x: (f64, f64),
}

impl PlumeSite {
    /// The view of `left` (the image edges through the exact back-projection).
    pub(crate) fn new(left: &Housing, target_front_z: f64, target_x: (f64, f64)) -> Self {
        let (w, h) = left.image_size();
        let tan =
            |px: Vector2<f64>| left.backproject(px).map(|r| (r.dir.x / r.dir.z, r.dir.y / r.dir.z));
        let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
        let l = tan(Vector2::new(-0.5, cy)).map_or(-0.5, |t| t.0);
        let r = tan(Vector2::new(w as f64 - 0.5, cy)).map_or(0.5, |t| t.0);
        let t = tan(Vector2::new(cx, -0.5)).map_or(-0.4, |t| t.1);
        let b = tan(Vector2::new(cx, h as f64 - 0.5)).map_or(0.4, |t| t.1);
        PlumeSite { tan_x: (l, r), tan_y: (t, b), target_front_z, target_x }
    }
}

/// Places the bubbles of `preset` (scaled by `amount`), deterministically for `seed`.
pub(crate) fn place_plumes(
    preset: BubblePreset,
    amount: f64,
    seed: u64,
    site: &PlumeSite,
) -> Vec<Bubble> {
    let Some(p) = preset.plume() else { return Vec::new() };
    let mut rng = Rng::fork(seed, 0xB0B_B1E5);
    let mut out = Vec::new();
    // The band of distances the stones sit at.
    let (z_lo, z_hi) = if p.near {
        (0.10, 0.20)
    } else {
        let f = site.target_front_z;
        ((f - 0.08).max(0.12), (f - 0.02).max(0.14))
    };
    for s in 0..p.stones {
        let zs = rng.range(z_lo, z_hi);
        // Stones: a single one over the target (far) or anywhere in view (near); several spread
        // evenly across the view's width at that distance (a curtain).
        let (vx0, vx1) = (site.tan_x.0 * zs, site.tan_x.1 * zs);
        let xs = if p.stones == 1 {
            if p.near {
                rng.range(vx0 + 0.2 * (vx1 - vx0), vx1 - 0.2 * (vx1 - vx0))
            } else {
                let (a, b) = site.target_x;
                rng.range(a.max(vx0), b.min(vx1).max(a.max(vx0) + 1e-3))
            }
        } else {
            vx0 + (vx1 - vx0) * (s as f64 + 0.5 + rng.range(-0.3, 0.3)) / p.stones as f64
        };
        // From 3 cm below the bottom of the view up to 1 cm above its top (at the stone's
        // distance, with the plume's own depth spread as margin).
        let y_src = site.tan_y.1 * (zs + 0.05) + 0.03;
        let y_top = site.tan_y.0 * (zs + 0.05) - 0.01;
        let height = (y_src - y_top).max(0.01);
        let n = (p.bubbles_per_m * amount * height).round() as usize;
        for _ in 0..n {
            let h = rng.range(0.0, height);
            let sigma = p.spread_at_source_m + p.spread_per_m * h;
            let d = (p.median_diameter_m * (p.sigma_ln_d * rng.normal()).exp()).clamp(0.5e-3, 6e-3);
            let r = d / 2.0;
            let x = xs + sigma * rng.normal();
            let mut z = zs + 0.5 * sigma * rng.normal();
            if !p.near {
                // In front of the target: a bubble cannot be inside it.
                let zmax = site.target_front_z - r - 0.003;
                if z > zmax {
                    z = zmax - (z - zmax);
                }
            }
            z = z.max(0.04 + r);
            let wobble = if d > 1.5e-3 { 0.04 } else { 0.0 };
            let v =
                [wobble * rng.range(-1.0, 1.0), -rise_speed_m_s(d), wobble * rng.range(-1.0, 1.0)];
            out.push(Bubble {
                centre_m: [x, y_src - h, z],
                radius_m: r,
                velocity_m_s: v,
                near: p.near,
            });
        }
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Optics.

/// Unpolarised Fresnel reflectance from medium `n1` into `n2` at incidence cosine `cos_i`
/// (1 beyond the critical angle).
pub fn fresnel(cos_i: f64, n1: f64, n2: f64) -> f64 {
    let cos_i = cos_i.clamp(0.0, 1.0);
    let sin_t2 = (n1 / n2).powi(2) * (1.0 - cos_i * cos_i);
    if sin_t2 >= 1.0 {
        return 1.0;
    }
    let cos_t = (1.0 - sin_t2).sqrt();
    let rs = (n1 * cos_i - n2 * cos_t) / (n1 * cos_i + n2 * cos_t);
    let rp = (n1 * cos_t - n2 * cos_i) / (n1 * cos_t + n2 * cos_i);
    0.5 * (rs * rs + rp * rp)
}

/// Refracts unit `d` at a surface with unit normal `n` facing against `d`, `eta = n1 / n2`;
/// `None` on total internal reflection.
#[inline]
fn refract(d: &Vector3<f64>, n: &Vector3<f64>, eta: f64) -> Option<Vector3<f64>> {
    let cos_i = -n.dot(d);
    let k = 1.0 - eta * eta * (1.0 - cos_i * cos_i);
    if k < 0.0 {
        return None;
    }
    Some((d * eta + n * (eta * cos_i - k.sqrt())).normalize())
}

/// The two rays a camera ray becomes at a bubble.
#[derive(Debug, Clone, Copy)]
pub(crate) struct BubblePaths {
    /// Fresnel reflectance at the entry point.
    pub reflectance: f64,
    /// The reflected ray (from the entry point).
    pub reflected: Ray,
    /// The ray leaving the bubble after two refractions, if any light enters; weight `(1 − R)²`.
    pub transmitted: Option<Ray>,
}

/// Splits `ray` at its entry point `t` into the sphere `(c, r)` of air in water of index `n_w`.
pub(crate) fn bubble_paths(ray: &Ray, t: f64, c: &Vector3<f64>, r: f64, n_w: f64) -> BubblePaths {
    let p = ray.at(t);
    let n = (p - c) / r;
    let cos_i = (-n.dot(&ray.dir)).max(0.0);
    let reflectance = fresnel(cos_i, n_w, 1.0);
    let reflected =
        Ray { origin: p + n * (1e-9 + 1e-6 * r), dir: (ray.dir + n * (2.0 * cos_i)).normalize() };
    let transmitted = if reflectance < 1.0 {
        refract(&ray.dir, &n, n_w).and_then(|dt| {
            let cos_t = -n.dot(&dt);
            let p2 = p + dt * (2.0 * r * cos_t);
            let n2 = (p2 - c) / r;
            refract(&dt, &(-n2), 1.0 / n_w)
                .map(|d_out| Ray { origin: p2 + n2 * (1e-9 + 1e-6 * r), dir: d_out })
        })
    } else {
        None
    };
    BubblePaths { reflectance, reflected, transmitted }
}

/// Area of the intersection of two discs of radii `r1`, `r2` whose centres are `d` apart.
pub fn disc_overlap(r1: f64, r2: f64, d: f64) -> f64 {
    use std::f64::consts::PI;
    if r1 <= 0.0 || r2 <= 0.0 || d >= r1 + r2 {
        return 0.0;
    }
    if d <= (r1 - r2).abs() {
        return PI * r1.min(r2).powi(2);
    }
    let a1 = ((d * d + r1 * r1 - r2 * r2) / (2.0 * d * r1)).clamp(-1.0, 1.0).acos();
    let a2 = ((d * d + r2 * r2 - r1 * r1) / (2.0 * d * r2)).clamp(-1.0, 1.0).acos();
    let k = ((-d + r1 + r2) * (d + r1 - r2) * (d - r1 + r2) * (d + r1 + r2)).max(0.0).sqrt();
    r1 * r1 * a1 + r2 * r2 * a2 - 0.5 * k
}

/// Fraction of an extended light hidden from point `p` by a bubble: the light is a disc of
/// radius `light_r` at distance `light_d` along unit `to_light`; the bubble blocks the part of the
/// cone from `p` to the light that its disc covers.
#[inline]
pub(crate) fn light_occlusion(
    p: &Vector3<f64>,
    to_light: &Vector3<f64>,
    light_d: f64,
    light_r: f64,
    c: &Vector3<f64>,
    r: f64,
) -> f64 {
    let t = (c - p).dot(to_light);
    if t <= r || t >= light_d {
        return 0.0;
    }
    let rho = (p + to_light * t - c).norm();
    let cone = light_r * t / light_d;
    if rho >= r + cone {
        return 0.0;
    }
    if cone < 1e-9 {
        return if rho < r { 1.0 } else { 0.0 };
    }
    (disc_overlap(r, cone, rho) / (std::f64::consts::PI * cone * cone)).min(1.0)
}

/// In-plane trace of a ray parallel to the axis at impact parameter `beta = b / r`
/// (`0 ≤ beta < 1/n_w`) through an air sphere of unit radius centred at the origin: the lateral
/// position of the exit ray at axial position `s` (in radii), and its deviation from the axis.
#[inline]
fn bent_lateral(beta: f64, s: f64, n_w: f64) -> (f64, f64) {
    let ti = beta.asin();
    let tt = (n_w * beta).min(1.0).asin();
    let phi1 = tt - ti;
    let (e1x, e1y) = (-ti.cos(), beta);
    let chord = 2.0 * tt.cos();
    let (e2x, e2y) = (e1x + chord * phi1.cos(), e1y + chord * phi1.sin());
    let dev = 2.0 * (tt - ti);
    (e2y + (s - e2x) * dev.tan(), dev)
}

/// Projector light bent by a bubble onto a point: the point lies at axial distance `s` (metres,
/// behind the bubble centre along the projector→bubble axis) and lateral distance `rho` from that
/// axis; `r` the bubble radius. Returns `(b, gain, deviation)`: the impact parameter (metres) of
/// the ray that lands there, the irradiance there relative to the irradiance the bundle had at
/// the bubble (measured perpendicular to the ray, Fresnel losses included), and the deviation
/// angle (radians) of that ray; `None` when no ray of the bubble reaches the point.
pub(crate) fn bent_light(s: f64, rho: f64, r: f64, n_w: f64) -> Option<(f64, f64, f64)> {
    if s <= r {
        return None;
    }
    let (s1, rho1) = (s / r, rho / r);
    let hi_beta = (1.0 / n_w) * (1.0 - 1e-6);
    if bent_lateral(hi_beta, s1, n_w).0 < rho1 {
        return None;
    }
    let (mut lo, mut hi) = (0.0, hi_beta);
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if bent_lateral(mid, s1, n_w).0 < rho1 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let beta = 0.5 * (lo + hi);
    let (_, dev) = bent_lateral(beta, s1, n_w);
    // Flux through the annulus (b, b + db) lands on (ρ, ρ + dρ): gain b db / (ρ dρ) over the plane
    // across the axis; per area across the ray it is larger by 1 / cos(dev).
    let h = 1e-5;
    let (a, b) = ((beta - h).max(0.0), (beta + h).min(hi_beta));
    let dydb = (bent_lateral(b, s1, n_w).0 - bent_lateral(a, s1, n_w).0) / (b - a);
    let ratio = if rho1 > 1e-6 { beta / rho1 } else { 1.0 / dydb };
    let cos_i = (1.0 - beta * beta).sqrt();
    let t = (1.0 - fresnel(cos_i, n_w, 1.0)).powi(2);
    Some((beta * r, t * ratio / dydb / dev.cos(), dev))
}

// ---------------------------------------------------------------------------------------------
// Candidate lists.

/// Screen-space bins of bubbles for one image-like domain (a camera, the projector, the lamp).
#[derive(Debug, Clone)]
pub(crate) struct Tiles {
    tile: f64,
    tw: usize,
    th: usize,
    origin: Vector2<f64>,
    lists: Vec<Vec<u32>>,
}

impl Tiles {
    /// Bins of `tile` units over `[origin, origin + size)`; `footprint(i)` gives bubble `i`'s
    /// bounding box in the domain's coordinates (or `None`: not listed).
    pub(crate) fn new(
        n: usize,
        origin: Vector2<f64>,
        size: Vector2<f64>,
        tile: f64,
        footprint: impl Fn(usize) -> Option<(Vector2<f64>, Vector2<f64>)> + Sync,
    ) -> Self {
        let tw = ((size.x / tile).ceil() as usize).clamp(1, 4096);
        let th = ((size.y / tile).ceil() as usize).clamp(1, 4096);
        let mut lists = vec![Vec::new(); tw * th];
        let boxes = uw_core::par::par_map(&(0..n).collect::<Vec<_>>(), |&i| footprint(i));
        for (i, b) in boxes.into_iter().enumerate() {
            let Some((lo, hi)) = b else { continue };
            if !(lo.x.is_finite() && lo.y.is_finite() && hi.x.is_finite() && hi.y.is_finite()) {
                continue;
            }
            let (lo, hi) = ((lo - origin) / tile, (hi - origin) / tile);
            if hi.x < 0.0 || hi.y < 0.0 || lo.x >= tw as f64 || lo.y >= th as f64 {
                continue;
            }
            let (x0, y0) = (lo.x.max(0.0) as usize, lo.y.max(0.0) as usize);
            let (x1, y1) = ((hi.x as usize).min(tw - 1), (hi.y as usize).min(th - 1));
            for ty in y0..=y1 {
                for tx in x0..=x1 {
                    lists[ty * tw + tx].push(i as u32);
                }
            }
        }
        Tiles { tile, tw, th, origin, lists }
    }

    /// The bubbles listed at a point of the domain.
    #[inline]
    pub(crate) fn at(&self, p: Vector2<f64>) -> &[u32] {
        let q = (p - self.origin) / self.tile;
        if !(q.x >= 0.0 && q.y >= 0.0) {
            return &[];
        }
        let (x, y) = (q.x as usize, q.y as usize);
        if x >= self.tw || y >= self.th {
            return &[];
        }
        &self.lists[y * self.tw + x]
    }

    /// Whether any bubble is listed at all.
    pub(crate) fn is_empty(&self) -> bool {
        self.lists.iter().all(Vec::is_empty)
    }
}

/// The footprint of bubble `b` in a camera-like projection: the bounding box of its projected
/// silhouette grown by `extra_m` (metres at the bubble), over the exposure, plus a margin of
/// `pad` in the projection's own units (a pixel and a half for the image domains; none for the
/// lamp's tangent plane, where a fixed pad of 1.5 would list every bubble in 90 000 bins).
pub(crate) fn projected_box(
    b: &Bubble,
    exposure_s: f64,
    extra_m: f64,
    pad: f64,
    project: impl Fn(&Vector3<f64>) -> Option<Vector2<f64>>,
) -> Option<(Vector2<f64>, Vector2<f64>)> {
    let rr = b.radius_m + extra_m;
    let mut lo = Vector2::repeat(f64::INFINITY);
    let mut hi = Vector2::repeat(f64::NEG_INFINITY);
    for tau in [-0.5 * exposure_s, 0.5 * exposure_s] {
        let c = b.centre_at(tau);
        let pc = project(&c)?;
        let mut rad: f64 = 0.0;
        for d in
            [Vector3::x(), Vector3::y(), -Vector3::x(), -Vector3::y(), Vector3::z(), -Vector3::z()]
        {
            rad = rad.max((project(&(c + d * rr))? - pc).norm());
        }
        let rad = rad * 1.25 + pad;
        lo = lo.inf(&(pc - Vector2::repeat(rad)));
        hi = hi.sup(&(pc + Vector2::repeat(rad)));
    }
    Some((lo, hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fresnel_has_the_textbook_values() {
        // Property: water (1.333) to air at normal incidence reflects ((n-1)/(n+1))² = 2.04 %
        // (1e-9), totally beyond the critical angle asin(1/1.333) = 48.6° and is monotone below it.
        let r0 = fresnel(1.0, 1.333, 1.0);
        assert!((r0 - (0.333f64 / 2.333).powi(2)).abs() < 1e-9, "{r0}");
        let crit = (1.0f64 / 1.333).asin();
        assert_eq!(fresnel((crit + 1e-3).cos(), 1.333, 1.0), 1.0);
        let mut last = 0.0;
        for k in 0..100 {
            let th = crit * k as f64 / 100.0;
            let r = fresnel(th.cos(), 1.333, 1.0);
            assert!(r >= last - 1e-12 && r < 1.0);
            last = r;
        }
    }

    #[test]
    fn bubble_paths_obey_snell_and_diverge() {
        // Property: for rays parallel to z at impact parameter b < r/n through an air sphere, the
        // transmitted ray leaves deviated away from the axis by exactly 2(θt − θi) (1e-9 rad)
        // and from a point on the sphere (within the outward nudge of 1e-9 + 1e-6 r that keeps the
        // next intersection off the surface, plus 1e-12 m); the reflected ray's angle of reflection equals
        // the angle of incidence.
        let (c, r, n) = (Vector3::new(0.0, 0.0, 1.0), 0.002, 1.333);
        for beta in [0.05, 0.3, 0.6, 0.74] {
            let ray = Ray { origin: Vector3::new(beta * r, 0.0, 0.0), dir: Vector3::z() };
            let t = uw_core::geometry::bvh::sphere_hit(&ray, &c, r, 0.0).unwrap();
            let p = bubble_paths(&ray, t, &c, r, n);
            let out = p.transmitted.unwrap();
            assert!(((out.origin - c).norm() - r - (1e-9 + 1e-6 * r)).abs() < 1e-12);
            let dev = out.dir.z.acos();
            let want = 2.0 * ((n * beta).asin() - beta.asin());
            assert!((dev - want).abs() < 1e-9, "beta {beta}: {dev} vs {want}");
            assert!(out.dir.x > 0.0, "diverges away from the axis");
            let normal = (ray.at(t) - c) / r;
            assert!(((-ray.dir).dot(&normal) - p.reflected.dir.dot(&normal)).abs() < 1e-9);
        }
        // Beyond 1/n of the radius all light is reflected.
        let ray = Ray { origin: Vector3::new(0.8 * r, 0.0, 0.0), dir: Vector3::z() };
        let t = uw_core::geometry::bvh::sphere_hit(&ray, &c, r, 0.0).unwrap();
        let p = bubble_paths(&ray, t, &c, r, n);
        assert_eq!(p.reflectance, 1.0);
        assert!(p.transmitted.is_none());
    }

    #[test]
    fn disc_overlap_matches_monte_carlo() {
        // Property: the lens-area formula agrees with a 200 000-point Monte Carlo estimate within
        // 1 % of the smaller disc's area, and has the containment and disjoint limits exactly.
        let mut rng = Rng::new(5);
        for &(r1, r2, d) in &[(1.0, 1.0, 1.0), (1.0, 0.5, 0.9), (0.3, 1.2, 1.0), (2.0, 1.0, 2.5)] {
            let a = disc_overlap(r1, r2, d);
            let mut hits = 0;
            let n = 200_000;
            for _ in 0..n {
                let (x, y) = (rng.range(-r1, r1), rng.range(-r1, r1));
                if x * x + y * y <= r1 * r1 && (x - d) * (x - d) + y * y <= r2 * r2 {
                    hits += 1;
                }
            }
            let mc = hits as f64 / n as f64 * 4.0 * r1 * r1;
            let scale = std::f64::consts::PI * r1.min(r2).powi(2);
            assert!((a - mc).abs() < 0.01 * scale, "({r1}, {r2}, {d}): {a} vs {mc}");
        }
        assert_eq!(disc_overlap(1.0, 0.5, 0.2), std::f64::consts::PI * 0.25);
        assert_eq!(disc_overlap(1.0, 0.5, 1.6), 0.0);
    }

    #[test]
    fn bent_light_conserves_the_flux_through_the_bubble() {
        // Property: integrating the bent irradiance over the plane s = 20 r behind the bubble
        // (annuli, ray-perpendicular irradiance times cos(dev) gives the flux across the plane)
        // returns the flux that enters the bubble's transmitting disc times the mean two-surface
        // transmission, within 2 %.
        let (r, n, s) = (1e-3, 1.333, 0.02);
        let mut flux = 0.0;
        let steps = 20_000;
        let rho_max = 0.5;
        for k in 0..steps {
            let rho = (k as f64 + 0.5) / steps as f64 * rho_max;
            let drho = rho_max / steps as f64;
            if let Some((_, gain, dev)) = bent_light(s, rho, r, n) {
                flux += gain * dev.cos() * 2.0 * std::f64::consts::PI * rho * drho;
            }
        }
        let mut want = 0.0;
        let nb = 20_000;
        let bmax = r / n;
        for k in 0..nb {
            let b = (k as f64 + 0.5) / nb as f64 * bmax;
            let cos_i = (1.0 - (b / r).powi(2)).sqrt();
            want += (1.0 - fresnel(cos_i, n, 1.0)).powi(2)
                * 2.0
                * std::f64::consts::PI
                * b
                * (bmax / nb as f64);
        }
        assert!((flux - want).abs() < 0.02 * want, "{flux} vs {want}");
    }

    #[test]
    fn plumes_are_denser_near_the_source_and_in_the_stated_sizes() {
        // Property: a much-far plume's bubbles have diameters within 0.5-6 mm, all lie in front of
        // the target, rise (negative y velocity) at 0.03-0.25 m/s, and the lower third of the
        // plume's height holds more bubbles per unit volume of their spread than the upper third.
        let site = PlumeSite {
            tan_x: (-0.45, 0.45),
            tan_y: (-0.35, 0.35),
            target_front_z: 0.55,
            target_x: (-0.1, 0.2),
        };
        let b = place_plumes(BubblePreset::MuchFar, 1.0, 3, &site);
        assert!(b.len() > 1000, "{}", b.len());
        for x in &b {
            let d = 2.0 * x.radius_m;
            assert!((0.5e-3..=6e-3).contains(&d), "{d}");
            assert!(x.centre_m[2] + x.radius_m < 0.55);
            assert!(x.velocity_m_s[1] < -0.03 && x.velocity_m_s[1] > -0.25);
        }
        // Density of a single stone's plume: bubbles per (x spread · z spread) in the lower and
        // upper thirds of its height (y grows downwards: the source is at the largest y).
        let one = place_plumes(BubblePreset::LittleFar, 1.0, 3, &site);
        let ys: Vec<f64> = one.iter().map(|x| x.centre_m[1]).collect();
        let (lo, hi) = (
            ys.iter().cloned().fold(f64::INFINITY, f64::min),
            ys.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
        );
        let third = (hi - lo) / 3.0;
        let density = |sel: &dyn Fn(f64) -> bool| {
            let xs: Vec<&Bubble> = one.iter().filter(|x| sel(x.centre_m[1])).collect();
            let n = xs.len() as f64;
            let sd = |k: usize| {
                let m = xs.iter().map(|x| x.centre_m[k]).sum::<f64>() / n;
                (xs.iter().map(|x| (x.centre_m[k] - m).powi(2)).sum::<f64>() / n).sqrt()
            };
            n / (sd(0) * sd(2))
        };
        let bottom = density(&|y| y > hi - third);
        let top = density(&|y| y < lo + third);
        assert!(bottom > 2.0 * top, "density near source {bottom} vs top {top}");
        assert!(place_plumes(BubblePreset::None, 1.0, 3, &site).is_empty());
        assert_eq!(
            place_plumes(BubblePreset::LittleFar, 1.0, 3, &site),
            place_plumes(BubblePreset::LittleFar, 1.0, 3, &site)
        );
    }
}
