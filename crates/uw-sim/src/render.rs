//! Per-pixel rendering of a textured plane through any [`CameraModel`], with water and sensor
//! effects.
//!
//! # Image formation
//!
//! Each pixel is the box-filtered average of `S × S` jittered sub-pixel samples (stratified:
//! one random point per cell of an `S × S` grid). A sample's ray comes from
//! [`CameraModel::backproject`] (through a [`RayGrid`], see below), meets the board plane at
//! distance `t` (in water: from the outer port surface) at point `P` of reflectance `ρ`. With a
//! spotlight at `L` (axis `a`, Gaussian angular profile of width `σ_L`), water attenuation `c`
//! (Beer-Lambert, 1/m) and the backscatter model of Akkaynak & Treibitz (CVPR 2018), the linear
//! sensor value is
//!
//! ```text
//! E(P)  = I₀ · exp(−½ (∠(P − L, a) / σ_L)²) · max(0, n·l) / |P − L|² · exp(−c |P − L|)
//! J     = ρ E(P)
//! I     = V(px) · [ J · exp(−c t) + B∞ · s(px) · (1 − exp(−β_B t)) ]
//! ```
//!
//! where `l = (P − L)/|P − L|`, `n` the board normal (pointing away from the camera),
//! `s(px)` the spotlight profile along the pixel's ray (the veil is brightest where the light
//! cone is), `V(px) = 1 − v r²` the vignetting with `r` the distance from the image centre over
//! the half-diagonal, and `I₀` chosen so that a white board facing the camera on the axis at the
//! reference distance reaches `exposure`. Rays that miss the board see `background` (a constant)
//! plus the veil with `t = ∞`. Without lighting (clean renders), `I = exposure · ρ`.
//! Only `ρ` (and hit or miss) is evaluated per sub-pixel sample; `E`, the attenuation and the
//! veil, which vary smoothly, are evaluated on the pixel's centre ray.
//!
//! The sensor image is then blurred with a Gaussian (`blur_sigma_px`), gets shot and read noise
//! (`σ² = I / full_well + read²`, in units of full scale), is clipped to `[0, 1]`, gamma-encoded
//! (`I^(1/γ)`) and quantised to 8 bits.
//!
//! # Ray grid
//!
//! Exact back-projection through a housing costs an undistortion (Newton) and two refractions.
//! Rays depend on the camera only, so [`RayGrid`] back-projects once per camera at every pixel
//! *corner* (`(W+1) × (H+1)` points) and sub-pixel samples interpolate origin and direction
//! bilinearly inside their pixel. The ray map is smooth at the pixel scale: the interpolation
//! error is below `1e-3` px for the built-in rigs at 320×256 and scales with the square of the pixel
//! size (checked by a test). Where a grid ray does not
//! exist (e.g. total internal reflection) samples fall back to the exact back-projection.
//!
//! Rows are rendered in parallel on the shared pool ([`uw_core::par`]); the result does not depend on the
//! number of threads (each row has its own random stream).

use image::{GrayImage, ImageBuffer, Luma};
use nalgebra::{Isometry3, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use uw_core::calib::board::Checkerboard;
use uw_core::camera::{CameraModel, Ray};
use uw_core::error::{Error, Result, ensure_finite};
use uw_core::par::par_rows;
use uw_core::rng::Rng;

/// Water and sensor effects of a render (see the module documentation for the model).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RenderEffects {
    /// Physical lighting (spotlight, inverse square, cosine); `false` gives `exposure · ρ`.
    pub lighting: bool,
    /// Beer-Lambert attenuation coefficient `c` of the water, 1/m (0 in air).
    pub attenuation_per_m: f64,
    /// Backscatter veil at infinite distance `B∞`, fraction of full scale (0 in air).
    pub backscatter: f64,
    /// Backscatter coefficient `β_B`, 1/m.
    pub backscatter_per_m: f64,
    /// Angular width `σ_L` of the spotlight's Gaussian profile, degrees; 0 for a uniform light.
    pub light_sigma_deg: f64,
    /// Relative brightness loss `v` at the image corners (0 = none).
    pub vignetting: f64,
    /// Standard deviation of the Gaussian optical blur, pixels (0 = none).
    pub blur_sigma_px: f64,
    /// Read noise, standard deviation in units of full scale.
    pub read_noise: f64,
    /// Full-well capacity in electrons for shot noise; 0 disables shot noise.
    pub full_well_e: f64,
    /// Display gamma `γ` of the 8-bit encoding (`1` = linear).
    pub gamma: f64,
    /// Linear sensor value of a white board facing the camera at the reference distance.
    pub exposure: f64,
    /// Linear value seen where a ray misses the board (before the veil).
    pub background: f64,
}

