//! The light of a scene and the bubbles in it: the lamp, the projector and the ambient daylight
//! shading a surface point (with the bubbles' shadows and the pattern light they bend), and the
//! bubbles composited over a camera sample (exact optics in focus, a disc out of focus).

use super::pattern::{caustic, pattern_value};
use super::spec::{PatternKind, SceneSpec, Water};
use super::world::{SurfaceHit, World};
use crate::bubbles::{self, Bubble, Tiles};
use nalgebra::{Isometry3, Vector2, Vector3};
use uw_core::camera::{CameraModel, Ray};
use uw_core::geometry::bvh::sphere_hit;
use uw_core::refraction::Housing;
use uw_core::rig::{PhysicalRig, ProjectorMount};

/// Aperture radius of the camera lens (thin-lens defocus of bubbles), metres.
const APERTURE_RADIUS_M: f64 = 0.004;
/// Aperture radius of the projector lens (soft bubble shadows), metres.
const PROJECTOR_APERTURE_M: f64 = 0.003;
/// Radius of the lamp's emitting disc (soft bubble shadows), metres.
const LAMP_RADIUS_M: f64 = 0.02;

/// The bubbles of a render and their candidate lists in the projector's and the lamp's light.
pub(super) struct BubbleScene<'a> {
    bubbles: &'a [Bubble],
    pub(super) exposure_s: f64,
    n_water: f64,
    /// Bubbles by projector pixel (16 px tiles).
    proj: Option<Tiles>,
    /// Bubbles by direction from the lamp (tangent space, 0.01 tiles).
    lamp: Tiles,
}

pub(super) struct Lights<'a> {
    spot_pos: Vector3<f64>,
    spot_axis: Vector3<f64>,
    spot_sigma: f64,
    k_s: f64,
    k_p: f64,
    k_a: f64,
    projector: Option<&'a ProjectorMount>,
    pattern: PatternKind,
    water: Water,
    focus_m: f64,
    beta: f64,
    pub(super) background: f64,
    pub(super) bubbles: Option<BubbleScene<'a>>,
}

/// What the bubbles of one view need: candidates per 16 px tile, and each bubble's mean
/// radiance for the defocused branch (black where not needed).
pub(super) struct ViewBubbles {
    pub(super) tiles: Tiles,
    mean: Vec<[f64; 3]>,
}

/// One bubble along a camera sample's ray.
#[derive(Debug, Clone, Copy)]
pub(super) enum BubbleHit {
    /// In focus: the exact optics at the entry point of the (lens-jittered) ray.
    Sharp { t: f64 },
    /// Out of focus: a disc of this opacity with the bubble's mean radiance.
    Soft { alpha: f64 },
}

