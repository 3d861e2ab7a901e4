//! The Middlebury stereo format (2014 and 2021 datasets, and MiddEval3), read and written.
//!
//! A dataset folder holds a rectified pair and its calibration:
//!
//! ```text
//! calib.txt        cam0=[f 0 cx0; 0 f cy; 0 0 1]   cam1=[f 0 cx1; 0 f cy; 0 0 1]
//!                  doffs=cx1-cx0  baseline=<mm>  width= height= ndisp=
//!                  (optional) isint= vmin= vmax= dyavg= dymax=
//! im0.png im1.png  left and right rectified images
//! disp0.pfm        optional left ground-truth disparity (`disp0GT.pfm` in MiddEval3), PFM with
//!                  inf = unknown (read by uw_core::pfm: scale sign = byte order, bottom row first)
//! mask0nocc.png    optional (MiddEval3): 255 non-occluded, 128 occluded, 0 no ground truth
//! ```
//!
//! Disparity is `d = x_left − x_right` (our convention too), and depth in the left camera frame is
//! `z = baseline · f / (d + doffs)`. [`MiddleburyCalib::rectification`] turns the calibration
//! into our [`StereoRectification`] (identity rotations, raw = rectified cameras, `left.cx = cx0`,
//! `right.cx = cx1`), whose [`StereoRectification::depth_from_disparity`]
//! `z = f·B / (d − (cx_left − cx_right))` is the same formula. Pixel coordinates are taken as
//! given (centre of the top-left pixel at `(0, 0)`, as OpenCV and we do).
//!
//! [`write_middlebury`] writes the same layout, so simulator renders become Middlebury datasets
//! ([`write_scene_middlebury`]) that any Middlebury tool can score.

use image::{GrayImage, RgbImage};
use nalgebra::{Matrix3, Rotation3};
use std::path::{Path, PathBuf};
use uw_core::camera::PinholeCamera;
use uw_core::error::{Error, Result};
use uw_core::pfm::{FloatImage, read_pfm, write_pfm};
use uw_core::rectify::{RectifyOptions, StereoRectification};
use uw_sim::scene::SceneRender;

/// The content of a Middlebury `calib.txt`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MiddleburyCalib {
    /// Intrinsic matrix of the left camera (`cam0`), pixels.
    pub cam0: Matrix3<f64>,
    /// Intrinsic matrix of the right camera (`cam1`), pixels.
    pub cam1: Matrix3<f64>,
    /// `cx1 − cx0`, pixels: added to disparities before converting to depth.
    pub doffs: f64,
    /// Camera baseline, millimetres (Middlebury's unit).
    pub baseline_mm: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// A conservative bound on the number of disparity levels.
    pub ndisp: u32,
    /// Whether the ground-truth disparities are integers (`isint`, 2014 only).
    pub isint: Option<bool>,
    /// Tight lower bound on the disparities (for visualisation).
    pub vmin: Option<f64>,
    /// Tight upper bound on the disparities.
    pub vmax: Option<f64>,
    /// Average absolute vertical disparity of the ground truth, pixels (2014: residual
    /// rectification error).
    pub dyavg: Option<f64>,
    /// Maximum absolute vertical disparity, pixels.
    pub dymax: Option<f64>,
}