impl RenderEffects {
    /// No lighting, blur, noise, attenuation or gamma: the reflectance pattern, exactly
    /// box-filtered. For corner-accuracy tests.
    pub fn clean() -> Self {
        RenderEffects {
            lighting: false,
            attenuation_per_m: 0.0,
            backscatter: 0.0,
            backscatter_per_m: 0.0,
            light_sigma_deg: 0.0,
            vignetting: 0.0,
            blur_sigma_px: 0.0,
            read_noise: 0.0,
            full_well_e: 0.0,
            gamma: 1.0,
            exposure: 1.0,
            background: 0.25,
        }
    }

    /// Coastal water under a rig-mounted spotlight: `c = 0.5/m` (about 0.45 m of visibility per
    /// e-fold and way), a 12 % veil, a 30° spotlight, 25 % vignetting, 0.8 px blur, 1 % read noise,
    /// 10 000 e⁻ full well, gamma 2.2.
    pub fn underwater() -> Self {
        RenderEffects {
            lighting: true,
            attenuation_per_m: 0.5,
            backscatter: 0.12,
            backscatter_per_m: 0.8,
            light_sigma_deg: 30.0,
            vignetting: 0.25,
            blur_sigma_px: 0.8,
            read_noise: 0.01,
            full_well_e: 10_000.0,
            gamma: 2.2,
            exposure: 0.8,
            background: 0.0,
        }
    }

    /// In air: the same light, optics and sensor as [`RenderEffects::underwater`] without
    /// attenuation and veil, in front of a dim wall.
    pub fn in_air() -> Self {
        RenderEffects {
            attenuation_per_m: 0.0,
            backscatter: 0.0,
            background: 0.1,
            light_sigma_deg: 40.0,
            ..Self::underwater()
        }
    }

    /// Checks every field; errors name it.
    pub fn validate(&self) -> Result<()> {
        let fields = [
            ("attenuation_per_m", self.attenuation_per_m),
            ("backscatter", self.backscatter),
            ("backscatter_per_m", self.backscatter_per_m),
            ("light_sigma_deg", self.light_sigma_deg),
            ("vignetting", self.vignetting),
            ("blur_sigma_px", self.blur_sigma_px),
            ("read_noise", self.read_noise),
            ("full_well_e", self.full_well_e),
            ("background", self.background),
        ];
        for (name, v) in fields {
            let name = format!("effects.{name}");
            ensure_finite(&name, v)?;
            if v < 0.0 {
                return Err(Error::invalid(name, format!("must be >= 0, got {v}")));
            }
        }
        if self.vignetting >= 1.0 {
            return Err(Error::invalid(
                "effects.vignetting",
                format!("must be < 1, got {}", self.vignetting),
            ));
        }
        if self.blur_sigma_px > 50.0 {
            return Err(Error::invalid(
                "effects.blur_sigma_px",
                format!("{} px is beyond 50 px", self.blur_sigma_px),
            ));
        }
        uw_core::error::ensure_positive("effects.gamma", self.gamma)?;
        uw_core::error::ensure_positive("effects.exposure", self.exposure)?;
        Ok(())
    }
}

/// A spotlight in a camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpotLight {
    /// Position, metres.
    pub position: Vector3<f64>,
    /// Unit direction of the beam axis.
    pub axis: Vector3<f64>,
}

impl SpotLight {
    /// The light expressed in another frame: `b_from_a` maps this light's frame `a` to `b`.
    pub fn transformed(&self, b_from_a: &Isometry3<f64>) -> Self {
        SpotLight {
            position: (b_from_a * nalgebra::Point3::from(self.position)).coords,
            axis: b_from_a.rotation * self.axis,
        }
        .fix()
    }

    fn fix(self) -> Self {
        SpotLight { position: self.position, axis: self.axis.normalize() }
    }

    /// Gaussian profile `exp(−½ (θ/σ)²)` for a direction (unit) from the light.
    #[inline]
    fn profile(&self, dir: &Vector3<f64>, sigma_rad: f64) -> f64 {
        if sigma_rad <= 0.0 {
            return 1.0;
        }
        let c = dir.dot(&self.axis).clamp(-1.0, 1.0);
        let th = c.acos();
        (-0.5 * (th / sigma_rad).powi(2)).exp()
    }
}

/// Ray origins and directions back-projected at every pixel corner of one camera, for fast exact
/// sub-pixel ray lookup (see the module documentation).
#[derive(Debug, Clone)]
pub struct RayGrid {
    width: u32,
    height: u32,
    /// `(W+1) × (H+1)` entries, row-major; `[ox, oy, oz, dx, dy, dz]`, NaN where no ray exists.
    rays: Vec<[f64; 6]>,
}