impl Lights<'_> {
    pub(super) fn veil(&self, t: f64) -> [f64; 3] {
        let f = if t.is_finite() { 1.0 - (-self.beta * t).exp() } else { 1.0 };
        self.water.backscatter_rgb.map(|b| b * f)
    }

    /// What a ray sees where it leaves the scene: the veil, the background and daylight from
    /// the surface above.
    fn environment(&self, dir: &Vector3<f64>) -> [f64; 3] {
        let sky = self.k_a * (-dir.y).max(0.0).powf(1.5);
        self.veil(f64::INFINITY).map(|b| b + self.background + sky)
    }

    /// `(with pattern and bubbles, clean, with pattern but without bubbles)` camera values of a
    /// surface point; the bubbles (their shadows and bent pattern) at time `tau_s`, if given.
    pub(super) fn shade(
        &self,
        world: &World,
        h: &SurfaceHit,
        tau_s: Option<f64>,
    ) -> ([f64; 3], [f64; 3], [f64; 3]) {
        let c = self.water.attenuation_rgb_per_m;
        let ls = self.spot_pos - h.p;
        let ds = ls.norm();
        let l = ls / ds;
        let prof = {
            let a = (-l).dot(&self.spot_axis).clamp(-1.0, 1.0).acos();
            (-0.5 * (a / self.spot_sigma).powi(2)).exp()
        };
        let spot = self.k_s * prof * h.n.dot(&l).max(0.0) / (ds * ds);
        let bub = self.bubbles.as_ref().zip(tau_s);
        // The lamp's light left by the bubbles between it and the point.
        let mut spot_keep = 1.0;
        if let Some((b, tau)) = bub
            && spot > 0.0
        {
            let d = -ls;
            if d.z > 1e-9 {
                for &bi in b.lamp.at(Vector2::new(d.x / d.z, d.y / d.z)) {
                    let bb = &b.bubbles[bi as usize];
                    spot_keep *= 1.0
                        - bubbles::light_occlusion(
                            &h.p,
                            &l,
                            ds,
                            LAMP_RADIUS_M,
                            &bb.centre_at(tau),
                            bb.radius_m,
                        );
                }
            }
        }
        let amb = self.k_a
            * caustic(&h.p, self.water.caustics, world.seed)
            * (0.5 + 0.5 * (-h.n.y).max(0.0));
        // Projector light per channel (attenuated), direct and bent by bubbles.
        let mut proj = [0.0; 3];
        let mut proj_free = [0.0; 3];
        if let (Some(pm), false) = (self.projector, self.pattern == PatternKind::None)
            && let Some(q) = pm.pattern_pixel(&h.p)
        {
            let (w, hh) = pm.housing.image_size();
            let pv = pattern_value(self.pattern, q, w, hh, world.seed);
            let cands: &[u32] = match (bub, self.bubbles.as_ref().and_then(|b| b.proj.as_ref())) {
                (Some(_), Some(t)) => t.at(q),
                _ => &[],
            };
            if (pv > 0.0 || !cands.is_empty())
                && let Some(r) = pm.ray_in_left(q)
            {
                let dp = (h.p - r.origin).norm();
                let lit = world.bvh.intersect(&r, 1e-9, dp * (1.0 - 1e-6) - 1e-5).is_none();
                if lit {
                    let free = self.k_p * pv * h.n.dot(&(-r.dir)).max(0.0) / (dp * dp);
                    let mut direct = free;
                    if let Some((b, tau)) = bub {
                        for &bi in cands {
                            let bb = &b.bubbles[bi as usize];
                            let cen = bb.centre_at(tau);
                            let to_light = -r.dir;
                            direct *= 1.0
                                - bubbles::light_occlusion(
                                    &h.p,
                                    &to_light,
                                    dp,
                                    PROJECTOR_APERTURE_M,
                                    &cen,
                                    bb.radius_m,
                                );
                            self.bent_pattern(
                                pm,
                                world,
                                h,
                                &r,
                                &cen,
                                bb.radius_m,
                                b.n_water,
                                &mut proj,
                            );
                        }
                    }
                    for k in 0..3 {
                        let att = (-c[k] * dp).exp();
                        proj[k] += direct * att;
                        proj_free[k] = free * att;
                    }
                }
            }
        }
        let veil = self.veil(h.t);
        let mut full = [0.0; 3];
        let mut clean = [0.0; 3];
        let mut free = [0.0; 3];
        for k in 0..3 {
            let s = spot * (-c[k] * ds).exp();
            let out = (-c[k] * h.t).exp();
            clean[k] = h.albedo[k] * (s + amb) * out + veil[k];
            full[k] = h.albedo[k] * (s * spot_keep + amb + proj[k]) * out + veil[k];
            free[k] = h.albedo[k] * (s + amb + proj_free[k]) * out + veil[k];
        }
        (full, clean, free)
    }

    /// Adds the projector light that the bubble `(cen, r)` bends onto the surface point (see
    /// [`crate::bubbles`]); `ray` is the projector's exact ray towards the point.
    #[allow(clippy::too_many_arguments)]
    fn bent_pattern(
        &self,
        pm: &ProjectorMount,
        world: &World,
        h: &SurfaceHit,
        ray: &Ray,
        cen: &Vector3<f64>,
        r: f64,
        n_w: f64,
        proj: &mut [f64; 3],
    ) {
        let axis = cen - ray.origin;
        let lb = axis.norm();
        let u = axis / lb;
        let rel = h.p - cen;
        let s = rel.dot(&u);
        let lat = rel - u * s;
        let rho = lat.norm();
        // Only in and around the shadow, and only where the projector sees the bubble sharply.
        if s <= r || rho > 2.0 * r || PROJECTOR_APERTURE_M * s / (s + lb) > 0.5 * r {
            return;
        }
        let Some((b, gain, dev)) = bubbles::bent_light(s, rho, r, n_w) else { return };
        let e = if rho > 1e-12 {
            lat / rho
        } else {
            u.cross(&Vector3::x()).try_normalize(1e-12).unwrap_or_else(Vector3::y)
        };
        let Some(qb) = pm.pattern_pixel(&(cen + e * b)) else { return };
        let (w, hh) = pm.housing.image_size();
        let pv = pattern_value(self.pattern, qb, w, hh, world.seed);
        if pv <= 0.0 {
            return;
        }
        let d_exit = u * dev.cos() + e * dev.sin();
        let irr = self.k_p * pv / (lb * lb) * gain * h.n.dot(&(-d_exit)).max(0.0);
        let path = lb + s / dev.cos().max(0.1);
        for (p, c) in proj.iter_mut().zip(self.water.attenuation_rgb_per_m) {
            *p += irr * (-c * path).exp();
        }
    }

    /// What a secondary ray (leaving a bubble) sees: the first object, lit (with the bubbles'
    /// shadows at `tau`), or the environment.
    fn trace(&self, world: &World, ray: &Ray, tau_s: f64) -> [f64; 3] {
        match world.intersect(ray, f64::INFINITY) {
            Some(hit) => self.shade(world, &hit, Some(tau_s)).0,
            None => self.environment(&ray.dir),
        }
    }

    /// Camera value of a bubble seen along `ray` entering it at `t` (attenuation and veil of the
    /// water between camera and bubble included).
    #[allow(clippy::too_many_arguments)]
    fn bubble_radiance(
        &self,
        world: &World,
        ray: &Ray,
        t: f64,
        cen: &Vector3<f64>,
        r: f64,
        tau_s: f64,
        n_w: f64,
    ) -> [f64; 3] {
        let p = bubbles::bubble_paths(ray, t, cen, r, n_w);
        let refl = self.trace(world, &p.reflected, tau_s);
        let trans = p.transmitted.map_or([0.0; 3], |tr| self.trace(world, &tr, tau_s));
        let w_t = (1.0 - p.reflectance).powi(2);
        let veil = self.veil(t);
        let c = self.water.attenuation_rgb_per_m;
        std::array::from_fn(|k| {
            (p.reflectance * refl[k] + w_t * trans[k]) * (-c[k] * t).exp() + veil[k]
        })
    }

    /// Defocus radius (object space) at ray distance `t` of a ray with focus distance `t_f`.
    #[inline]
    fn coc(t: f64, t_f: f64) -> f64 {
        APERTURE_RADIUS_M * (t_f - t).abs() / t_f
    }

    /// Composites the candidate bubbles over `behind` (the camera value without bubbles) for one
    /// sample at time `tau_s` with lens offset `lens` (unit disc); returns the value and the
    /// fraction of the sample covered by bubbles.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn composite(
        &self,
        world: &World,
        view: &ViewBubbles,
        ray: &Ray,
        t_surf: f64,
        cands: &[u32],
        tau_s: f64,
        lens: (f64, f64),
        mut value: [f64; 3],
        hits: &mut Vec<(f64, u32, BubbleHit)>,
    ) -> ([f64; 3], f64) {
        let Some(bs) = &self.bubbles else { return (value, 0.0) };
        hits.clear();
        let t_f = if ray.dir.z > 1e-9 {
            ((self.focus_m - ray.origin.z) / ray.dir.z).max(1e-3)
        } else {
            f64::INFINITY
        };
        let e1 = ray.dir.cross(&Vector3::y()).try_normalize(1e-12).unwrap_or_else(Vector3::x);
        let e2 = ray.dir.cross(&e1);
        let lens_off = (e1 * lens.0 + e2 * lens.1) * APERTURE_RADIUS_M;
        let focus = ray.at(t_f.min(1e3));
        let lens_ray =
            Ray { origin: ray.origin + lens_off, dir: (focus - ray.origin - lens_off).normalize() };
        for &bi in cands {
            let b = &bs.bubbles[bi as usize];
            let c = b.centre_at(tau_s);
            let tc = (c - ray.origin).dot(&ray.dir);
            if tc <= 0.0 {
                continue;
            }
            let a = Self::coc(tc, t_f);
            let rho = (ray.at(tc) - c).norm();
            if rho > b.radius_m + a {
                continue;
            }
            if a <= b.radius_m {
                if let Some(t) = sphere_hit(&lens_ray, &c, b.radius_m, 1e-9)
                    && t < t_surf
                {
                    hits.push((t, bi, BubbleHit::Sharp { t }));
                }
            } else if tc < t_surf {
                let alpha =
                    bubbles::disc_overlap(b.radius_m, a, rho) / (std::f64::consts::PI * a * a);
                if alpha > 1e-4 {
                    hits.push((tc, bi, BubbleHit::Soft { alpha }));
                }
            }
        }
        if hits.is_empty() {
            return (value, 0.0);
        }
        hits.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut keep = 1.0;
        for &(_, bi, hit) in hits.iter() {
            match hit {
                BubbleHit::Sharp { t } => {
                    let b = &bs.bubbles[bi as usize];
                    value = self.bubble_radiance(
                        world,
                        &lens_ray,
                        t,
                        &b.centre_at(tau_s),
                        b.radius_m,
                        tau_s,
                        bs.n_water,
                    );
                    keep = 0.0;
                }
                BubbleHit::Soft { alpha } => {
                    let m = view.mean[bi as usize];
                    for k in 0..3 {
                        value[k] = (1.0 - alpha) * value[k] + alpha * m[k];
                    }
                    keep *= 1.0 - alpha;
                }
            }
        }
        (value, 1.0 - keep)
    }
}