impl MiddleburyCalib {
    /// Parses `calib.txt` text; `path` names the file in errors. Lines are `key=value`; blank
    /// lines and unknown keys are ignored; `cam0`, `cam1`, `doffs`, `baseline`, `width`,
    /// `height` and `ndisp` are required.
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let bad = |reason: String| Error::Format { path: path.into(), reason };
        let mut kv: Vec<(String, String, usize)> = Vec::new();
        for (n, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() {
                continue;
            }
            let (k, v) = line.split_once('=').ok_or_else(|| {
                bad(format!("line {}: expected `key=value`, got {line:?}", n + 1))
            })?;
            let k = k.trim();
            if let Some((_, _, first)) = kv.iter().find(|(key, _, _)| key == k) {
                return Err(bad(format!(
                    "line {}: key `{k}` given twice (first on line {first}); keep one",
                    n + 1
                )));
            }
            kv.push((k.to_string(), v.trim().to_string(), n + 1));
        }
        let get =
            |key: &str| kv.iter().find(|(k, _, _)| k == key).map(|(_, v, n)| (v.as_str(), *n));
        let need = |key: &str| {
            get(key).ok_or_else(|| bad(format!("missing key `{key}` (Middlebury calib.txt needs cam0, cam1, doffs, baseline, width, height, ndisp)")))
        };
        let num = |key: &str, (v, n): (&str, usize)| -> Result<f64> {
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| bad(format!("line {n}: `{key}` = {v:?} is not a finite number")))
        };
        let uint = |key: &str, (v, n): (&str, usize)| -> Result<u32> {
            v.parse::<u32>().map_err(|_| {
                bad(format!("line {n}: `{key}` = {v:?} is not a non-negative integer"))
            })
        };
        let opt_num = |key: &str| get(key).map(|e| num(key, e)).transpose();
        let matrix = |key: &str| -> Result<Matrix3<f64>> {
            let (v, n) = need(key)?;
            let inner = v.strip_prefix('[').and_then(|s| s.strip_suffix(']')).ok_or_else(|| {
                bad(format!("line {n}: `{key}` = {v:?} must be a matrix `[f 0 cx; 0 f cy; 0 0 1]`"))
            })?;
            let vals: Vec<f64> = inner
                .split(|c: char| c == ';' || c.is_whitespace() || c == ',')
                .filter(|s| !s.is_empty())
                .map(|s| s.parse::<f64>().ok().filter(|x| x.is_finite()))
                .collect::<Option<Vec<f64>>>()
                .filter(|v| v.len() == 9)
                .ok_or_else(|| bad(format!("line {n}: `{key}` = {v:?} must hold 9 finite numbers `[f 0 cx; 0 f cy; 0 0 1]`")))?;
            Ok(Matrix3::from_row_slice(&vals))
        };
        let calib = MiddleburyCalib {
            cam0: matrix("cam0")?,
            cam1: matrix("cam1")?,
            doffs: num("doffs", need("doffs")?)?,
            baseline_mm: num("baseline", need("baseline")?)?,
            width: uint("width", need("width")?)?,
            height: uint("height", need("height")?)?,
            ndisp: uint("ndisp", need("ndisp")?)?,
            isint: get("isint")
                .map(|e| match e.0 {
                    "0" => Ok(false),
                    "1" => Ok(true),
                    v => Err(bad(format!("line {}: `isint` = {v:?} must be 0 or 1", e.1))),
                })
                .transpose()?,
            vmin: opt_num("vmin")?,
            vmax: opt_num("vmax")?,
            dyavg: opt_num("dyavg")?,
            dymax: opt_num("dymax")?,
        };
        calib.validate().map_err(|e| bad(e.to_string()))?;
        Ok(calib)
    }

    /// Checks what the conversion to a [`StereoRectification`] relies on: a positive baseline and
    /// image size, both intrinsics of the form `[f 0 cx; 0 f cy; 0 0 1]` with the same `f` and
    /// `cy` (a rectified pair), and `doffs = cx1 − cx0`.
    pub fn validate(&self) -> Result<()> {
        if self.baseline_mm.is_nan() || self.baseline_mm <= 0.0 {
            return Err(Error::invalid(
                "baseline",
                format!("must be > 0 mm, got {}", self.baseline_mm),
            ));
        }
        if self.width == 0 || self.height == 0 || self.width > 65_536 || self.height > 65_536 {
            return Err(Error::invalid(
                "width/height",
                format!(
                    "image size {}x{} must be within 1..=65536 per side",
                    self.width, self.height
                ),
            ));
        }
        // Middlebury calls ndisp "a conservative bound", so it may exceed a cropped image's
        // width; only values no matcher could allocate are refused.
        if self.ndisp == 0 || self.ndisp > 65_536 {
            return Err(Error::invalid(
                "ndisp",
                format!("must be within 1..=65536, got {}", self.ndisp),
            ));
        }
        for (name, k) in [("cam0", &self.cam0), ("cam1", &self.cam1)] {
            let form = k[(0, 1)] == 0.0
                && k[(1, 0)] == 0.0
                && k[(2, 0)] == 0.0
                && k[(2, 1)] == 0.0
                && k[(2, 2)] == 1.0;
            let positive = |v: f64| v.is_finite() && v > 0.0;
            if !form || !positive(k[(0, 0)]) || !positive(k[(1, 1)]) {
                return Err(Error::invalid(
                    name,
                    format!("must be `[fx 0 cx; 0 fy cy; 0 0 1]` with fx, fy > 0, got {k}"),
                ));
            }
        }
        let tol = |a: f64, b: f64| (a - b).abs() <= 1e-6 * a.abs().max(b.abs()).max(1.0);
        let (c0, c1) = (&self.cam0, &self.cam1);
        if !(tol(c0[(0, 0)], c0[(1, 1)])
            && tol(c0[(0, 0)], c1[(0, 0)])
            && tol(c1[(0, 0)], c1[(1, 1)]))
        {
            return Err(Error::invalid(
                "cam0/cam1",
                "a rectified pair needs one focal length f for both axes of both cameras",
            ));
        }
        if !tol(c0[(1, 2)], c1[(1, 2)]) {
            return Err(Error::invalid(
                "cam0/cam1",
                format!("a rectified pair needs one cy, got {} and {}", c0[(1, 2)], c1[(1, 2)]),
            ));
        }
        if !tol(self.doffs, c1[(0, 2)] - c0[(0, 2)]) {
            return Err(Error::invalid(
                "doffs",
                format!("must equal cx1 − cx0 = {}, got {}", c1[(0, 2)] - c0[(0, 2)], self.doffs),
            ));
        }
        Ok(())
    }

    /// The common focal length `f`, pixels.
    pub fn focal_px(&self) -> f64 {
        self.cam0[(0, 0)]
    }

    /// Depth (z in the left camera frame, metres) of a disparity: `baseline · f / (d + doffs)`.
    pub fn depth_from_disparity_m(&self, d: f64) -> f64 {
        self.baseline_mm * 1e-3 * self.focal_px() / (d + self.doffs)
    }

    /// The calibration as our rectification of an already rectified pair: identity rotations,
    /// raw = rectified distortion-free cameras (`left`: `cam0`, `right`: `cam1`), baseline in
    /// metres; `zero_disparity` records whether `doffs` is 0.
    pub fn rectification(&self) -> Result<StereoRectification> {
        self.validate()?;
        let cam = |k: &Matrix3<f64>| PinholeCamera {
            width: self.width,
            height: self.height,
            fx: k[(0, 0)],
            fy: k[(1, 1)],
            cx: k[(0, 2)],
            cy: k[(1, 2)],
            distortion: Default::default(),
        };
        let (left, right) = (cam(&self.cam0), cam(&self.cam1));
        Ok(StereoRectification {
            raw_left: left,
            raw_right: right,
            left,
            right,
            rect_from_left: Rotation3::identity(),
            rect_from_right: Rotation3::identity(),
            baseline_m: self.baseline_mm * 1e-3,
            options: RectifyOptions {
                alpha: 0.0,
                new_size: Some((self.width, self.height)),
                zero_disparity: self.doffs == 0.0,
            },
        })
    }

    /// The Middlebury calibration of one of our rectifications (rectified cameras), with
    /// `ndisp` and the optional fields as given.
    pub fn from_rectification(rect: &StereoRectification, ndisp: u32) -> Self {
        let k = |c: &PinholeCamera| c.k_matrix();
        MiddleburyCalib {
            cam0: k(&rect.left),
            cam1: k(&rect.right),
            doffs: rect.right.cx - rect.left.cx,
            baseline_mm: rect.baseline_m * 1e3,
            width: rect.left.width,
            height: rect.left.height,
            ndisp,
            isint: None,
            vmin: None,
            vmax: None,
            dyavg: None,
            dymax: None,
        }
    }

    /// `calib.txt` text (numbers in Rust's shortest round-trip form, so parsing gives back the
    /// same values).
    pub fn to_text(&self) -> String {
        let m = |k: &Matrix3<f64>| {
            format!(
                "[{} {} {}; {} {} {}; {} {} {}]",
                k[(0, 0)],
                k[(0, 1)],
                k[(0, 2)],
                k[(1, 0)],
                k[(1, 1)],
                k[(1, 2)],
                k[(2, 0)],
                k[(2, 1)],
                k[(2, 2)]
            )
        };
        let mut s = format!(
            "cam0={}\ncam1={}\ndoffs={}\nbaseline={}\nwidth={}\nheight={}\nndisp={}\n",
            m(&self.cam0),
            m(&self.cam1),
            self.doffs,
            self.baseline_mm,
            self.width,
            self.height,
            self.ndisp
        );
        if let Some(i) = self.isint {
            s += &format!("isint={}\n", i as u8);
        }
        for (k, v) in
            [("vmin", self.vmin), ("vmax", self.vmax), ("dyavg", self.dyavg), ("dymax", self.dymax)]
        {
            if let Some(v) = v {
                s += &format!("{k}={v}\n");
            }
        }
        s
    }
}