impl RayGrid {
    /// Back-projects the pixel-corner grid of `model` (in parallel).
    pub fn new<M: CameraModel + Sync + ?Sized>(model: &M) -> Self {
        let (w, h) = model.image_size();
        let gw = w as usize + 1;
        let mut rays = vec![[f64::NAN; 6]; gw * (h as usize + 1)];
        par_rows(&mut rays, gw, |j, row| {
            for (i, out) in row.iter_mut().enumerate() {
                let px = Vector2::new(i as f64 - 0.5, j as f64 - 0.5);
                if let Some(r) = model.backproject(px) {
                    *out = [r.origin.x, r.origin.y, r.origin.z, r.dir.x, r.dir.y, r.dir.z];
                }
            }
        });
        RayGrid { width: w, height: h, rays }
    }

    /// Image size the grid was made for.
    pub fn image_size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// The ray through pixel `(x, y)` at offset `(fx, fy) ∈ [0, 1)²` from the pixel's top-left
    /// corner, interpolated; `None` where a corner ray is missing.
    #[inline]
    pub fn ray(&self, x: u32, y: u32, fx: f64, fy: f64) -> Option<Ray> {
        let gw = self.width as usize + 1;
        let k = y as usize * gw + x as usize;
        let (a, b, c, d) =
            (&self.rays[k], &self.rays[k + 1], &self.rays[k + gw], &self.rays[k + gw + 1]);
        let (wa, wb, wc, wd) = ((1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy);
        let mut v = [0.0; 6];
        for m in 0..6 {
            v[m] = wa * a[m] + wb * b[m] + wc * c[m] + wd * d[m];
        }
        if v[0].is_nan() {
            return None;
        }
        let dir = Vector3::new(v[3], v[4], v[5]).normalize();
        Some(Ray { origin: Vector3::new(v[0], v[1], v[2]), dir })
    }
}

/// What one camera sees of one board pose.
#[derive(Debug, Clone, Copy)]
pub struct BoardScene<'a> {
    /// The board.
    pub board: &'a Checkerboard,
    /// Board pose in this camera's frame.
    pub cam_from_board: Isometry3<f64>,
    /// The light, in this camera's frame.
    pub light: SpotLight,
    /// Distance (metres) at which a facing white board is exposed to `exposure`.
    pub reference_distance_m: f64,
    /// A wall, a bar and a highlight around and on the board (this camera's frame); `None` for
    /// the board alone in front of a constant background.
    pub surroundings: Option<&'a Surroundings>,
}

/// Surroundings of a board render, for detector stress tests: a wall behind the board that
/// receives the light and the board's cast shadow, a bar that casts its shadow onto the board
/// (and, when visible, hides part of it), and a specular highlight on the board. Positions are
/// in one camera's frame (see [`Surroundings::transformed`]).
///
/// # Shading
///
/// Each sub-pixel sample finds the nearest of board, visible bar and wall along its ray. The
/// point `P` there, of reflectance `ρ` and unit normal `m`, gets `J = ρ (E_direct + E_ambient)`
/// (the image model of the module documentation, with `|m·l|` for the cosine), where the
/// direct light is zero when the segment from `P` to the light meets the board (for a wall
/// point) or the bar, and `E_ambient = ambient · E_ref` with `E_ref` the direct light on a white
/// board facing the camera at the reference distance (fill light from elsewhere, so shadows
/// are not black). The highlight adds `glare · exposure · exp(−½ |q − q₀|² / r²)` at board point
/// `q`, attenuated like the board's own light. Misses see `background` as before. Without
/// lighting, `J = exposure · ρ` for board, bar and wall alike and shadows do not exist.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Surroundings {
    /// A plane behind the board.
    pub wall: Option<Wall>,
    /// A straight bar (a strip of constant width) between the light and the board.
    pub bar: Option<Bar>,
    /// A specular highlight on the board.
    pub glare: Option<Glare>,
    /// Fill light in shadows, as a fraction of the reference direct light `E_ref`.
    pub ambient: f64,
}

/// The plane `normal · X = offset_m`; `normal` (unit) points away from the camera.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Wall {
    /// Unit normal, pointing away from the camera.
    pub normal: Vector3<f64>,
    /// Plane offset along the normal, metres.
    pub offset_m: f64,
    /// Reflectance.
    pub albedo: f64,
}

