//! Sequences: a fish swimming through the view, rendered frame by frame with the scene simulator
//! ([`crate::scene::render_scene_with`]), as two free-running cameras would record it.
//!
//! # Motion (left camera frame, metres, seconds)
//!
//! At time `t` the fish's centre swims along a slow loop in front of the rig,
//!
//! ```text
//! x(t) = b/2 + A_x sin(2π t / T),   y(t) = A_y sin(4π t / T),   z(t) = depth + A_z sin(2π t / T + π/2)
//! ```
//!
//! (`b` the baseline, `T` the loop period), and turns: its yaw about the camera's `y` axis is
//! `yaw0 + A_yaw cos(2π t / T)`, so it heads one way across the view, turns, and heads back. The
//! body bends in a travelling wave (carangiform swimming): a vertex at normalised body position
//! `s` (0 at the nose, 1 at the tail fork) moves sideways (the object's `z`, the flattened axis)
//! by
//!
//! ```text
//! dz(s, t) = A_tail s² sin(2π (s / λ − f t))
//! ```
//!
//! with wavelength `λ` in body lengths and beat frequency `f`. The projected pattern is on; the
//! texture moves with the body (it is solid in the object frame).
//!
//! # Cameras
//!
//! Frame `i` is exposed at `t_i = i / fps` (both views render the same instant). Each camera
//! stamps its frame with its own clock error: `stamp = start + t_i + e`, `e ~ N(0, jitter)`,
//! clamped to ±3 jitter. With probability `drop_probability` one camera (chosen at random) drops
//! the frame. Everything is seeded: the same spec gives the same frames, stamps and drops.
//!
//! # Ground truth (per frame)
//!
//! The render's disparity (rectified left frame), masks, mesh (left camera frame) and the fish's
//! pose ([`SequenceFrame::left_from_fish`]) and wave phase.

use crate::scene::{
    BubblePreset, ObjectOverride, SceneKind, SceneRender, SceneSpec, render_scene_with,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use uw_core::error::{Error, Result, ensure_finite, ensure_positive};
use uw_core::mesh::TriMesh;
use uw_core::rig::Rig;
use uw_core::rng::Rng;

/// Nanoseconds since the Unix epoch of frame 0's nominal time (2026-01-01T00:00:00Z): stamps look
/// like a real recording's in viewers.
pub const DEFAULT_START_NS: u64 = 1_767_225_600_000_000_000;

/// Fish length of [`crate::scene`]'s model, metres.
const FISH_LENGTH_M: f64 = 0.30;

/// Everything that defines a sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceSpec {
    /// The per-frame scene: size, pattern, water, sensor, seed. Its `scene` must be `fish`; its
    /// `depth_m` is the centre of the swimming loop.
    pub scene: SceneSpec,
    /// Frames.
    pub frames: usize,
    /// Frames per second.
    pub fps: f64,
    /// Loop period `T`, seconds.
    pub loop_s: f64,
    /// Loop half-extents `(A_x, A_y, A_z)`, metres.
    pub loop_m: [f64; 3],
    /// Mean yaw and yaw swing (degrees).
    pub yaw_deg: (f64, f64),
    /// Tail-beat amplitude `A_tail`, metres.
    pub tail_amplitude_m: f64,
    /// Body wavelength `λ`, body lengths.
    pub wavelength: f64,
    /// Tail-beat frequency `f`, Hz.
    pub beat_hz: f64,
    /// Bubbles (rising through the view, re-seeded at the bottom).
    pub bubbles: BubblePreset,
    /// Standard deviation of each camera's timestamp error, seconds.
    pub jitter_s: f64,
    /// Probability that one of the cameras drops a frame.
    pub drop_probability: f64,
    /// Stamp of frame 0's nominal time, ns since the Unix epoch.
    pub start_ns: u64,
}

impl SequenceSpec {
    /// A fish sequence with the defaults of `uw-recon synth sequence`: 30 fps, a 12 s loop,
    /// ±0.08 m across, ±0.02 m up, ±0.05 m in depth, yaw 20° ± 30°, tail ±25 mm at 2 Hz, 1 ms
    /// jitter, 2 % dropped frames, no bubbles.
    pub fn fish(scene: SceneSpec, frames: usize) -> Self {
        SequenceSpec {
            scene,
            frames,
            fps: 30.0,
            loop_s: 12.0,
            loop_m: [0.08, 0.02, 0.05],
            yaw_deg: (20.0, 30.0),
            tail_amplitude_m: 0.025,
            wavelength: 0.9,
            beat_hz: 2.0,
            bubbles: BubblePreset::None,
            jitter_s: 1e-3,
            drop_probability: 0.02,
            start_ns: DEFAULT_START_NS,
        }
    }

