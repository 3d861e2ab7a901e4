//! Built-in rigs: the two set-ups of the paper, with realistic parts, for simulation, analysis
//! and tests.
//!
//! - `housing`: the practical system. Two 1280×1024 cameras (65° horizontal field of view in air)
//!   10 cm apart with parallel optical axes, each lens 5 mm behind a 10 mm acrylic port, looking
//!   into sea water (35 PSU, 15 °C, 550 nm); a 1024×768 pattern projector (50° in air) between
//!   them behind the same kind of port.
//! - `tank`: the evaluation system. The same cameras and projector in air, 50 mm in front of the
//!   10 mm soda-lime glass wall of a tank of fresh water (20 °C, 550 nm).
//!
//! Working range of both: 0.4–0.8 m. The same rigs are shipped as files under
//! `crates/uw-core/data/rigs/{housing,tank}.json`; a test checks that the files are exactly what
//! [`builtin_rig`] returns (regenerate them with `UW_WRITE_BUILTIN_RIGS=1 cargo test -p uw-core
//! --lib presets`).

use crate::camera::{Distortion, PinholeCamera};
use crate::error::{Error, Result};
use crate::refraction::{FlatPort, Housing, N_ACRYLIC, N_SODA_LIME_GLASS, water_index};
use crate::rig::{PhysicalRig, ProjectorMount, Rig};
use nalgebra::{Isometry3, Vector3};

/// Names accepted by [`builtin_rig`].
pub const BUILTIN_RIGS: [&str; 2] = ["housing", "tank"];

/// Working range (metres, along the left optical axis) the built-in rigs are designed for.
pub const BUILTIN_WORKING_RANGE_M: (f64, f64) = (0.4, 0.8);

/// Stereo baseline of the built-in rigs, metres.
pub const BUILTIN_BASELINE_M: f64 = 0.10;

/// A 1280×1024 machine-vision camera with a 65° (horizontal, in air) lens and mild barrel
/// distortion, as calibrated in air.
pub fn builtin_camera() -> PinholeCamera {
    let mut cam = PinholeCamera::from_hfov(1280, 1024, 65.0);
    cam.distortion = Distortion { k1: -0.08, k2: 0.03, p1: 0.0, p2: 0.0, k3: 0.0 };
    cam
}

/// A 1024×768 pattern projector with a 50° (horizontal, in air) lens; its "image" is the pattern.
pub fn builtin_projector() -> PinholeCamera {
    PinholeCamera::from_hfov(1024, 768, 50.0)
}

/// A built-in rig by name (see the module documentation): `housing` or `tank`.
pub fn builtin_rig(name: &str) -> Result<Rig> {
    let port = match name {
        "housing" => {
            FlatPort::perpendicular(0.005, 0.010, N_ACRYLIC, water_index(35.0, 15.0, 550.0)?)
        }
        "tank" => {
            FlatPort::perpendicular(0.050, 0.010, N_SODA_LIME_GLASS, water_index(0.0, 20.0, 550.0)?)
        }
        _ => {
            return Err(Error::invalid(
                "rig",
                format!(
                    "unknown built-in rig {name:?}; choose one of {BUILTIN_RIGS:?} or give a rig JSON path"
                ),
            ));
        }
    };
    let cam = Housing { camera: builtin_camera(), port: Some(port) };
    let projector = ProjectorMount {
        housing: Housing { camera: builtin_projector(), port: Some(port) },
        left_from_projector: Isometry3::translation(BUILTIN_BASELINE_M / 2.0, 0.0, 0.0),
    };
    let mut rig = Rig::new(name);
    rig.physical = Some(PhysicalRig {
        left: cam,
        right: cam,
        left_from_right: Isometry3::from_parts(
            Vector3::new(BUILTIN_BASELINE_M, 0.0, 0.0).into(),
            Default::default(),
        ),
        projector: Some(projector),
    });
    Ok(rig)
}