/// An infinitely long strip through `centre_m` along `axis`, `2 · half_width_m` wide, in the
/// plane through `centre_m` with unit normal `normal`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Bar {
    /// A point on the bar's centre line, metres.
    pub centre_m: Vector3<f64>,
    /// Unit direction of the centre line.
    pub axis: Vector3<f64>,
    /// Unit normal of the strip's plane.
    pub normal: Vector3<f64>,
    /// Half the strip's width, metres.
    pub half_width_m: f64,
    /// Reflectance.
    pub albedo: f64,
    /// Whether the camera sees the bar (`false`: it only casts its shadow, like an arm outside
    /// the view).
    pub visible: bool,
}

/// A Gaussian highlight on the board at board point `centre_board_m` (board frame, metres).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Glare {
    /// Centre on the board, board frame, metres.
    pub centre_board_m: [f64; 2],
    /// Standard deviation of the spot on the board, metres.
    pub radius_m: f64,
    /// Peak, in units of `exposure` (1 saturates a white board).
    pub strength: f64,
}

impl Bar {
    /// Ray parameter where the ray `origin + t · dir` meets the strip, if it does (`t > 0`).
    pub fn hit(&self, origin: &Vector3<f64>, dir: &Vector3<f64>) -> Option<f64> {
        let denom = self.normal.dot(dir);
        if denom.abs() < 1e-15 {
            return None;
        }
        let t = self.normal.dot(&(self.centre_m - origin)) / denom;
        if t <= 0.0 {
            return None;
        }
        let across = self.normal.cross(&self.axis);
        let q = origin + dir * t - self.centre_m;
        (q.dot(&across).abs() <= self.half_width_m).then_some(t)
    }
}

impl Surroundings {
    /// The surroundings expressed in another frame: `b_from_a` maps this frame `a` to `b`.
    pub fn transformed(&self, b_from_a: &Isometry3<f64>) -> Self {
        let r = b_from_a.rotation;
        let t = b_from_a.translation.vector;
        Surroundings {
            wall: self.wall.map(|w| {
                let normal = r * w.normal;
                Wall { normal, offset_m: w.offset_m + normal.dot(&t), ..w }
            }),
            bar: self.bar.map(|b| Bar {
                centre_m: r * b.centre_m + t,
                axis: r * b.axis,
                normal: r * b.normal,
                ..b
            }),
            glare: self.glare,
            ambient: self.ambient,
        }
    }

    /// Checks every field; errors name it.
    pub fn validate(&self) -> Result<()> {
        let unit = |name: &str, v: &Vector3<f64>| {
            if (v.norm() - 1.0).abs() > 1e-6 {
                return Err(Error::invalid(name, format!("must be a unit vector, got {v:?}")));
            }
            Ok(())
        };
        let albedo = |name: &str, a: f64| {
            if !(0.0..=1.0).contains(&a) {
                return Err(Error::invalid(name, format!("must be within 0..=1, got {a}")));
            }
            Ok(())
        };
        if let Some(w) = &self.wall {
            unit("surroundings.wall.normal", &w.normal)?;
            ensure_finite("surroundings.wall.offset_m", w.offset_m)?;
            albedo("surroundings.wall.albedo", w.albedo)?;
        }
        if let Some(b) = &self.bar {
            unit("surroundings.bar.axis", &b.axis)?;
            unit("surroundings.bar.normal", &b.normal)?;
            if b.axis.dot(&b.normal).abs() > 1e-6 {
                return Err(Error::invalid(
                    "surroundings.bar.axis",
                    "must lie in the bar's plane (perpendicular to its normal)",
                ));
            }
            uw_core::error::ensure_positive("surroundings.bar.half_width_m", b.half_width_m)?;
            albedo("surroundings.bar.albedo", b.albedo)?;
            for (i, c) in b.centre_m.iter().enumerate() {
                ensure_finite(&format!("surroundings.bar.centre_m[{i}]"), *c)?;
            }
        }
        if let Some(g) = &self.glare {
            uw_core::error::ensure_positive("surroundings.glare.radius_m", g.radius_m)?;
            ensure_finite("surroundings.glare.strength", g.strength)?;
            if g.strength < 0.0 {
                return Err(Error::invalid("surroundings.glare.strength", "must be >= 0"));
            }
        }
        if !(0.0..=1.0).contains(&self.ambient) {
            return Err(Error::invalid(
                "surroundings.ambient",
                format!("must be within 0..=1, got {}", self.ambient),
            ));
        }
        Ok(())
    }
}

/// Renders the board as seen by `model` into an 8-bit grey image.
///
/// `supersample` is `S` (S×S samples per pixel, 1..=16); `rays` must come from the same model.
/// `seed` and `stream` select the random streams (jitter and noise): the same arguments give the
/// same bytes.
pub fn render_board<M: CameraModel + Sync + ?Sized>(
    model: &M,
    rays: &RayGrid,
    scene: &BoardScene<'_>,
    effects: &RenderEffects,
    supersample: u32,
    seed: u64,
    stream: u64,
) -> Result<GrayImage> {
    let linear = render_board_linear(model, rays, scene, effects, supersample, seed, stream)?;
    Ok(finish_sensor(linear, effects, seed, stream))
}