/// A Middlebury dataset folder, loaded.
#[derive(Debug, Clone)]
pub struct MiddleburyPair {
    /// `im0.png`: the left rectified image (grey images are expanded to RGB).
    pub left: RgbImage,
    /// `im1.png`: the right rectified image.
    pub right: RgbImage,
    /// `calib.txt`.
    pub calib: MiddleburyCalib,
    /// The calibration as our rectification ([`MiddleburyCalib::rectification`]).
    pub rectification: StereoRectification,
    /// `disp0.pfm` (or MiddEval3's `disp0GT.pfm`): left ground-truth disparity, `inf` unknown.
    pub disparity: Option<FloatImage>,
    /// `mask0nocc.png`: 255 non-occluded, 128 occluded, 0 no ground truth.
    pub mask: Option<GrayImage>,
    /// The folder it was loaded from.
    pub dir: PathBuf,
}

/// File names of the layout (see the module documentation).
pub const CALIB_FILE: &str = "calib.txt";
/// Left image.
pub const LEFT_FILE: &str = "im0.png";
/// Right image.
pub const RIGHT_FILE: &str = "im1.png";
/// Left ground-truth disparity (2014 / 2021).
pub const DISP_FILE: &str = "disp0.pfm";
/// Left ground-truth disparity (MiddEval3).
pub const DISP_GT_FILE: &str = "disp0GT.pfm";
/// Non-occlusion mask (MiddEval3).
pub const MASK_FILE: &str = "mask0nocc.png";
/// Largest `calib.txt` read (bytes).
pub const MAX_CALIB_BYTES: usize = 64 << 10;

