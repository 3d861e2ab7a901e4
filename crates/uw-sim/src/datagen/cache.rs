//! Stereo training scenes rendered once and kept on disk ([`StereoSet::render_cached`]).
//!
//! A cache folder holds the scenes of one set of render settings: `key.json` (the
//! [`RandomSceneConfig`], the rig, the grey normalisation and the format version) and one
//! `<seed>.scene` file per rendered seed. A folder whose `key.json` names other settings is
//! refused, so a cache can never hand out scenes of another configuration; callers name the
//! folder after a digest of the same key (`python/uwcore/train/stereo.py` does). Missing seeds
//! are rendered in small groups and written as soon as each group is done (to a temporary name,
//! then renamed), so an interrupted render keeps what it finished and the next call renders
//! only the rest. A loaded scene is bit-identical to a rendered one (the arrays are stored as
//! they are), so a run that renders and a run that loads train on the same numbers.
//!
//! # `<seed>.scene`
//! Little-endian: the magic `UWSCENE1`, `u32` width, height and length of the scene's JSON
//! spec, the spec, then `left`, `right`, `disparity`, `vertical_offset` (`f32` each, `W·H`),
//! `mask`, `nonocc`, `bubble_alpha` (`u8`, `W·H`), the left and right RGB (`u8`, `3·W·H`).

use std::path::{Path, PathBuf};

use image::RgbImage;
use serde_json::json;
use uw_core::error::{Error, Result};
use uw_core::rig::Rig;

use super::{Normalize, Split, StereoScene, StereoSet, render_stereo_scenes};
use crate::random::RandomSceneConfig;

const MAGIC: &[u8; 8] = b"UWSCENE1";
/// Bumped when the file layout or what a scene holds changes.
const FORMAT: u32 = 1;
/// Seeds rendered (in parallel) between two writes.
const GROUP: usize = 8;

/// What [`StereoSet::render_cached`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CacheStats {
    /// Scenes read from the folder.
    pub loaded: usize,
    /// Scenes rendered (and written) by this call.
    pub rendered: usize,
}

fn io(path: &Path, source: std::io::Error) -> Error {
    Error::Io { path: path.to_path_buf(), source }
}

fn format_error(path: &Path, reason: impl Into<String>) -> Error {
    Error::Format {
        path: path.to_path_buf(),
        reason: format!("{}; delete the file to render the scene again", reason.into()),
    }
}

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    std::fs::write(&tmp, bytes).map_err(|e| io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| io(path, e))
}

fn cache_key(
    rig: &Rig,
    cfg: &RandomSceneConfig,
    normalize: Normalize,
) -> Result<serde_json::Value> {
    let to = |v: serde_json::Result<serde_json::Value>| {
        v.map_err(|e| Error::invalid("the render cache key", format!("cannot be serialised: {e}")))
    };
    Ok(json!({
        "format": FORMAT,
        "config": to(serde_json::to_value(cfg))?,
        "rig": to(serde_json::to_value(rig))?,
        "normalize": to(serde_json::to_value(normalize))?,
    }))
}

/// Creates `dir` with its `key.json`, or checks that an existing one holds the same key.
fn open_folder(dir: &Path, key: &serde_json::Value) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let path = dir.join("key.json");
    match std::fs::read(&path) {
        Ok(bytes) => {
            let old: serde_json::Value = serde_json::from_slice(&bytes)
                .map_err(|e| Error::Format { path: path.clone(), reason: e.to_string() })?;
            if &old != key {
                return Err(Error::invalid(
                    "cache",
                    format!(
                        "{} holds scenes rendered with other settings (see its key.json); use another folder for these settings",
                        dir.display()
                    ),
                ));
            }
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            let text = serde_json::to_vec_pretty(key).expect("a JSON value serialises");
            write_atomic(&path, &text)
        }
        Err(e) => Err(io(&path, e)),
    }
}

fn scene_path(dir: &Path, seed: u64) -> PathBuf {
    dir.join(format!("{seed}.scene"))
}