/// As [`render_board`] but stops before blur, noise and quantisation: the linear sensor value of
/// each pixel.
pub fn render_board_linear<M: CameraModel + Sync + ?Sized>(
    model: &M,
    rays: &RayGrid,
    scene: &BoardScene<'_>,
    effects: &RenderEffects,
    supersample: u32,
    seed: u64,
    stream: u64,
) -> Result<ImageBuffer<Luma<f32>, Vec<f32>>> {
    effects.validate()?;
    scene.board.validate()?;
    if !(1..=16).contains(&supersample) {
        return Err(Error::invalid(
            "supersample",
            format!("must be within 1..=16, got {supersample}"),
        ));
    }
    let (w, h) = model.image_size();
    if rays.image_size() != (w, h) {
        return Err(Error::Mismatch(format!(
            "ray grid is {:?} but the camera image is {w}x{h}; build the RayGrid from this camera",
            rays.image_size()
        )));
    }
    uw_core::error::ensure_positive("reference_distance_m", scene.reference_distance_m)?;
    let c = effects.attenuation_per_m;
    let sigma_l = effects.light_sigma_deg.to_radians();
    let dref = scene.reference_distance_m;
    let veil_ref = effects.backscatter * (1.0 - (-effects.backscatter_per_m * dref).exp());
    let i0 = if effects.lighting {
        let lit = effects.exposure - veil_ref;
        if lit <= 0.0 || scene.board.white <= 0.0 {
            return Err(Error::invalid(
                "effects.backscatter",
                format!(
                    "the veil ({veil_ref:.3}) reaches the exposure ({}): lower backscatter or raise exposure",
                    effects.exposure
                ),
            ));
        }
        lit * dref * dref * (2.0 * c * dref).exp() / scene.board.white
    } else {
        0.0
    };
    let board_from_cam = scene.cam_from_board.inverse();
    let n = scene.cam_from_board.rotation * Vector3::z();
    let d = n.dot(&scene.cam_from_board.translation.vector);
    let light = scene.light;
    let board = scene.board;

    // Lighting, attenuation and veil vary smoothly; only the reflectance changes within a pixel.
    // So they are evaluated once per pixel on its centre ray, and each sub-pixel sample only
    // decides what it sees: a reflectance `ρ` (value `ρ·lit + veil_hit`) or no board
    // (`miss`).
    struct PixelShading {
        lit: f64,
        veil_hit: f64,
        miss: f64,
    }
    let pixel_shading = |ray: &Ray| -> PixelShading {
        if !effects.lighting {
            return PixelShading {
                lit: effects.exposure,
                veil_hit: 0.0,
                miss: effects.exposure * effects.background,
            };
        }
        let veil_dir = (ray.at(dref) - light.position).normalize();
        let veil_inf = effects.backscatter * light.profile(&veil_dir, sigma_l);
        let miss = effects.background + veil_inf;
        match ray.intersect_plane(&n, d) {
            None => PixelShading { lit: 0.0, veil_hit: miss, miss },
            Some(t) => {
                let lv = ray.at(t) - light.position;
                let dist = lv.norm();
                let l = lv / dist;
                let cos_i = n.dot(&l).max(0.0);
                let e = i0 * light.profile(&l, sigma_l) * cos_i / (dist * dist) * (-c * dist).exp();
                PixelShading {
                    lit: e * (-c * t).exp(),
                    veil_hit: veil_inf * (1.0 - (-effects.backscatter_per_m * t).exp()),
                    miss,
                }
            }
        }
    };
    let albedo = |ray: &Ray| -> Option<f64> {
        let t = ray.intersect_plane(&n, d)?;
        let q = board_from_cam * nalgebra::Point3::from(ray.at(t));
        board.albedo(q.x, q.y)
    };
    if let Some(sur) = scene.surroundings {
        sur.validate()?;
    }
    // With surroundings every sample is shaded on its own (see [`Surroundings`]): shadows and
    // the wall change within a pixel.
    let e_ref = if effects.lighting { i0 / (dref * dref) * (-c * dref).exp() } else { 0.0 };
    let on_board = |p: &Vector3<f64>| {
        let q = board_from_cam * nalgebra::Point3::from(*p);
        let (x0, y0, x1, y1) = board.extent();
        q.x >= x0 && q.x <= x1 && q.y >= y0 && q.y <= y1
    };
    let sample_value = |sur: &Surroundings, ray: &Ray| -> f64 {
        enum Hit {
            Board,
            Bar,
            Wall,
        }
        let veil_inf = if effects.lighting {
            effects.backscatter
                * light.profile(&(ray.at(dref) - light.position).normalize(), sigma_l)
        } else {
            0.0
        };
        let miss = if effects.lighting {
            effects.background + veil_inf
        } else {
            effects.exposure * effects.background
        };
        let mut best: Option<(f64, Hit, f64, Vector3<f64>)> = None;
        let mut consider = |t: f64, hit: Hit, rho: f64, normal: Vector3<f64>| {
            if best.as_ref().is_none_or(|b| t < b.0) {
                best = Some((t, hit, rho, normal));
            }
        };
        if let Some(t) = ray.intersect_plane(&n, d) {
            let q = board_from_cam * nalgebra::Point3::from(ray.at(t));
            if let Some(a) = board.albedo(q.x, q.y) {
                consider(t, Hit::Board, a, n);
            }
        }
        if let Some(b) = sur.bar.filter(|b| b.visible)
            && let Some(t) = b.hit(&ray.origin, &ray.dir)
        {
            consider(t, Hit::Bar, b.albedo, b.normal);
        }
        if let Some(w) = &sur.wall
            && let Some(t) = ray.intersect_plane(&w.normal, w.offset_m)
        {
            consider(t, Hit::Wall, w.albedo, w.normal);
        }
        let Some((t, hit, rho, normal)) = best else { return miss };
        let p = ray.at(t);
        let glare = match (&hit, &sur.glare) {
            (Hit::Board, Some(g)) => {
                let q = board_from_cam * nalgebra::Point3::from(p);
                let (dx, dy) = (q.x - g.centre_board_m[0], q.y - g.centre_board_m[1]);
                g.strength
                    * effects.exposure
                    * (-0.5 * (dx * dx + dy * dy) / (g.radius_m * g.radius_m)).exp()
            }
            _ => 0.0,
        };
        if !effects.lighting {
            return effects.exposure * rho + glare;
        }
        let lv = p - light.position;
        let dist = lv.norm();
        let l = lv / dist;
        let shadowed = {
            let by_board = !matches!(hit, Hit::Board) && {
                let denom = n.dot(&lv);
                denom.abs() > 1e-15 && {
                    let s = (d - n.dot(&light.position)) / denom;
                    s > 0.0 && s < 1.0 - 1e-9 && on_board(&(light.position + lv * s))
                }
            };
            let by_bar = !matches!(hit, Hit::Bar)
                && sur
                    .bar
                    .is_some_and(|b| b.hit(&light.position, &l).is_some_and(|s| s < dist - 1e-9));
            by_board || by_bar
        };
        let direct = if shadowed {
            0.0
        } else {
            i0 * light.profile(&l, sigma_l) * normal.dot(&l).abs() / (dist * dist)
                * (-c * dist).exp()
        };
        let e = direct + sur.ambient * e_ref;
        let veil = veil_inf * (1.0 - (-effects.backscatter_per_m * t).exp());
        (rho * e + glare) * (-c * t).exp() + veil
    };

    let s = supersample as usize;
    let inv_s = 1.0 / s as f64;
    let mut out = vec![0f32; w as usize * h as usize];
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let half_diag2 = cx * cx + cy * cy;
    let jitter_seed = seed ^ 0x6A09_E667_F3BC_C908;
    par_rows(&mut out, w as usize, |y, row| {
        let mut rng = Rng::fork(jitter_seed, stream.wrapping_mul(1 << 20).wrapping_add(y as u64));
        for (x, o) in row.iter_mut().enumerate() {
            let ray_at = |fx: f64, fy: f64| {
                rays.ray(x as u32, y as u32, fx, fy).or_else(|| {
                    model.backproject(Vector2::new(x as f64 - 0.5 + fx, y as f64 - 0.5 + fy))
                })
            };
            let Some(shading) = ray_at(0.5, 0.5).map(|r| pixel_shading(&r)) else {
                *o = 0.0;
                continue;
            };
            let mut acc = 0.0;
            for sy in 0..s {
                for sx in 0..s {
                    let fx = (sx as f64 + rng.uniform()) * inv_s;
                    let fy = (sy as f64 + rng.uniform()) * inv_s;
                    acc += match (scene.surroundings, ray_at(fx, fy)) {
                        (Some(sur), Some(r)) => sample_value(sur, &r),
                        (_, r) => match r.and_then(|r| albedo(&r)) {
                            Some(a) => a * shading.lit + shading.veil_hit,
                            None => shading.miss,
                        },
                    };
                }
            }
            let mut v = acc / (s * s) as f64;
            if effects.vignetting > 0.0 {
                let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                v *= 1.0 - effects.vignetting * (dx * dx + dy * dy) / half_diag2;
            }
            *o = v as f32;
        }
    });
    Ok(ImageBuffer::from_raw(w, h, out).expect("buffer has w*h values"))
}