fn open_image(path: &Path) -> Result<image::DynamicImage> {
    if !path.is_file() {
        return Err(Error::Io {
            path: path.into(),
            source: std::io::Error::new(
                std::io::ErrorKind::NotFound,
                "file not found (a Middlebury folder needs calib.txt, im0.png, im1.png)",
            ),
        });
    }
    uw_core::image_io::read_png(path, &uw_core::image_io::PngLimits::default())
}

fn check_size(path: &Path, (w, h): (u32, u32), calib: &MiddleburyCalib) -> Result<()> {
    if (w, h) != (calib.width, calib.height) {
        return Err(Error::Format {
            path: path.into(),
            reason: format!(
                "image is {w}x{h} but calib.txt says width={} height={}",
                calib.width, calib.height
            ),
        });
    }
    Ok(())
}

/// Loads a Middlebury folder: `calib.txt`, `im0.png`, `im1.png` required; `disp0.pfm` (else
/// `disp0GT.pfm`) and `mask0nocc.png` when present. Sizes must match `width`/`height`; errors
/// name the file and the key.
pub fn load_middlebury(dir: &Path) -> Result<MiddleburyPair> {
    if !dir.is_dir() {
        return Err(Error::Io {
            path: dir.into(),
            source: std::io::Error::new(
                std::io::ErrorKind::NotFound,
                "not a folder (expected a Middlebury dataset folder with calib.txt, im0.png, im1.png)",
            ),
        });
    }
    let cp = dir.join(CALIB_FILE);
    let bytes = uw_core::rig::read_capped(
        &cp,
        MAX_CALIB_BYTES,
        "a Middlebury calib.txt is a few lines of key=value",
    )?;
    let calib = MiddleburyCalib::parse(&String::from_utf8_lossy(&bytes), &cp)?;
    let rectification = calib
        .rectification()
        .map_err(|e| Error::Format { path: cp.clone(), reason: e.to_string() })?;
    let (lp, rp) = (dir.join(LEFT_FILE), dir.join(RIGHT_FILE));
    let left = open_image(&lp)?.to_rgb8();
    check_size(&lp, left.dimensions(), &calib)?;
    let right = open_image(&rp)?.to_rgb8();
    check_size(&rp, right.dimensions(), &calib)?;
    let disparity =
        match [DISP_FILE, DISP_GT_FILE].iter().map(|f| dir.join(f)).find(|p| p.is_file()) {
            Some(p) => {
                let d = read_pfm(&p)?;
                check_size(&p, d.dimensions(), &calib)?;
                Some(d)
            }
            None => None,
        };
    let mp = dir.join(MASK_FILE);
    let mask = if mp.is_file() {
        let m = open_image(&mp)?.to_luma8();
        check_size(&mp, m.dimensions(), &calib)?;
        Some(m)
    } else {
        None
    };
    Ok(MiddleburyPair { left, right, calib, rectification, disparity, mask, dir: dir.into() })
}