fn encode(s: &StereoScene) -> Vec<u8> {
    let spec = serde_json::to_vec(&s.spec).expect("a scene spec serialises");
    let n = s.width * s.height;
    let mut out = Vec::with_capacity(20 + spec.len() + n * (16 + 3 + 6));
    out.extend_from_slice(MAGIC);
    for v in [s.width, s.height, spec.len()] {
        out.extend_from_slice(&(v as u32).to_le_bytes());
    }
    out.extend_from_slice(&spec);
    for plane in [&s.left, &s.right, &s.disparity, &s.vertical_offset] {
        for v in plane.iter() {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    for plane in [&s.mask, &s.nonocc, &s.bubble_alpha] {
        out.extend_from_slice(plane);
    }
    out.extend_from_slice(s.left_rgb.as_raw());
    out.extend_from_slice(s.right_rgb.as_raw());
    out
}

/// Reads the fields of a `.scene` file in order, failing with the file's name.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
    path: &'a Path,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8]> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.bytes.len()).ok_or_else(|| {
            format_error(
                self.path,
                format!("truncated: {what} needs {n} bytes at offset {}", self.at),
            )
        })?;
        let s = &self.bytes[self.at..end];
        self.at = end;
        Ok(s)
    }

    fn u32(&mut self, what: &str) -> Result<usize> {
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
    }

    fn f32s(&mut self, n: usize, what: &str) -> Result<Vec<f32>> {
        let b = self.take(4 * n, what)?;
        Ok(b.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
    }
}

fn decode(bytes: &[u8], path: &Path, seed: u64) -> Result<StereoScene> {
    let mut r = Reader { bytes, at: 0, path };
    if r.take(8, "magic")? != MAGIC {
        return Err(format_error(path, "not a uw scene file (magic UWSCENE1)"));
    }
    let (w, h, spec_len) = (r.u32("width")?, r.u32("height")?, r.u32("spec length")?);
    if w == 0 || h == 0 || w > 1 << 15 || h > 1 << 15 {
        return Err(format_error(path, format!("image size {w}x{h}")));
    }
    let spec = serde_json::from_slice(r.take(spec_len, "spec")?)
        .map_err(|e| format_error(path, format!("scene spec: {e}")))?;
    let n = w * h;
    let left = r.f32s(n, "left")?;
    let right = r.f32s(n, "right")?;
    let disparity = r.f32s(n, "disparity")?;
    let vertical_offset = r.f32s(n, "vertical offset")?;
    let mask = r.take(n, "mask")?.to_vec();
    let nonocc = r.take(n, "non-occlusion mask")?.to_vec();
    let bubble_alpha = r.take(n, "bubble coverage")?.to_vec();
    let rgb = |r: &mut Reader<'_>, what: &str| -> Result<RgbImage> {
        let v = r.take(3 * n, what)?.to_vec();
        Ok(RgbImage::from_raw(w as u32, h as u32, v).expect("3·W·H bytes"))
    };
    let left_rgb = rgb(&mut r, "left RGB")?;
    let right_rgb = rgb(&mut r, "right RGB")?;
    if r.at != bytes.len() {
        return Err(format_error(
            path,
            format!("{} bytes after the last field", bytes.len() - r.at),
        ));
    }
    let scene = StereoScene {
        seed,
        spec,
        width: w,
        height: h,
        left_rgb,
        right_rgb,
        left,
        right,
        disparity,
        vertical_offset,
        mask,
        nonocc,
        bubble_alpha,
    };
    if scene.spec.seed != seed {
        return Err(format_error(path, format!("holds seed {}, not {seed}", scene.spec.seed)));
    }
    Ok(scene)
}