/// Blur, noise, clipping, gamma and 8-bit quantisation of a linear sensor image.
pub fn finish_sensor(
    mut img: ImageBuffer<Luma<f32>, Vec<f32>>,
    effects: &RenderEffects,
    seed: u64,
    stream: u64,
) -> GrayImage {
    if effects.blur_sigma_px > 0.0 {
        img = gaussian_blur(&img, effects.blur_sigma_px);
    }
    let (w, h) = img.dimensions();
    let noisy = effects.read_noise > 0.0 || effects.full_well_e > 0.0;
    let mut rng = Rng::fork(seed ^ 0xBB67_AE85_84CA_A73B, stream);
    let inv_gamma = 1.0 / effects.gamma;
    let data: Vec<u8> = img
        .into_raw()
        .into_iter()
        .map(|v| {
            let mut v = v as f64;
            if noisy {
                let shot =
                    if effects.full_well_e > 0.0 { v.max(0.0) / effects.full_well_e } else { 0.0 };
                v += rng.normal() * (shot + effects.read_noise * effects.read_noise).sqrt();
            }
            let v = v.clamp(0.0, 1.0);
            let v = if effects.gamma == 1.0 { v } else { v.powf(inv_gamma) };
            (v * 255.0).round() as u8
        })
        .collect();
    GrayImage::from_raw(w, h, data).expect("buffer has w*h values")
}