/// Writes a Middlebury folder (created if needed): `calib.txt`, `im0.png`, `im1.png`, and
/// `disp0.pfm` / `mask0nocc.png` when given. Returns the written files. Image sizes must match
/// the calibration.
pub fn write_middlebury(
    dir: &Path,
    left: &RgbImage,
    right: &RgbImage,
    calib: &MiddleburyCalib,
    disparity: Option<&FloatImage>,
    mask: Option<&GrayImage>,
) -> Result<Vec<PathBuf>> {
    calib.validate()?;
    let size = (calib.width, calib.height);
    let check = |what: &str, dims: (u32, u32)| {
        if dims != size {
            return Err(Error::Mismatch(format!(
                "{what} is {}x{} but the calibration says {}x{}",
                dims.0, dims.1, size.0, size.1
            )));
        }
        Ok(())
    };
    check("left image", left.dimensions())?;
    check("right image", right.dimensions())?;
    if let Some(d) = disparity {
        check("disparity", d.dimensions())?;
    }
    if let Some(m) = mask {
        check("mask", m.dimensions())?;
    }
    std::fs::create_dir_all(dir).map_err(|source| Error::Io { path: dir.into(), source })?;
    let mut files = Vec::new();
    let p = dir.join(CALIB_FILE);
    std::fs::write(&p, calib.to_text()).map_err(|source| Error::Io { path: p.clone(), source })?;
    files.push(p);
    for (name, img) in [(LEFT_FILE, left), (RIGHT_FILE, right)] {
        let p = dir.join(name);
        img.save(&p).map_err(|source| Error::Image { path: p.clone(), source })?;
        files.push(p);
    }
    if let Some(d) = disparity {
        let p = dir.join(DISP_FILE);
        write_pfm(&p, d)?;
        files.push(p);
    }
    if let Some(m) = mask {
        let p = dir.join(MASK_FILE);
        m.save(&p).map_err(|source| Error::Image { path: p.clone(), source })?;
        files.push(p);
    }
    Ok(files)
}

/// The Middlebury calibration of a simulator render: its rectification, `ndisp` = the
/// ground-truth maximum rounded up plus one (at least 1), `vmin`/`vmax` the floor/ceiling of the
/// finite ground truth, `isint=0`, and `dyavg`/`dymax` the mean/maximum absolute residual
/// vertical offset (refraction is not a central camera, so rectification leaves some).
pub fn scene_calib(r: &SceneRender) -> Result<MiddleburyCalib> {
    let (Some(rect), Some(disp)) = (&r.rectifier, &r.disparity) else {
        return Err(Error::invalid(
            "rectify",
            "the render has no rectified pair and disparity; render with rectify on",
        ));
    };
    let finite: Vec<f32> = disp.as_raw().iter().copied().filter(|v| v.is_finite()).collect();
    let (lo, hi) =
        finite.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    let ndisp = if hi.is_finite() { (hi.max(0.0).ceil() as u32).saturating_add(1) } else { 1 };
    let mut calib = MiddleburyCalib::from_rectification(&rect.rect, ndisp);
    calib.isint = Some(false);
    if lo.is_finite() {
        calib.vmin = Some(lo.floor() as f64);
        calib.vmax = Some(hi.ceil() as f64);
    }
    if let Some(v) = &r.vertical_offset {
        let dy: Vec<f64> =
            v.as_raw().iter().filter(|x| x.is_finite()).map(|x| x.abs() as f64).collect();
        if !dy.is_empty() {
            calib.dyavg = Some(dy.iter().sum::<f64>() / dy.len() as f64);
            calib.dymax = Some(dy.iter().copied().fold(0.0, f64::max));
        }
    }
    Ok(calib)
}