    /// Checks every field; errors name it.
    pub fn validate(&self) -> Result<()> {
        if self.scene.scene != SceneKind::Fish {
            return Err(Error::invalid(
                "scene",
                format!(
                    "sequences swim a fish; got {:?} (use --scene fish)",
                    self.scene.scene.name()
                ),
            ));
        }
        self.scene.validate()?;
        if !(1..=100_000).contains(&self.frames) {
            return Err(Error::invalid(
                "frames",
                format!("must be within 1..=100000, got {}", self.frames),
            ));
        }
        ensure_positive("fps", self.fps)?;
        if self.fps > 1000.0 {
            return Err(Error::invalid("fps", format!("{} is above 1000", self.fps)));
        }
        ensure_positive("loop_s", self.loop_s)?;
        ensure_positive("wavelength", self.wavelength)?;
        for (name, v) in [
            ("loop_m.x", self.loop_m[0]),
            ("loop_m.y", self.loop_m[1]),
            ("loop_m.z", self.loop_m[2]),
            ("tail_amplitude_m", self.tail_amplitude_m),
            ("beat_hz", self.beat_hz),
            ("jitter_s", self.jitter_s),
        ] {
            ensure_finite(name, v)?;
            if v < 0.0 {
                return Err(Error::invalid(name, format!("must be >= 0, got {v}")));
            }
        }
        ensure_finite("yaw_deg", self.yaw_deg.0 + self.yaw_deg.1)?;
        if self.jitter_s * 3.0 >= 0.5 / self.fps {
            return Err(Error::invalid(
                "jitter_s",
                format!(
                    "{} s: three jitters must stay below half a frame period ({:.4} s) or frames change order",
                    self.jitter_s,
                    0.5 / self.fps
                ),
            ));
        }
        if !(0.0..=0.5).contains(&self.drop_probability) {
            return Err(Error::invalid(
                "drop_probability",
                format!("must be within 0..0.5, got {}", self.drop_probability),
            ));
        }
        if self.scene.depth_m - self.loop_m[2] < 0.2 {
            return Err(Error::invalid(
                "loop_m.z",
                "the loop comes nearer than 0.2 m to the cameras",
            ));
        }
        Ok(())
    }

    /// Nominal time of frame `i`, seconds after frame 0.
    pub fn time_s(&self, i: usize) -> f64 {
        i as f64 / self.fps
    }