/// Separable Gaussian blur with clamp-to-edge borders; kernel radius `ceil(3σ)`.
pub fn gaussian_blur(
    img: &ImageBuffer<Luma<f32>, Vec<f32>>,
    sigma_px: f64,
) -> ImageBuffer<Luma<f32>, Vec<f32>> {
    let (w, h) = img.dimensions();
    let (w, h) = (w as usize, h as usize);
    let r = (3.0 * sigma_px).ceil() as isize;
    let mut k: Vec<f32> =
        (-r..=r).map(|i| (-0.5 * (i as f64 / sigma_px).powi(2)).exp() as f32).collect();
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= sum);
    let src = img.as_raw();
    let mut tmp = vec![0f32; w * h];
    par_rows(&mut tmp, w, |y, row| {
        let line = &src[y * w..(y + 1) * w];
        for (x, o) in row.iter_mut().enumerate() {
            let mut acc = 0.0;
            for (ki, kv) in k.iter().enumerate() {
                let xx = (x as isize + ki as isize - r).clamp(0, w as isize - 1) as usize;
                acc += kv * line[xx];
            }
            *o = acc;
        }
    });
    let mut out = vec![0f32; w * h];
    par_rows(&mut out, w, |y, row| {
        for (ki, kv) in k.iter().enumerate() {
            let yy = (y as isize + ki as isize - r).clamp(0, h as isize - 1) as usize;
            let line = &tmp[yy * w..(yy + 1) * w];
            for (o, v) in row.iter_mut().zip(line) {
                *o += kv * v;
            }
        }
    });
    ImageBuffer::from_raw(w as u32, h as u32, out).expect("buffer has w*h values")
}

#[cfg(test)]
mod tests {
    use super::*;
    use uw_core::camera::PinholeCamera;
    use uw_core::presets::builtin_rig;

    #[test]
    fn ray_grid_interpolation_matches_exact_backprojection() {
        // Property: interpolated sub-pixel rays of the built-in housing camera (distortion plus
        // refraction) at 320x256 hit a plane at 0.6 m within 1e-3 px (projected back) of the
        // exact ray. The error scales with the square of the pixel's angle: 16x less at 1280x1024.
        let rig = builtin_rig("housing").unwrap();
        let cam = rig.physical.unwrap().left;
        let cam = uw_core::Housing { camera: cam.camera.scaled(0.25), port: cam.port };
        let grid = RayGrid::new(&cam);
        let mut rng = Rng::new(3);
        for _ in 0..300 {
            let (x, y) = (rng.below(320) as u32, rng.below(256) as u32);
            let (fx, fy) = (rng.uniform(), rng.uniform());
            let r = grid.ray(x, y, fx, fy).unwrap();
            let t = r.intersect_plane(&Vector3::z(), 0.6).unwrap();
            let px = cam.project(&r.at(t)).unwrap();
            let want = Vector2::new(x as f64 - 0.5 + fx, y as f64 - 0.5 + fy);
            assert!((px - want).norm() < 1e-3, "{px:?} vs {want:?}");
        }
    }