impl<'a> Lights<'a> {
    /// The lights of a render: the rig-mounted lamp, the projector and daylight, their gain set
    /// for the target depth, and the bubbles (`bubble_list`) in the projector's and the lamp's
    /// light.
    pub(super) fn new(
        spec: &SceneSpec,
        phys: &'a PhysicalRig,
        world: &World,
        bubble_list: &'a [Bubble],
        baseline: f64,
    ) -> Lights<'a> {
        let n_water = phys.left.port.map_or(1.333, |p| p.n_water);
        let c = spec.water.attenuation_rgb_per_m;
        let d = spec.depth_m;
        let gain = spec.effects.exposure * d * d * (2.0 * c[1] * d).exp();
        let spot_pos = Vector3::new(baseline / 2.0, -0.06, 0.0);
        let exposure_s = spec.exposure_ms * 1e-3;
        let bubble_scene = (!bubble_list.is_empty()).then(|| {
            let proj = phys.projector.as_ref().map(|pm| {
                let (pw, ph) = pm.housing.image_size();
                Tiles::new(
                    bubble_list.len(),
                    Vector2::zeros(),
                    Vector2::new(pw as f64, ph as f64),
                    16.0,
                    |i| {
                        let b = &bubble_list[i];
                        bubbles::projected_box(
                            b,
                            exposure_s,
                            b.radius_m.max(PROJECTOR_APERTURE_M),
                            1.5,
                            |p| pm.pattern_pixel(p),
                        )
                    },
                )
            });
            // Lamp shadows of bubbles near a surface only (those near the lamp block < 1 % of it).
            let lamp = Tiles::new(
                bubble_list.len(),
                Vector2::new(-2.0, -2.0),
                Vector2::new(4.0, 4.0),
                0.01,
                |i| {
                    let b = &bubble_list[i];
                    if b.centre_m[2] < world.target_front_z - 0.2
                        || b.centre_m[2] < spot_pos.z + 0.05
                    {
                        return None;
                    }
                    bubbles::projected_box(b, exposure_s, 0.3 * LAMP_RADIUS_M, 0.0, |p| {
                        let v = p - spot_pos;
                        (v.z > 1e-6).then(|| Vector2::new(v.x / v.z, v.y / v.z))
                    })
                },
            );
            BubbleScene {
                bubbles: bubble_list,
                exposure_s,
                n_water,
                proj: proj.filter(|t| !t.is_empty()),
                lamp,
            }
        });
        Lights {
            spot_pos,
            spot_axis: Vector3::new(0.0, 0.06, d).normalize(),
            spot_sigma: spec.effects.light_sigma_deg.max(1.0).to_radians(),
            k_s: 0.45 * gain,
            k_p: 0.55 * gain,
            k_a: 0.15 * spec.effects.exposure * (c[1] * d).exp(),
            projector: phys.projector.as_ref(),
            pattern: spec.pattern,
            water: spec.water,
            focus_m: d,
            beta: spec.effects.backscatter_per_m,
            background: spec.effects.background,
            bubbles: bubble_scene,
        }
    }
}