    /// The fish's pose in the left camera frame at time `t`.
    pub fn left_from_fish(&self, t: f64, baseline_m: f64) -> Isometry3<f64> {
        let w = std::f64::consts::TAU / self.loop_s;
        let [ax, ay, az] = self.loop_m;
        let c = Vector3::new(
            baseline_m / 2.0 + ax * (w * t).sin(),
            ay * (2.0 * w * t).sin(),
            self.scene.depth_m + az * (w * t).cos(),
        );
        let yaw = (self.yaw_deg.0 + self.yaw_deg.1 * (w * t).cos()).to_radians();
        Isometry3::from_parts(
            Translation3::from(c),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw),
        )
    }

    /// The fish mesh (its own frame) bent by the body wave at time `t`.
    pub fn fish_at(&self, t: f64) -> TriMesh {
        let mut m = crate::scene::fish_mesh();
        let tau = std::f64::consts::TAU;
        for p in &mut m.positions {
            // Nose at x = +L/2, tail fork at about x = -L/2 - 0.07.
            let s = ((FISH_LENGTH_M / 2.0 - p.x) / FISH_LENGTH_M).max(0.0);
            p.z += self.tail_amplitude_m
                * s
                * s
                * (tau * (s / self.wavelength - self.beat_hz * t)).sin();
        }
        m
    }

    /// Camera timestamps and drops of every frame (deterministic for the seed).
    pub fn stamps(&self) -> Vec<FrameStamps> {
        let mut rng = Rng::fork(self.scene.seed, 0x57A3);
        let period_ns = 1e9 / self.fps;
        (0..self.frames)
            .map(|i| {
                // Integer nanoseconds: an epoch stamp (~1.8e18 ns) in f64 is only good to 256 ns.
                let nominal = self.start_ns + (i as f64 * period_ns).round() as u64;
                let mut err = || {
                    (rng.normal() * self.jitter_s).clamp(-3.0 * self.jitter_s, 3.0 * self.jitter_s)
                        * 1e9
                };
                let (el, er) = (err(), err());
                let drop = rng.uniform() < self.drop_probability;
                let right_drops = rng.uniform() < 0.5;
                FrameStamps {
                    left_ns: (!drop || right_drops)
                        .then_some(nominal.saturating_add_signed(el.round() as i64)),
                    right_ns: (!drop || !right_drops)
                        .then_some(nominal.saturating_add_signed(er.round() as i64)),
                }
            })
            .collect()
    }

    /// The bubbles of frame `i`: seeded positions rising at about 0.15 m/s, wrapping from the
    /// top of a box in front of the rig back to its bottom.
    fn bubbles_at(&self, t: f64, baseline_m: f64) -> Vec<crate::scene::Bubble> {
        let (count, near) = match self.bubbles {
            BubblePreset::None => return Vec::new(),
            BubblePreset::LittleNear => (12, true),
            BubblePreset::LittleFar => (40, false),
            BubblePreset::MuchNear => (60, true),
            BubblePreset::MuchFar => (250, false),
        };
        let mut rng = Rng::fork(self.scene.seed, 0xB0B5);
        let d = self.scene.depth_m;
        (0..count)
            .map(|_| {
                let z = if near { rng.range(0.08, 0.20) } else { rng.range(d - 0.14, d - 0.04) };
                // Half-height of the view at depth z (65° hfov, 4:3 at most), plus a margin.
                let half = 0.45 * z;
                let x = baseline_m / 2.0 + rng.range(-1.2, 1.2) * half;
                let y0 = rng.range(-half, half);
                let speed = rng.range(0.10, 0.20);
                let radius = (1.4e-3 * (0.4 * rng.normal()).exp()).clamp(0.4e-3, 5e-3);
                // Rise (towards -y), wrapping within [-half, half].
                let y = (y0 + half - speed * t).rem_euclid(2.0 * half) - half;
                crate::scene::Bubble {
                    centre_m: [x, y, z],
                    radius_m: radius,
                    velocity_m_s: [0.0, -speed, 0.0],
                    near,
                }
            })
            .collect()
    }

    /// Renders frame `i` (both views at its nominal time) with its ground truth.
    pub fn render_frame(&self, rig: &Rig, i: usize) -> Result<SequenceFrame> {
        let baseline =
            rig.physical.as_ref().map_or(0.1, |p| p.left_from_right.translation.vector.norm());
        let t = self.time_s(i);
        let left_from_fish = self.left_from_fish(t, baseline);
        let object = ObjectOverride {
            mesh: self.fish_at(t),
            left_from_object: left_from_fish,
            bubbles: Some(self.bubbles_at(t, baseline)),
        };
        // The calibration is fitted at the loop's centre depth for every frame (one rig).
        let mut spec = self.scene.clone();
        spec.calib_depth_m = Some(spec.calib_depth_m.unwrap_or(spec.depth_m));
        let render = render_scene_with(rig, &spec, Some(&object))?;
        let phase = self.beat_hz * t;
        Ok(SequenceFrame {
            index: i,
            time_s: t,
            left_from_fish,
            wave_phase: phase - phase.floor(),
            render,
        })
    }
}

/// The two cameras' stamps of one frame (`None`: that camera dropped it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameStamps {
    /// Left camera stamp, ns since the Unix epoch.
    pub left_ns: Option<u64>,
    /// Right camera stamp.
    pub right_ns: Option<u64>,
}

/// One rendered frame of a sequence with its ground truth.
#[derive(Debug, Clone)]
pub struct SequenceFrame {
    /// Frame index.
    pub index: usize,
    /// Nominal time after frame 0, seconds.
    pub time_s: f64,
    /// Pose of the fish (its mesh frame) in the left camera frame.
    pub left_from_fish: Isometry3<f64>,
    /// Phase of the tail beat in `[0, 1)`.
    pub wave_phase: f64,
    /// The render: images, masks, disparity, mesh (left camera frame), rig.
    pub render: SceneRender,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::PatternKind;
    use uw_core::presets::builtin_rig;