/// Writes a simulator render as a Middlebury folder: the rectified pair as `im0.png`/`im1.png`,
/// the ground-truth disparity as `disp0.pfm`, `mask0nocc.png` = 255 where the ground truth is
/// finite, 0 elsewhere (the simulator does not mark occlusions, so nothing is 128), and
/// `calib.txt` from [`scene_calib`].
pub fn write_scene_middlebury(r: &SceneRender, dir: &Path) -> Result<Vec<PathBuf>> {
    let calib = scene_calib(r)?;
    let (Some((l, rr)), Some(disp)) = (&r.rectified, &r.disparity) else {
        return Err(Error::invalid(
            "rectify",
            "the render has no rectified pair and disparity; render with rectify on",
        ));
    };
    let mask = GrayImage::from_fn(disp.width(), disp.height(), |x, y| {
        image::Luma([if disp.get_pixel(x, y).0[0].is_finite() { 255 } else { 0 }])
    });
    write_middlebury(dir, l, rr, &calib, Some(disp), Some(&mask))
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{Luma, Rgb};

    /// The `calib.txt` of a Middlebury 2014 scene (2964x1988; values as in the dataset's file).
    const SCENE_2014: &str = "cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]\n\
cam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]\n\
doffs=131.111\n\
baseline=193.001\n\
width=2964\n\
height=1988\n\
ndisp=280\n\
isint=0\n\
vmin=31\n\
vmax=257\n\
dyavg=0.918\n\
dymax=1.516\n";

    fn tmpdir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("uw-middlebury-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn calib_2014_parses_and_gives_middlebury_depth() {
        // Property: a 2014 file parses to its values, and our rectification's
        // depth equals Middlebury's z = baseline·f/(d + doffs) (relative 1e-12) at several d.
        let c = MiddleburyCalib::parse(SCENE_2014, Path::new("calib.txt")).unwrap();
        assert_eq!((c.width, c.height, c.ndisp), (2964, 1988, 280));
        assert_eq!(
            (c.focal_px(), c.cam1[(0, 2)], c.doffs, c.baseline_mm),
            (3997.684, 1307.839, 131.111, 193.001)
        );
        assert_eq!(
            (c.isint, c.vmin, c.vmax, c.dyavg, c.dymax),
            (Some(false), Some(31.0), Some(257.0), Some(0.918), Some(1.516))
        );
        let rect = c.rectification().unwrap();
        for d in [31.0, 100.5, 257.0] {
            let want = 193.001e-3 * 3997.684 / (d + 131.111);
            assert!((rect.depth_from_disparity(d) / want - 1.0).abs() < 1e-12);
            assert!((c.depth_from_disparity_m(d) / want - 1.0).abs() < 1e-12);
        }
        // Text round trip keeps every value exactly.
        assert_eq!(MiddleburyCalib::parse(&c.to_text(), Path::new("x")).unwrap(), c);
    }

    #[test]
    fn bad_calib_errors_name_the_file_and_key() {
        // Property: each broken calib.txt is refused with a message naming the file and the
        // key (or line) at fault.
        let p = Path::new("scene/calib.txt");
        let cases = [
            (SCENE_2014.replace("baseline=193.001\n", ""), "`baseline`"),
            (SCENE_2014.replace("width=2964", "width=wide"), "`width`"),
            (SCENE_2014.replace("doffs=131.111", "doffs=5"), "doffs"),
            (SCENE_2014.replace("1011.728; 0 0 1]\ncam1", "1011.728; 0 0]\ncam1"), "`cam0`"),
            (SCENE_2014.replace("isint=0", "isint=2"), "`isint`"),
            (SCENE_2014.replace("ndisp=280", "ndisp 280"), "line 7"),
            (SCENE_2014.replace("baseline=193.001", "baseline=-1"), "baseline"),
            (SCENE_2014.replace("ndisp=280", "ndisp=99999"), "`ndisp`"),
            (SCENE_2014.replace("ndisp=280", "ndisp=0"), "`ndisp`"),
            (format!("{SCENE_2014}width=12\n"), "given twice"),
        ];
        for (text, want) in cases {
            let e = MiddleburyCalib::parse(&text, p).unwrap_err().to_string();
            assert!(
                e.contains("scene/calib.txt") && e.contains(want),
                "{e:?} should name {want:?}"
            );
        }
    }

    fn small_pair() -> (RgbImage, RgbImage, MiddleburyCalib, FloatImage, GrayImage) {
        let (w, h) = (64, 48);
        let left = RgbImage::from_fn(w, h, |x, y| {
            Rgb([(x * 4) as u8, (y * 5) as u8, ((x + y) * 2) as u8])
        });
        let right = RgbImage::from_fn(w, h, |x, y| Rgb([(y * 3) as u8, (x * 2) as u8, 7]));
        let mut disp =
            FloatImage::from_fn(w, h, |x, y| Luma([10.0 + x as f32 * 0.125 + y as f32 * 0.5]));
        disp.put_pixel(3, 2, Luma([f32::INFINITY]));
        let mask = GrayImage::from_fn(w, h, |x, _| Luma([if x < 8 { 128 } else { 255 }]));
        let mut calib = MiddleburyCalib::parse(SCENE_2014, Path::new("calib.txt")).unwrap();
        calib.width = w;
        calib.height = h;
        calib.ndisp = 40;
        (left, right, calib, disp, mask)
    }

    #[test]
    fn write_then_load_round_trips_every_file() {
        // Property: write_middlebury then load_middlebury gives back identical images,
        // calibration, disparity (inf included, rows in order) and mask.
        let (left, right, calib, disp, mask) = small_pair();
        let dir = tmpdir("rt");
        let files =
            write_middlebury(&dir, &left, &right, &calib, Some(&disp), Some(&mask)).unwrap();
        assert_eq!(files.len(), 5);
        let back = load_middlebury(&dir).unwrap();
        assert_eq!(back.left, left);
        assert_eq!(back.right, right);
        assert_eq!(back.calib, calib);
        assert_eq!(back.disparity.unwrap().as_raw(), disp.as_raw());
        assert_eq!(back.mask.unwrap(), mask);
        assert_eq!(back.rectification.baseline_m, 0.193001);
        // Without the optional files they are None; MiddEval3's disp0GT.pfm is found too.
        std::fs::remove_file(dir.join(MASK_FILE)).unwrap();
        std::fs::rename(dir.join(DISP_FILE), dir.join(DISP_GT_FILE)).unwrap();
        let back = load_middlebury(&dir).unwrap();
        assert!(back.mask.is_none() && back.disparity.is_some());
        std::fs::remove_file(dir.join(DISP_GT_FILE)).unwrap();
        assert!(load_middlebury(&dir).unwrap().disparity.is_none());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn missing_or_mismatched_files_are_named() {
        // Property: a missing image, a wrong-size disparity and a missing folder give errors
        // naming the file.
        let (left, right, calib, _, _) = small_pair();
        let dir = tmpdir("bad");
        write_middlebury(&dir, &left, &right, &calib, None, None).unwrap();
        uw_core::pfm::write_pfm(dir.join(DISP_FILE), &FloatImage::new(10, 10)).unwrap();
        let e = load_middlebury(&dir).unwrap_err().to_string();
        assert!(e.contains("disp0.pfm") && e.contains("10x10") && e.contains("width=64"), "{e}");
        std::fs::remove_file(dir.join(RIGHT_FILE)).unwrap();
        let e = load_middlebury(&dir).unwrap_err().to_string();
        assert!(e.contains("im1.png"), "{e}");
        let e = load_middlebury(&dir.join("nope")).unwrap_err().to_string();
        assert!(e.contains("nope") && e.contains("calib.txt"), "{e}");
        assert!(
            write_middlebury(&dir, &left, &right, &calib, Some(&FloatImage::new(3, 3)), None)
                .unwrap_err()
                .to_string()
                .contains("disparity")
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn simulator_render_written_as_middlebury_triangulates_onto_the_mesh() {
        // Property: a rendered scene written as Middlebury and loaded back keeps the rectified
        // pair and disparity bit for bit, the mask marks exactly the finite disparities, and
        // Middlebury's z = baseline·f/(d + doffs) on the loaded files gives the same points as
        // our triangulation with the render's rectification (1e-9 m). Taken back into the raw
        // left frame they lie on the ground-truth mesh: RMSE before any ICP < 2 mm at 0.6 m
        // (measured 1.0 mm: the central model of the refractive rig at 160x120, where 0.04 px
        // of disparity is 1 mm of depth).
        use nalgebra::{Point3, Vector3};
        use uw_sim::scene::{SceneKind, SceneSpec, render_scene};
        let mut spec = SceneSpec::new(SceneKind::Fish, 0.6);
        spec.size = Some((160, 120));
        spec.supersample = 1;
        spec.seed = 3;
        let r = render_scene(&uw_core::presets::builtin_rig("housing").unwrap(), &spec).unwrap();
        let dir = tmpdir("scene");
        let files = write_scene_middlebury(&r, &dir).unwrap();
        assert_eq!(files.len(), 5);
        let m = load_middlebury(&dir).unwrap();
        let (l, rr) = r.rectified.as_ref().unwrap();
        assert_eq!((&m.left, &m.right), (l, rr));
        let disp = m.disparity.as_ref().unwrap();
        assert_eq!(disp.as_raw(), r.disparity.as_ref().unwrap().as_raw());
        let mask = m.mask.as_ref().unwrap();
        assert!(
            disp.pixels().zip(mask.pixels()).all(|(d, k)| d.0[0].is_finite() == (k.0[0] == 255))
        );
        let c = &m.calib;
        assert!(
            c.vmin.unwrap() <= c.vmax.unwrap()
                && c.vmax.unwrap() < c.ndisp as f64
                && c.dymax.unwrap() >= c.dyavg.unwrap()
        );
        let rect = &r.rectifier.as_ref().unwrap().rect;
        let left_from_rect = rect.left_from_rect();
        let (f, cx, cy) = (c.focal_px(), c.cam0[(0, 2)], c.cam0[(1, 2)]);
        let mut pts = Vec::new();
        for (x, y, d) in disp.enumerate_pixels() {
            let d = d.0[0] as f64;
            if d.is_finite() {
                let z = c.depth_from_disparity_m(d);
                let p = Vector3::new((x as f64 - cx) * z / f, (y as f64 - cy) * z / f, z);
                let ours = uw_core::triangulate::point_from_disparity(rect, x as f64, y as f64, d)
                    .unwrap();
                assert!((p - ours).norm() < 1e-9, "{p:?} vs {ours:?}");
                pts.push(left_from_rect.transform_point(&Point3::from(p)).coords);
            }
        }
        assert!(pts.len() > 1000, "{} points", pts.len());
        let opts =
            crate::IcpOptions { max_iterations: 0, trim_fraction: 0.0, ..Default::default() };
        let s = crate::shape_metrics(&pts, &r.mesh, &opts).unwrap();
        assert!(s.rmse_before_icp_mm < 2.0 && s.inliers == pts.len(), "{s:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn middlebury_pfm_bytes_are_read_bottom_up_little_endian() {
        // Property: a PFM written byte by byte the way Middlebury's tools do (scale -1 =
        // little-endian, bottom row first, inf unknown) decodes to the right pixels.
        let mut bytes = b"Pf\n2 2\n-1\n".to_vec();
        for v in [3.0f32, f32::INFINITY, 1.0, 2.0] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        let img = uw_core::pfm::decode_pfm(&bytes, Path::new("disp0.pfm")).unwrap();
        assert_eq!(img.as_raw(), &vec![1.0, 2.0, 3.0, f32::INFINITY]);
    }
}
