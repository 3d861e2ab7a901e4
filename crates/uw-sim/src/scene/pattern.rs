//! The projector's static patterns (wave grid, dots) and the caustics of the ambient light.

use super::spec::PatternKind;
use crate::objects::{fbm, hash, smoothstep};
use image::{GrayImage, Luma};
use nalgebra::{Vector2, Vector3};
use uw_core::camera::CameraModel;
use uw_core::rig::ProjectorMount;

/// The projector pattern at pattern pixel `q` of a projector `w` pixels wide, in `[0, 1]`.
/// Pattern geometry is defined on a 1024-pixel-wide reference so any projector size shows the
/// same pattern.
pub fn pattern_value(kind: PatternKind, q: Vector2<f64>, w: u32, h: u32, seed: u64) -> f64 {
    if q.x < -0.5 || q.y < -0.5 || q.x > w as f64 - 0.5 || q.y > h as f64 - 0.5 {
        return 0.0;
    }
    let s = 1024.0 / w as f64;
    let (u, v) = ((q.x + 0.5) * s, (q.y + 0.5) * s);
    match kind {
        PatternKind::None => 0.0,
        PatternKind::Wave => {
            let line = |c: f64, period: f64| {
                let d = (c.rem_euclid(period) - period / 2.0).abs();
                (-0.5 * (d / 1.6).powi(2)).exp()
            };
            let tau = std::f64::consts::TAU;
            let vert = line(u + 4.0 * (tau * v / 40.0).sin() - 9.0, 18.0);
            let horz = line(v + 4.0 * (tau * u / 34.0).sin() - 7.5, 15.0);
            vert.max(horz)
        }
        PatternKind::Dots => {
            let cell = 8.0;
            let (ci, cj) = ((u / cell).floor(), (v / cell).floor());
            let hsh = hash(
                seed ^ hash(
                    (ci as i64 as u64).wrapping_mul(0x9E37_79B9)
                        ^ (cj as i64 as u64).wrapping_mul(0x85EB_CA6B),
                ),
            );
            if hsh & 1 == 0 {
                return 0.0;
            }
            let jx = ((hsh >> 8) & 0xFFFF) as f64 / 65535.0 - 0.5;
            let jy = ((hsh >> 24) & 0xFFFF) as f64 / 65535.0 - 0.5;
            let (dx, dy) = (u - (ci + 0.5 + 0.3 * jx) * cell, v - (cj + 0.5 + 0.3 * jy) * cell);
            1.0 - smoothstep(1.8, 2.6, (dx * dx + dy * dy).sqrt())
        }
    }
}

/// The seeded caustic factor (mean about 1) at a point: bright lines where two noise fields cross.
pub(super) fn caustic(p: &Vector3<f64>, strength: f64, seed: u64) -> f64 {
    if strength <= 0.0 {
        return 1.0;
    }
    let q = Vector3::new(p.x * 14.0, p.z * 14.0, 0.37);
    let a = fbm(&q, seed ^ 0xCA05, 2);
    let b = fbm(&Vector3::new(q.y + 3.1, -q.x + 1.7, 0.71), seed ^ 0x71C5, 2);
    let r = (1.0 - 6.0 * (a - b).abs()).max(0.0).powi(3);
    1.0 + strength * (2.5 * r - 0.35)
}

/// The pattern of `kind` at the projector's pixel centres, 8 bits (1x1 black without a
/// projector).
pub(super) fn pattern_image(
    projector: Option<&ProjectorMount>,
    kind: PatternKind,
    seed: u64,
) -> GrayImage {
    match projector {
        Some(pm) => {
            let (pw, ph) = pm.housing.image_size();
            GrayImage::from_fn(pw, ph, |x, y| {
                Luma([
                    (255.0 * pattern_value(kind, Vector2::new(x as f64, y as f64), pw, ph, seed))
                        .round() as u8,
                ])
            })
        }
        None => GrayImage::new(1, 1),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::test_support::{rig, spec};
    use crate::scene::{BubblePreset, SceneKind, render_scene};

    #[test]
    fn pattern_off_equals_clean_and_pattern_on_adds_energy_on_the_target() {
        // Property: with the projector off and no bubbles the image equals the clean texture
        // byte for byte; with the wave grid the mean |image − clean| on the target is > 3 grey
        // levels and > 5x that off the target (the pattern only lights surfaces).
        let off = render_scene(
            &rig(),
            &spec(SceneKind::Board, PatternKind::None, BubblePreset::None, (160, 120)),
        )
        .unwrap();
        assert_eq!(off.left.as_raw(), off.clean_left.as_raw());
        assert_eq!(off.right.as_raw(), off.clean_right.as_raw());
        let on = render_scene(
            &rig(),
            &spec(SceneKind::Board, PatternKind::Wave, BubblePreset::None, (160, 120)),
        )
        .unwrap();
        assert_eq!(on.clean_left.as_raw(), off.clean_left.as_raw());
        let (mut on_t, mut n_t, mut on_b, mut n_b) = (0.0, 0, 0.0, 0);
        for (i, m) in on.mask.pixels().enumerate() {
            let diff: f64 = (0..3)
                .map(|k| {
                    (on.left.as_raw()[3 * i + k] as f64 - on.clean_left.as_raw()[3 * i + k] as f64)
                        .abs()
                })
                .sum::<f64>()
                / 3.0;
            if m.0[0] == 255 {
                on_t += diff;
                n_t += 1;
            } else {
                on_b += diff;
                n_b += 1;
            }
        }
        let (mt, mb) = (on_t / n_t as f64, on_b / n_b.max(1) as f64);
        assert!(mt > 3.0 && mt > 5.0 * mb, "pattern energy on target {mt}, off target {mb}");
    }
}