    #[test]
    fn blur_preserves_mean_and_is_symmetric() {
        // Property: the blur keeps a constant image constant (1e-5) and spreads a centred impulse
        // symmetrically (1e-7).
        let mut img = ImageBuffer::from_pixel(21, 21, Luma([0.5f32]));
        let flat = gaussian_blur(&img, 1.5);
        assert!(flat.pixels().all(|p| (p.0[0] - 0.5).abs() < 1e-5));
        img.pixels_mut().for_each(|p| p.0[0] = 0.0);
        img.put_pixel(10, 10, Luma([1.0]));
        let b = gaussian_blur(&img, 1.5);
        assert!((b.get_pixel(8, 10).0[0] - b.get_pixel(12, 10).0[0]).abs() < 1e-7);
        assert!((b.get_pixel(10, 7).0[0] - b.get_pixel(7, 10).0[0]).abs() < 1e-7);
        let total: f32 = b.pixels().map(|p| p.0[0]).sum();
        assert!((total - 1.0).abs() < 1e-5);
    }

    #[test]
    fn sensor_noise_has_the_shot_plus_read_standard_deviation() {
        // Property: on a flat linear 0.5 image (gamma 1, no blur) the 8-bit noise has standard
        // deviation 255·sqrt(0.5/full_well + read²) = 3.12 within 2 % (40 000 pixels: the
        // sampling error of the estimate is 0.35 %), and mean 127.5 within 0.1.
        let fx = RenderEffects {
            blur_sigma_px: 0.0,
            gamma: 1.0,
            read_noise: 0.01,
            full_well_e: 10_000.0,
            ..RenderEffects::underwater()
        };
        let img = finish_sensor(ImageBuffer::from_pixel(200, 200, Luma([0.5f32])), &fx, 9, 0);
        let v: Vec<f64> = img.pixels().map(|p| p.0[0] as f64).collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
        let want = 255.0 * (0.5f64 / 10_000.0 + 1e-4).sqrt();
        assert!((sd - want).abs() < 0.02 * want, "sd {sd} vs {want}");
        assert!((mean - 127.5).abs() < 0.1, "mean {mean}");
    }

    #[test]
    fn underwater_white_is_darker_with_distance_and_veil_lifts_black() {
        // Property (image model): with water, the same board farther away is darker (Beer-Lambert
        // and inverse square), and the veil lifts the black squares above their clean value.
        let cam = PinholeCamera::from_hfov(160, 120, 60.0);
        let grid = RayGrid::new(&cam);
        let board = Checkerboard::new(3, 2, 0.05);
        let fx = RenderEffects {
            blur_sigma_px: 0.0,
            read_noise: 0.0,
            full_well_e: 0.0,
            vignetting: 0.0,
            gamma: 1.0,
            ..RenderEffects::underwater()
        };
        let light = SpotLight { position: Vector3::zeros(), axis: Vector3::z() };
        let mean_at = |z: f64| {
            let pose = Isometry3::translation(-board.centre().x, -board.centre().y, z);
            let scene = BoardScene {
                board: &board,
                cam_from_board: pose,
                light,
                reference_distance_m: 0.6,
                surroundings: None,
            };
            let img = render_board_linear(&cam, &grid, &scene, &fx, 2, 1, 0).unwrap();
            // Margin pixel just left of the first square column is white; centre is a corner.
            let p = cam.project(&Vector3::new(-board.centre().x - 0.06, 0.0, z)).unwrap();
            img.get_pixel(p.x.round() as u32, p.y.round() as u32).0[0]
        };
        let (near, far) = (mean_at(0.5), mean_at(1.0));
        assert!(near > 3.0 * far, "white at 0.5 m {near} vs 1.0 m {far}");
        let pose = Isometry3::translation(-board.centre().x, -board.centre().y, 0.6);
        let scene = BoardScene {
            board: &board,
            cam_from_board: pose,
            light,
            reference_distance_m: 0.6,
            surroundings: None,
        };
        let img = render_board_linear(&cam, &grid, &scene, &fx, 2, 1, 0).unwrap();
        // Centre of the square at board (0.5 s, 0.5 s) is black (squares alternate from (-,-)).
        let p = cam.project(&(pose * nalgebra::Point3::new(0.025, 0.025, 0.0)).coords).unwrap();
        let black = img.get_pixel(p.x.round() as u32, p.y.round() as u32).0[0] as f64;
        assert!(black > board.black * 0.8 + 0.02, "black {black} not lifted by the veil");
    }
}