/// The bubbles' candidates and mean radiances for one view.
pub(super) fn view_bubbles(
    cam: &Housing,
    left_from_cam: &Isometry3<f64>,
    world: &World,
    lights: &Lights<'_>,
) -> Option<ViewBubbles> {
    let bs = lights.bubbles.as_ref()?;
    let cam_from_left = left_from_cam.inverse();
    let (w, h) = cam.image_size();
    let focus = lights.focus_m;
    let coc_z = |z: f64| APERTURE_RADIUS_M * (focus - z).abs() / focus;
    let tiles = Tiles::new(
        bs.bubbles.len(),
        Vector2::zeros(),
        Vector2::new(w as f64, h as f64),
        16.0,
        |i| {
            let b = &bs.bubbles[i];
            bubbles::projected_box(b, bs.exposure_s, coc_z(b.centre_m[2]), 1.5, |p| {
                cam.project(&cam_from_left.transform_point(&(*p).into()).coords)
            })
        },
    );
    // Mean radiance of the bubbles that are out of focus somewhere in this view: stratified rays
    // from the camera centre through the bubble's disc.
    let eye = left_from_cam.translation.vector;
    let idx: Vec<usize> = (0..bs.bubbles.len()).collect();
    let mean = uw_core::par::par_map(&idx, |&i| {
        let b = &bs.bubbles[i];
        let c = Vector3::from(b.centre_m);
        if coc_z(c.z) <= b.radius_m * 0.8 {
            return [0.0; 3];
        }
        let dir0 = (c - eye).normalize();
        let e1 = dir0.cross(&Vector3::y()).try_normalize(1e-12).unwrap_or_else(Vector3::x);
        let e2 = dir0.cross(&e1);
        let m = if b.radius_m > 1e-3 { 16 } else { 8 };
        let mut acc = [0.0; 3];
        let mut n = 0;
        for k in 0..m {
            let rad = b.radius_m * 0.999 * ((k as f64 + 0.5) / m as f64).sqrt();
            let ang = k as f64 * 2.399_963_229_728_653;
            let x = c + (e1 * ang.cos() + e2 * ang.sin()) * rad;
            let ray = Ray { origin: eye, dir: (x - eye).normalize() };
            if let Some(t) = sphere_hit(&ray, &c, b.radius_m, 1e-9) {
                let v = lights.bubble_radiance(world, &ray, t, &c, b.radius_m, 0.0, bs.n_water);
                for j in 0..3 {
                    acc[j] += v[j];
                }
                n += 1;
            }
        }
        acc.map(|v| v / n.max(1) as f64)
    });
    Some(ViewBubbles { tiles, mean })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::test_support::{rig, spec};
    use crate::scene::{BubblePreset, SceneKind, render_scene};
    use image::{GrayImage, RgbImage};

    #[test]
    fn bubbles_appear_in_both_views_at_their_projections() {
        // Property: each near bubble whose centre projects (exact model) at least 8 px inside both
        // images changes the 5x5 neighbourhood of that projection in both views (mean |diff| > 2
        // grey levels) compared with the same render without bubbles; at least 80 % pass (near
        // bubbles have ~100 px of disparity at 160 px width, so most are in one view only).
        let s = spec(SceneKind::Board, PatternKind::None, BubblePreset::MuchNear, (160, 120));
        let with = render_scene(&rig(), &s).unwrap();
        let without =
            render_scene(&rig(), &SceneSpec { bubbles: BubblePreset::None, ..s.clone() }).unwrap();
        let phys = with.rig.physical.unwrap();
        let right_from_left = phys.left_from_right.inverse();
        let local = |a: &RgbImage, b: &RgbImage, p: Vector2<f64>| {
            let (cx, cy) = (p.x.round() as i64, p.y.round() as i64);
            let mut acc = 0.0;
            for y in cy - 2..=cy + 2 {
                for x in cx - 2..=cx + 2 {
                    let (pa, pb) =
                        (a.get_pixel(x as u32, y as u32).0, b.get_pixel(x as u32, y as u32).0);
                    acc += (0..3).map(|k| (pa[k] as f64 - pb[k] as f64).abs()).sum::<f64>() / 3.0;
                }
            }
            acc / 25.0
        };
        let inside = |p: &Vector2<f64>| p.x > 8.0 && p.y > 8.0 && p.x < 152.0 && p.y < 112.0;
        let (mut tested, mut passed) = (0, 0);
        assert!(
            with.bubbles.len() >= 60 && with.bubbles.iter().all(|b| b.near),
            "{} bubbles",
            with.bubbles.len()
        );
        for b in &with.bubbles {
            let c = Vector3::from(b.centre_m);
            let (Some(pl), Some(pr)) = (
                phys.left.project(&c),
                phys.right.project(&right_from_left.transform_point(&c.into()).coords),
            ) else {
                continue;
            };
            if !inside(&pl) || !inside(&pr) {
                continue;
            }
            tested += 1;
            if local(&with.left, &without.left, pl) > 2.0
                && local(&with.right, &without.right, pr) > 2.0
            {
                passed += 1;
            }
        }
        assert!(
            tested >= 5 && passed as f64 >= 0.8 * tested as f64,
            "{passed}/{tested} bubbles seen in both views"
        );
        // Ground truth ignores bubbles.
        assert_eq!(with.disparity.unwrap().as_raw(), without.disparity.unwrap().as_raw());
    }

    #[test]
    fn a_bubble_in_front_of_the_target_occludes_it_in_both_views_at_its_own_disparity() {
        // Property: one still 4 mm bubble 15 cm in front of the board, on the line of sight of a
        // board pixel, covers that pixel in the left view and its own projection in the right
        // view (coverage >= 50 %, mean |diff| over 3x3 > 4 grey levels against no bubble), while
        // the right pixel where the board point behind it is seen (its projection through the
        // exact model, > 6 px away: the bubble is nearer, so its disparity is larger) keeps no
        // coverage and changes by < 2 grey levels. Fails if bubbles are composited behind the
        // target, placed only off it, or drawn in one view only.
        let mut s = spec(SceneKind::Board, PatternKind::None, BubblePreset::None, (320, 240));
        s.supersample = 2;
        let base = render_scene(&rig(), &s).unwrap();
        let phys = base.rig.physical.unwrap();
        let right_from_left = phys.left_from_right.inverse();
        // A board pixel near the image centre and the board point it sees.
        let pl = Vector2::new(160.0, 120.0);
        assert_eq!(base.mask.get_pixel(160, 120).0[0], 255, "the board covers the image centre");
        let z_board = base.depth.get_pixel(160, 120).0[0] as f64;
        let ray = phys.left.backproject(pl).unwrap();
        let at_z = |z: f64| ray.at((z - ray.origin.z) / ray.dir.z);
        let bubble_c = at_z(z_board - 0.15);
        let board_p = at_z(z_board);
        s.extra_bubbles = vec![Bubble {
            centre_m: bubble_c.into(),
            radius_m: 4e-3,
            velocity_m_s: [0.0; 3],
            near: false,
        }];
        let with = render_scene(&rig(), &s).unwrap();
        let to_right = |p: &Vector3<f64>| {
            phys.right.project(&right_from_left.transform_point(&(*p).into()).coords).unwrap()
        };
        let (pr, qr) = (to_right(&bubble_c), to_right(&board_p));
        assert!(
            (pr - qr).norm() > 6.0 && pr.x < qr.x,
            "bubble at {pr:?}, board point at {qr:?} in the right view"
        );
        let diff = |a: &RgbImage, b: &RgbImage, p: Vector2<f64>| {
            let (cx, cy) = (p.x.round() as u32, p.y.round() as u32);
            let mut acc = 0.0;
            for y in cy - 1..=cy + 1 {
                for x in cx - 1..=cx + 1 {
                    let (pa, pb) = (a.get_pixel(x, y).0, b.get_pixel(x, y).0);
                    acc += (0..3).map(|k| (pa[k] as f64 - pb[k] as f64).abs()).sum::<f64>() / 27.0;
                }
            }
            acc
        };
        let alpha = |img: &GrayImage, p: Vector2<f64>| {
            img.get_pixel(p.x.round() as u32, p.y.round() as u32).0[0]
        };
        assert!(
            alpha(&with.bubble_alpha, pl) >= 128 && diff(&with.left, &base.left, pl) > 4.0,
            "left view: the bubble hides the board pixel"
        );
        assert!(
            alpha(&with.bubble_alpha_right, pr) >= 128 && diff(&with.right, &base.right, pr) > 4.0,
            "right view: the bubble at its own projection"
        );
        assert!(
            alpha(&with.bubble_alpha_right, qr) == 0 && diff(&with.right, &base.right, qr) < 2.0,
            "right view: the board point behind the bubble stays visible"
        );
        // Ground truth ignores bubbles.
        assert_eq!(with.disparity.unwrap().as_raw(), base.disparity.unwrap().as_raw());
    }

    #[test]
    fn far_bubbles_are_sharp_with_bright_rims_in_both_views() {
        // Property: far bubbles (near the target) of radius >= 1.2 mm (about 1 px) change pixels
        // at their exact projections in both views of a 320x240 render (max |diff| of green over
        // 3x3 > 4 grey levels for >= 60 % of them).
        let s = SceneSpec {
            supersample: 2,
            ..spec(SceneKind::Board, PatternKind::None, BubblePreset::LittleFar, (320, 240))
        };
        let with = render_scene(&rig(), &s).unwrap();
        let without =
            render_scene(&rig(), &SceneSpec { bubbles: BubblePreset::None, ..s.clone() }).unwrap();
        let phys = with.rig.physical.unwrap();
        let right_from_left = phys.left_from_right.inverse();
        let peak = |a: &RgbImage, b: &RgbImage, p: Vector2<f64>| {
            let mut m: f64 = 0.0;
            for y in p.y.round() as u32 - 1..=p.y.round() as u32 + 1 {
                for x in p.x.round() as u32 - 1..=p.x.round() as u32 + 1 {
                    let (pa, pb) = (a.get_pixel(x, y).0, b.get_pixel(x, y).0);
                    m = m.max((pa[1] as f64 - pb[1] as f64).abs());
                }
            }
            m
        };
        let (mut tested, mut passed) = (0, 0);
        for b in &with.bubbles {
            let c = Vector3::from(b.centre_m);
            let (Some(pl), Some(pr)) = (
                phys.left.project(&c),
                phys.right.project(&right_from_left.transform_point(&c.into()).coords),
            ) else {
                continue;
            };
            let ok = |p: &Vector2<f64>| p.x > 3.0 && p.y > 3.0 && p.x < 316.0 && p.y < 236.0;
            if !ok(&pl) || !ok(&pr) || b.radius_m < 1.2e-3 {
                continue;
            }
            tested += 1;
            if peak(&with.left, &without.left, pl) > 4.0
                && peak(&with.right, &without.right, pr) > 4.0
            {
                passed += 1;
            }
        }
        assert!(tested >= 10 && passed as f64 >= 0.6 * tested as f64, "{passed}/{tested}");
    }
}