    fn spec(frames: usize) -> SequenceSpec {
        let mut s = SceneSpec::new(SceneKind::Fish, 0.6);
        s.size = Some((96, 72));
        s.supersample = 1;
        s.pattern = PatternKind::Wave;
        s.seed = 3;
        SequenceSpec::fish(s, frames)
    }

    /// The fish moves and bends between frames (centroid shift > 5 mm over 10 frames at 30 fps,
    /// tail moves more than the head), stays in front of the rig, and the stamps are ordered per
    /// camera, within 3 jitters of the nominal time, with about `drop_probability` drops.
    #[test]
    fn fish_swims_bends_and_stamps_jitter_and_drop() {
        let mut s = spec(3000);
        s.drop_probability = 0.05;
        s.validate().unwrap();
        let (a, b) = (s.left_from_fish(0.0, 0.1), s.left_from_fish(10.0 / 30.0, 0.1));
        assert!((a.translation.vector - b.translation.vector).norm() > 5e-3);
        let (m0, m1) = (s.fish_at(0.0), s.fish_at(0.125));
        let moved = |pick: &dyn Fn(f64) -> bool| {
            m0.positions
                .iter()
                .zip(&m1.positions)
                .filter(|(p, _)| pick(p.x))
                .map(|(p, q)| (p - q).norm())
                .fold(0.0, f64::max)
        };
        let (tail, head) = (moved(&|x| x < -0.12), moved(&|x| x > 0.12));
        assert!(tail > 0.01 && tail > 5.0 * head, "tail {tail} head {head}");
        let st = s.stamps();
        let period = 1e9 / s.fps;
        let mut drops = 0;
        let (mut last_l, mut last_r) = (0u64, 0u64);
        for (i, f) in st.iter().enumerate() {
            let nominal = (s.start_ns + (i as f64 * period).round() as u64) as i64;
            assert!(f.left_ns.is_some() || f.right_ns.is_some(), "both cameras dropped frame {i}");
            drops += (f.left_ns.is_none() || f.right_ns.is_none()) as usize;
            for (st, last) in [(f.left_ns, &mut last_l), (f.right_ns, &mut last_r)] {
                if let Some(v) = st {
                    assert!(
                        ((v as i64 - nominal) as f64).abs() <= 3.0 * s.jitter_s * 1e9 + 1.0,
                        "frame {i}: {v} vs {nominal}"
                    );
                    assert!(v > *last);
                    *last = v;
                }
            }
        }
        let rate = drops as f64 / st.len() as f64;
        assert!((0.035..0.065).contains(&rate), "drop rate {rate}");
        assert_eq!(st, s.stamps(), "stamps are deterministic");
    }

    /// A rendered frame sees the fish (mask covers > 3 % of the 96x72 image; measured 4.2 % at
    /// frame 2), its ground-truth mesh is
    /// the bent fish at the frame's pose, and the same frame renders the same bytes twice.
    #[test]
    fn frames_render_with_truth_and_are_deterministic() {
        let s = spec(4);
        let rig = builtin_rig("housing").unwrap();
        let f = s.render_frame(&rig, 2).unwrap();
        let on = f.render.mask.pixels().filter(|p| p.0[0] > 0).count() as f64 / (96.0 * 72.0);
        assert!(on > 0.03, "mask coverage {on}");
        let expect: Vec<_> = s
            .fish_at(f.time_s)
            .positions
            .iter()
            .map(|p| f.left_from_fish.transform_point(&(*p).into()).coords)
            .collect();
        let err = expect
            .iter()
            .zip(&f.render.mesh.positions)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        assert!(err < 1e-12, "truth mesh off by {err} m");
        let g = s.render_frame(&rig, 2).unwrap();
        assert_eq!(f.render.left, g.render.left);
        let h = s.render_frame(&rig, 3).unwrap();
        assert_ne!(f.render.left, h.render.left, "the fish moves between frames");
    }

    /// Bad specs are refused with the field's name.
    #[test]
    fn bad_specs_name_the_field() {
        let mut s = spec(10);
        s.jitter_s = 0.01;
        assert!(s.validate().unwrap_err().to_string().contains("jitter_s"));
        let mut s = spec(0);
        assert!(s.validate().unwrap_err().to_string().contains("frames"));
        s = spec(10);
        s.scene.scene = SceneKind::Board;
        assert!(s.validate().unwrap_err().to_string().contains("fish"));
        s = spec(10);
        s.fps = f64::NAN;
        assert!(s.validate().unwrap_err().to_string().contains("fps"));
    }
}