/// A rig from a built-in name or, if it is not one, from a rig JSON file at that path.
pub fn rig_from_name_or_path(name_or_path: &str) -> Result<Rig> {
    if BUILTIN_RIGS.contains(&name_or_path) {
        builtin_rig(name_or_path)
    } else if std::path::Path::new(name_or_path).exists() {
        Rig::load(name_or_path)
    } else {
        Err(Error::invalid(
            "rig",
            format!(
                "{name_or_path:?} is neither a built-in rig ({BUILTIN_RIGS:?}) nor an existing file"
            ),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::CameraModel;
    use nalgebra::Vector2;

    /// The shipped JSON files are byte-identical to the serialised built-in rigs (so code and
    /// files cannot drift); with `UW_WRITE_BUILTIN_RIGS=1` this test (re)writes them instead.
    #[test]
    fn builtin_rig_files_match_code() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/rigs");
        for name in BUILTIN_RIGS {
            let rig = builtin_rig(name).unwrap();
            rig.validate().unwrap();
            let text = serde_json::to_string_pretty(&rig).unwrap() + "\n";
            let path = dir.join(format!("{name}.json"));
            if std::env::var_os("UW_WRITE_BUILTIN_RIGS").is_some() {
                std::fs::create_dir_all(&dir).unwrap();
                std::fs::write(&path, &text).unwrap();
            }
            let on_disk = std::fs::read_to_string(&path).unwrap();
            assert_eq!(
                on_disk,
                text,
                "{} differs from builtin_rig({name:?}); regenerate it",
                path.display()
            );
            assert_eq!(Rig::load(&path).unwrap(), rig);
        }
    }

    /// The projector helpers are inverse to each other: the pattern pixel lighting a point on
    /// the ray of pattern pixel q is q again (1e-6 px), for the whole pattern at 0.4..0.8 m.
    #[test]
    fn projector_ray_and_pattern_pixel_round_trip() {
        let pr = builtin_rig("housing").unwrap().physical.unwrap().projector.unwrap();
        for (i, q) in
            [(0.0, 0.0), (1023.0, 767.0), (511.5, 383.5), (100.0, 700.0)].into_iter().enumerate()
        {
            let q = Vector2::new(q.0, q.1);
            let ray = pr.ray_in_left(q).unwrap();
            let depth = 0.4 + 0.1 * i as f64;
            let p = ray.at((depth - ray.origin.z) / ray.dir.z);
            let back = pr.pattern_pixel(&p).unwrap();
            assert!((back - q).norm() < 1e-6, "{back:?} vs {q:?}");
        }
    }

    /// Both rigs see a point at 0.6 m in front of the rig centre in both cameras and the projector
    /// (the working range is covered), and unknown names give an error naming the choices.
    #[test]
    fn builtin_rigs_cover_the_working_range() {
        for name in BUILTIN_RIGS {
            let phys = builtin_rig(name).unwrap().physical.unwrap();
            for depth in [BUILTIN_WORKING_RANGE_M.0, BUILTIN_WORKING_RANGE_M.1] {
                let p = Vector3::new(BUILTIN_BASELINE_M / 2.0, 0.0, depth);
                let inside = |h: &Housing, q: Vector3<f64>| {
                    let px: Vector2<f64> = h.project(&q).unwrap();
                    px.x >= 0.0
                        && px.y >= 0.0
                        && px.x < h.camera.width as f64
                        && px.y < h.camera.height as f64
                };
                assert!(inside(&phys.left, p));
                assert!(inside(
                    &phys.right,
                    phys.left_from_right.inverse_transform_point(&p.into()).coords
                ));
                let pr = phys.projector.unwrap();
                assert!(inside(
                    &pr.housing,
                    pr.left_from_projector.inverse_transform_point(&p.into()).coords
                ));
            }
        }
        let err = builtin_rig("pool").unwrap_err().to_string();
        assert!(err.contains("housing") && err.contains("tank"), "{err}");
    }
}