impl StereoSet {
    /// As [`StereoSet::render`], with the scenes kept in the folder `dir` (see the module
    /// documentation of `datagen::cache`): seeds already there are read, the others rendered
    /// and written. Errors if `dir` holds scenes of other settings, or a damaged scene file
    /// (named, with the fix).
    pub fn render_cached(
        rig: &Rig,
        split: Split,
        seeds: &[u64],
        cfg: &RandomSceneConfig,
        normalize: Normalize,
        dir: &Path,
    ) -> Result<(StereoSet, CacheStats)> {
        cfg.validate()?;
        if seeds.is_empty() {
            return Err(Error::invalid("seeds", "no seeds given"));
        }
        for &s in seeds {
            split.check(s)?;
        }
        open_folder(dir, &cache_key(rig, cfg, normalize)?)?;
        let mut slots: Vec<Option<StereoScene>> = Vec::with_capacity(seeds.len());
        let mut missing = Vec::new();
        for (i, &seed) in seeds.iter().enumerate() {
            let path = scene_path(dir, seed);
            match std::fs::read(&path) {
                Ok(bytes) => slots.push(Some(decode(&bytes, &path, seed)?)),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                    slots.push(None);
                    missing.push(i);
                }
                Err(e) => return Err(io(&path, e)),
            }
        }
        let stats = CacheStats { loaded: seeds.len() - missing.len(), rendered: missing.len() };
        for group in missing.chunks(GROUP) {
            let group_seeds: Vec<u64> = group.iter().map(|&i| seeds[i]).collect();
            let scenes = render_stereo_scenes(rig, split, &group_seeds, cfg, normalize)?;
            for (&i, scene) in group.iter().zip(scenes) {
                write_atomic(&scene_path(dir, scene.seed), &encode(&scene))?;
                slots[i] = Some(scene);
            }
        }
        let scenes = slots.into_iter().map(|s| s.expect("every slot filled")).collect();
        Ok((StereoSet { split, normalize, scenes }, stats))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> RandomSceneConfig {
        RandomSceneConfig { size: (64, 48), supersample: 1, ..RandomSceneConfig::default() }
    }

    fn same(a: &StereoScene, b: &StereoScene) -> bool {
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        a.seed == b.seed
            && a.spec == b.spec
            && (a.width, a.height) == (b.width, b.height)
            && bits(&a.left) == bits(&b.left)
            && bits(&a.right) == bits(&b.right)
            && bits(&a.disparity) == bits(&b.disparity)
            && bits(&a.vertical_offset) == bits(&b.vertical_offset)
            && a.mask == b.mask
            && a.nonocc == b.nonocc
            && a.bubble_alpha == b.bubble_alpha
            && a.left_rgb == b.left_rgb
            && a.right_rgb == b.right_rgb
    }

    #[test]
    fn cached_scenes_are_the_rendered_ones_and_other_settings_are_refused() {
        // Properties: a first call renders every seed and a second reads them all back
        // bit-identical to a plain render; a partly filled folder renders only what is missing;
        // a folder of other settings and a damaged file are refused with the fix in the message.
        let dir = std::env::temp_dir().join(format!("uw-scene-cache-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let rig = uw_core::presets::builtin_rig("housing").unwrap();
        let cfg = tiny();
        let seeds = [1_000_003, 1_000_001];
        let plain = StereoSet::render(&rig, Split::Train, &seeds, &cfg, Normalize::Image).unwrap();
        let (a, s1) =
            StereoSet::render_cached(&rig, Split::Train, &seeds[..1], &cfg, Normalize::Image, &dir)
                .unwrap();
        assert_eq!(s1, CacheStats { loaded: 0, rendered: 1 });
        assert!(same(&a.scenes[0], &plain.scenes[0]));
        let (b, s2) =
            StereoSet::render_cached(&rig, Split::Train, &seeds, &cfg, Normalize::Image, &dir)
                .unwrap();
        assert_eq!(s2, CacheStats { loaded: 1, rendered: 1 });
        let (c, s3) =
            StereoSet::render_cached(&rig, Split::Train, &seeds, &cfg, Normalize::Image, &dir)
                .unwrap();
        assert_eq!(s3, CacheStats { loaded: 2, rendered: 0 });
        for (i, p) in plain.scenes.iter().enumerate() {
            assert!(same(&b.scenes[i], p) && same(&c.scenes[i], p), "scene {i}");
        }
        let e = StereoSet::render_cached(&rig, Split::Train, &seeds, &cfg, Normalize::Unit, &dir)
            .unwrap_err()
            .to_string();
        assert!(e.contains("other settings"), "{e}");
        let e = StereoSet::render_cached(
            &rig,
            Split::Train,
            &[2_000_000],
            &cfg,
            Normalize::Image,
            &dir,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("validation"), "{e}");
        let path = scene_path(&dir, seeds[0]);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 10]).unwrap();
        let e = StereoSet::render_cached(&rig, Split::Train, &seeds, &cfg, Normalize::Image, &dir)
            .unwrap_err()
            .to_string();
        assert!(e.contains("truncated") && e.contains("delete the file"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
