//! Stereo rectification (Bouguet's method, as OpenCV's `stereoRectify`) of a central-camera
//! [`StereoCalibration`], sparse point rectification, and the per-pixel remap tables that turn raw
//! images into rectified ones (applied by [`crate::remap`]).
//!
//! # Model
//!
//! Let `R, T` map left-camera coordinates into the right camera (`X_r = R X_l + T`, OpenCV's
//! convention; `R, T` are the inverse of `left_from_right`). Bouguet splits the rotation in half,
//! `r = R^(1/2)`, so that both cameras turn by the same amount, then turns both by `W`, the
//! smallest rotation taking the baseline `r⁻¹ T` onto the −x axis:
//!
//! ```text
//! R1 = W · r       (rect_from_left)
//! R2 = W · r⁻¹     (rect_from_right)      so that  R2 R R1ᵀ = I,  R2 T = (−B, 0, 0)
//! ```
//!
//! Both rectified cameras share the focal length `f` (square pixels) and `cy`, so corresponding
//! points lie on the same row. With `cx1`, `cx2` the principal points (equal when
//! [`RectifyOptions::zero_disparity`] is set) the projection matrices and the disparity-to-depth
//! matrix are (OpenCV's, with `Tx = −B`):
//!
//! ```text
//! P1 = [f 0 cx1 0; 0 f cy 0; 0 0 1 0]        P2 = [f 0 cx2 −f·B; 0 f cy 0; 0 0 1 0]
//! Q  = [1 0 0 −cx1; 0 1 0 −cy; 0 0 0 f; 0 0 1/B −(cx1 − cx2)/B]
//! [X Y Z W]ᵀ = Q [u v d 1]ᵀ,   point = (X, Y, Z) / W,   d = u_left − u_right > 0
//! ```
//!
//! Pixel centres: the top-left pixel is `(0, 0)`, x right, y down.

use crate::camera::{CameraModel, PinholeCamera};
use crate::error::{Error, Result};
use crate::remap::{RemapSample, RemapTable};
use crate::rig::{PhysicalRig, StereoCalibration};
use image::{ImageBuffer, Pixel};
use nalgebra::{Isometry3, Matrix3x4, Matrix4, Rotation3, Vector2, Vector3};
use serde::Serialize;

/// Map value written where a rectified pixel has no source pixel (its ray cannot be projected
/// into the raw camera). Far outside every image, so any bilinear remap (ours or OpenCV's
/// `cv2.remap` with a constant border) reads the border value there.
pub const MAP_INVALID: f32 = -1.0e4;

/// Options of [`stereo_rectify`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RectifyOptions {
    /// Free scaling between 0 and 1, as OpenCV's `alpha`: 0 zooms in until every rectified pixel
    /// of both images has a source pixel (no black borders); 1 zooms out until every source pixel
    /// of both images is kept (black borders). Default 0, what stereo matching wants.
    pub alpha: f64,
    /// Size `(width, height)` of the rectified images; `None`: the left raw image size.
    pub new_size: Option<(u32, u32)>,
    /// Give both rectified cameras the same principal point (OpenCV's `CALIB_ZERO_DISPARITY`), so
    /// that points at infinity have disparity 0 and every finite point a positive one. Default
    /// true. When false, each camera's `cx` is chosen to centre its own valid region, which can
    /// make disparities of far points negative.
    pub zero_disparity: bool,
}

impl Default for RectifyOptions {
    fn default() -> Self {
        RectifyOptions { alpha: 0.0, new_size: None, zero_disparity: true }
    }
}

/// The result of [`stereo_rectify`]: the rectified camera pair and how to get there.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoRectification {
    /// The raw (calibrated) left camera the rectification was made for.
    pub raw_left: PinholeCamera,
    /// The raw (calibrated) right camera.
    pub raw_right: PinholeCamera,
    /// The rectified left camera: no distortion, `fx = fy = f`.
    pub left: PinholeCamera,
    /// The rectified right camera: same `f`, `cy` and size as [`Self::left`].
    pub right: PinholeCamera,
    /// `R1`: rotation from the raw left camera frame into the rectified left frame.
    pub rect_from_left: Rotation3<f64>,
    /// `R2`: rotation from the raw right camera frame into the rectified right frame.
    pub rect_from_right: Rotation3<f64>,
    /// Distance between the projection centres, metres. In the rectified frames the right camera
    /// sits at `(baseline_m, 0, 0)` of the left one.
    pub baseline_m: f64,
    /// The options used.
    pub options: RectifyOptions,
}

/// Which camera of the pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    /// The left (reference) camera.
    Left,
    /// The right camera.
    Right,
}

impl Side {
    /// `"left"` or `"right"`.
    pub fn name(self) -> &'static str {
        match self {
            Side::Left => "left",
            Side::Right => "right",
        }
    }
}

/// Axis-aligned box in normalised rectified coordinates `(x/z, y/z)`.
#[derive(Debug, Clone, Copy)]
struct NormBox {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
}

impl NormBox {
    fn intersect(&self, o: &NormBox) -> NormBox {
        NormBox {
            x0: self.x0.max(o.x0),
            x1: self.x1.min(o.x1),
            y0: self.y0.max(o.y0),
            y1: self.y1.min(o.y1),
        }
    }
    fn union(&self, o: &NormBox) -> NormBox {
        NormBox {
            x0: self.x0.min(o.x0),
            x1: self.x1.max(o.x1),
            y0: self.y0.min(o.y0),
            y1: self.y1.max(o.y1),
        }
    }
    fn width(&self) -> f64 {
        self.x1 - self.x0
    }
    fn height(&self) -> f64 {
        self.y1 - self.y0
    }
    fn mid_x(&self) -> f64 {
        0.5 * (self.x0 + self.x1)
    }
    fn mid_y(&self) -> f64 {
        0.5 * (self.y0 + self.y1)
    }
}

/// Raw pixel -> normalised rectified coordinates, for a camera and its `rect_from_cam`.
fn raw_to_rect_normalized(
    cam: &PinholeCamera,
    rect_from_cam: &Rotation3<f64>,
    px: Vector2<f64>,
) -> Option<Vector2<f64>> {
    let n = cam.pixel_to_normalized(px)?;
    let r = rect_from_cam * Vector3::new(n.x, n.y, 1.0);
    (r.z > 1e-9).then(|| Vector2::new(r.x / r.z, r.y / r.z))
}

/// Inner (inscribed, approximately) and outer (bounding) boxes of where the raw image lands in
/// normalised rectified coordinates, from samples along the raw image border (as OpenCV's
/// `icvGetRectangles`). The inner box takes the innermost sample of each side.
fn valid_boxes(
    cam: &PinholeCamera,
    rect_from_cam: &Rotation3<f64>,
    side: Side,
) -> Result<(NormBox, NormBox)> {
    const N: usize = 64;
    let (w, h) = ((cam.width as f64) - 1.0, (cam.height as f64) - 1.0);
    let mut inner = NormBox {
        x0: f64::NEG_INFINITY,
        x1: f64::INFINITY,
        y0: f64::NEG_INFINITY,
        y1: f64::INFINITY,
    };
    let mut outer = NormBox {
        x0: f64::INFINITY,
        x1: f64::NEG_INFINITY,
        y0: f64::INFINITY,
        y1: f64::NEG_INFINITY,
    };
    let fail = || {
        Error::Numerical(format!(
            "rectification: the {} camera's image border cannot be mapped into the rectified frame \
             (distortion not invertible there, or the camera turns by more than 90°); check the \
             calibration's distortion coefficients and left_from_right",
            side.name()
        ))
    };
    let mut add = |px: Vector2<f64>, edge: usize| -> Result<()> {
        let q = raw_to_rect_normalized(cam, rect_from_cam, px).ok_or_else(fail)?;
        outer = NormBox {
            x0: outer.x0.min(q.x),
            x1: outer.x1.max(q.x),
            y0: outer.y0.min(q.y),
            y1: outer.y1.max(q.y),
        };
        match edge {
            0 => inner.y0 = inner.y0.max(q.y),
            1 => inner.y1 = inner.y1.min(q.y),
            2 => inner.x0 = inner.x0.max(q.x),
            _ => inner.x1 = inner.x1.min(q.x),
        }
        Ok(())
    };
    for i in 0..=N {
        let t = i as f64 / N as f64;
        add(Vector2::new(t * w, 0.0), 0)?;
        add(Vector2::new(t * w, h), 1)?;
        add(Vector2::new(0.0, t * h), 2)?;
        add(Vector2::new(w, t * h), 3)?;
    }
    Ok((inner, outer))
}

/// Computes the rectification of a stereo calibration (see the module docs for the model).
///
/// Fails if the right camera is not to the right of the left one (the baseline, expressed in the
/// half-rotated frame, must point mostly along +x: swap the cameras otherwise), if `alpha` is not
/// in `[0, 1]`, or if the cameras' valid regions do not overlap.
pub fn stereo_rectify(
    calib: &StereoCalibration,
    opts: &RectifyOptions,
) -> Result<StereoRectification> {
    calib.left.validate("left")?;
    calib.right.validate("right")?;
    if !(0.0..=1.0).contains(&opts.alpha) {
        return Err(Error::invalid(
            "alpha",
            format!(
                "must be in [0, 1] (0 = only valid pixels, 1 = all source pixels), got {}",
                opts.alpha
            ),
        ));
    }
    let (out_w, out_h) = opts.new_size.unwrap_or((calib.left.width, calib.left.height));
    if out_w < 2 || out_h < 2 || out_w > 65_536 || out_h > 65_536 {
        return Err(Error::invalid(
            "new_size",
            format!("rectified size {out_w}x{out_h} must be within 2..=65536 per side"),
        ));
    }
    let right_from_left = calib.left_from_right.inverse();
    let rot: Rotation3<f64> = right_from_left.rotation.to_rotation_matrix();
    let t = right_from_left.translation.vector;
    let baseline_m = t.norm();
    if baseline_m.is_nan() || baseline_m <= 1e-9 {
        return Err(Error::invalid(
            "left_from_right",
            "the two cameras coincide (baseline 0); stereo needs a baseline",
        ));
    }
    // r = R^(1/2); the right camera turns by r⁻¹ and the left by r, meeting half way.
    let half = Rotation3::new(rot.scaled_axis() * 0.5);
    let t_half = half.inverse() * t;
    if !(t_half.x < 0.0 && t_half.x.abs() >= t_half.y.abs()) {
        return Err(Error::invalid(
            "left_from_right",
            format!(
                "the right camera must be to the right (+x) of the left camera for horizontal \
                 rectification; in the half-rotated frame it is at ({:.4}, {:.4}, {:.4}) m from the \
                 left camera. Swap left and right (or invert left_from_right)",
                -t_half.x, -t_half.y, -t_half.z
            ),
        ));
    }
    let target = Vector3::new(-1.0, 0.0, 0.0);
    let w = Rotation3::rotation_between(&t_half, &target).unwrap_or_else(Rotation3::identity);
    let r1 = w * half;
    let r2 = w * half.inverse();

    let (in_l, out_l) = valid_boxes(&calib.left, &r1, Side::Left)?;
    let (in_r, out_r) = valid_boxes(&calib.right, &r2, Side::Right)?;
    let (wm, hm) = (out_w as f64 - 1.0, out_h as f64 - 1.0);
    let inner_v = in_l.intersect(&in_r);
    let outer_v = out_l.union(&out_r);
    // Horizontal boxes per camera: shared when the principal points must agree.
    let (hl_in, hr_in, hl_out, hr_out) = if opts.zero_disparity {
        (inner_v, inner_v, outer_v, outer_v)
    } else {
        (in_l, in_r, out_l, out_r)
    };
    if !(inner_v.height() > 0.0 && hl_in.width() > 0.0 && hr_in.width() > 0.0) {
        return Err(Error::Numerical(
            "rectification: the valid regions of the two rectified images do not overlap \
             (cameras looking apart, or extreme distortion); check the calibration"
                .into(),
        ));
    }
    // f0: smallest focal length at which the image lies inside every inner box (alpha = 0);
    // f1: largest at which every outer box fits in the image (alpha = 1).
    let f0 = (wm / hl_in.width()).max(wm / hr_in.width()).max(hm / inner_v.height());
    let f1 = (wm / hl_out.width()).min(wm / hr_out.width()).min(hm / outer_v.height());
    let a = opts.alpha;
    let f = f0 * (1.0 - a) + f1 * a;
    let lerp = |i: f64, o: f64| i * (1.0 - a) + o * a;
    let cx1 = wm / 2.0 - f * lerp(hl_in.mid_x(), hl_out.mid_x());
    let cx2 = wm / 2.0 - f * lerp(hr_in.mid_x(), hr_out.mid_x());
    let cy = hm / 2.0 - f * lerp(inner_v.mid_y(), outer_v.mid_y());
    if !(f.is_finite() && f > 0.0 && cx1.is_finite() && cx2.is_finite() && cy.is_finite()) {
        return Err(Error::Numerical(format!(
            "rectification produced a degenerate camera (f = {f}, cx = {cx1}/{cx2}, cy = {cy})"
        )));
    }
    let rect_cam = |cx: f64| PinholeCamera {
        width: out_w,
        height: out_h,
        fx: f,
        fy: f,
        cx,
        cy,
        distortion: Default::default(),
    };
    Ok(StereoRectification {
        raw_left: calib.left,
        raw_right: calib.right,
        left: rect_cam(cx1),
        right: rect_cam(cx2),
        rect_from_left: r1,
        rect_from_right: r2,
        baseline_m,
        options: *opts,
    })
}

impl StereoRectification {
    /// The raw camera of one side.
    pub fn raw(&self, side: Side) -> &PinholeCamera {
        match side {
            Side::Left => &self.raw_left,
            Side::Right => &self.raw_right,
        }
    }

    /// The rectified camera of one side.
    pub fn rectified(&self, side: Side) -> &PinholeCamera {
        match side {
            Side::Left => &self.left,
            Side::Right => &self.right,
        }
    }

    /// `rect_from_cam` of one side (`R1` or `R2`).
    pub fn rect_from_cam(&self, side: Side) -> &Rotation3<f64> {
        match side {
            Side::Left => &self.rect_from_left,
            Side::Right => &self.rect_from_right,
        }
    }

    /// Common focal length of the rectified cameras, pixels.
    pub fn focal_px(&self) -> f64 {
        self.left.fx
    }

    /// `P1`: projection of points in the rectified left frame into the rectified left image.
    pub fn p1(&self) -> Matrix3x4<f64> {
        let c = &self.left;
        Matrix3x4::new(c.fx, 0.0, c.cx, 0.0, 0.0, c.fy, c.cy, 0.0, 0.0, 0.0, 1.0, 0.0)
    }

    /// `P2`: projection of points in the rectified *left* frame into the rectified right image
    /// (`P2[0,3] = −f·B`).
    pub fn p2(&self) -> Matrix3x4<f64> {
        let c = &self.right;
        Matrix3x4::new(
            c.fx,
            0.0,
            c.cx,
            -c.fx * self.baseline_m,
            0.0,
            c.fy,
            c.cy,
            0.0,
            0.0,
            0.0,
            1.0,
            0.0,
        )
    }

    /// `Q`: maps `(u, v, d, 1)` (left rectified pixel and left-to-right disparity) to homogeneous
    /// coordinates of the point in the rectified left frame.
    pub fn q(&self) -> Matrix4<f64> {
        let (f, cx1, cx2, cy, b) =
            (self.left.fx, self.left.cx, self.right.cx, self.left.cy, self.baseline_m);
        Matrix4::new(
            1.0,
            0.0,
            0.0,
            -cx1, //
            0.0,
            1.0,
            0.0,
            -cy, //
            0.0,
            0.0,
            0.0,
            f, //
            0.0,
            0.0,
            1.0 / b,
            -(cx1 - cx2) / b,
        )
    }

    /// Depth (z in the rectified left frame, metres) of a left-to-right disparity `d` in pixels:
    /// `z = f·B / (d − (cx1 − cx2))`.
    pub fn depth_from_disparity(&self, d: f64) -> f64 {
        self.focal_px() * self.baseline_m / (d - (self.left.cx - self.right.cx))
    }

    /// Pose of the rectified left frame in the raw left camera frame (`left_from_rect`), for
    /// bringing rectified-frame points back into the calibration's left camera frame.
    pub fn left_from_rect(&self) -> Isometry3<f64> {
        Isometry3::from_parts(Default::default(), self.rect_from_left.inverse().into())
    }

    /// Raw pixel of one camera -> rectified pixel of the same camera (undistort, rotate,
    /// reproject). `None` where the distortion cannot be inverted or the ray turns behind the
    /// rectified camera.
    pub fn rectify_point(&self, side: Side, raw_px: Vector2<f64>) -> Option<Vector2<f64>> {
        let q = raw_to_rect_normalized(self.raw(side), self.rect_from_cam(side), raw_px)?;
        let c = self.rectified(side);
        Some(Vector2::new(c.fx * q.x + c.cx, c.fy * q.y + c.cy))
    }

    /// Rectified pixel -> raw pixel of the same camera (ray, rotate back, distort, project): the
    /// inverse of [`Self::rectify_point`] and what the remap tables hold.
    pub fn unrectify_point(&self, side: Side, rect_px: Vector2<f64>) -> Option<Vector2<f64>> {
        let c = self.rectified(side);
        let ray = Vector3::new((rect_px.x - c.cx) / c.fx, (rect_px.y - c.cy) / c.fy, 1.0);
        self.raw(side).project(&(self.rect_from_cam(side).inverse() * ray))
    }

    /// The remap tables of one side: for each rectified pixel (row-major), the raw-image pixel
    /// it samples ([`MAP_INVALID`] where there is none). Computed on all cores.
    pub fn maps(&self, side: Side) -> RemapMaps {
        let rect = *self.rectified(side);
        let raw = *self.raw(side);
        let cam_from_rect = self.rect_from_cam(side).inverse();
        let (w, h) = (rect.width as usize, rect.height as usize);
        let mut map_x = vec![0f32; w * h];
        let mut map_y = vec![0f32; w * h];
        let m = cam_from_rect.matrix();
        let row = |y: usize, mx: &mut [f32], my: &mut [f32]| {
            let b = (y as f64 - rect.cy) / rect.fy;
            for x in 0..w {
                let a = (x as f64 - rect.cx) / rect.fx;
                let p = m * Vector3::new(a, b, 1.0);
                let (u, v) = if p.z > 1e-12 {
                    let px = raw.normalized_to_pixel(Vector2::new(p.x / p.z, p.y / p.z));
                    if px.x.is_finite() && px.y.is_finite() {
                        (px.x as f32, px.y as f32)
                    } else {
                        (MAP_INVALID, MAP_INVALID)
                    }
                } else {
                    (MAP_INVALID, MAP_INVALID)
                };
                mx[x] = u;
                my[x] = v;
            }
        };
        crate::par::par_rows2(&mut map_x, &mut map_y, w, row);
        RemapMaps {
            width: rect.width,
            height: rect.height,
            src_width: raw.width,
            src_height: raw.height,
            map_x,
            map_y,
        }
    }

    /// Fails with a clear [`Error::Mismatch`] unless `(width, height)` (of `what`, e.g. a file
    /// name) is the raw image size of `side` this rectification was made for.
    pub fn check_raw_size(&self, side: Side, width: u32, height: u32, what: &str) -> Result<()> {
        let c = self.raw(side);
        if (c.width, c.height) != (width, height) {
            return Err(Error::Mismatch(format!(
                "{what} is {width}x{height} but the calibration's {} camera is {}x{}; use the \
                 calibration made for this camera at this resolution (or resize the image to {}x{})",
                side.name(),
                c.width,
                c.height,
                c.width,
                c.height
            )));
        }
        Ok(())
    }

    /// A serialisable summary (rectified cameras, `R1`, `R2`, `P1`, `P2`, `Q` row-major, baseline).
    pub fn record(&self) -> RectificationRecord {
        fn rows<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>) -> Vec<Vec<f64>> {
            (0..R).map(|i| (0..C).map(|j| m[(i, j)]).collect()).collect()
        }
        RectificationRecord {
            left: self.left,
            right: self.right,
            focal_px: self.focal_px(),
            baseline_m: self.baseline_m,
            alpha: self.options.alpha,
            rect_from_left: rows(self.rect_from_left.matrix()),
            rect_from_right: rows(self.rect_from_right.matrix()),
            p1: rows(&self.p1()),
            p2: rows(&self.p2()),
            q: rows(&self.q()),
        }
    }
}

/// JSON form of a [`StereoRectification`] (matrices as lists of rows).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RectificationRecord {
    /// Rectified left camera.
    pub left: PinholeCamera,
    /// Rectified right camera.
    pub right: PinholeCamera,
    /// Common focal length, pixels.
    pub focal_px: f64,
    /// Baseline, metres.
    pub baseline_m: f64,
    /// The `alpha` used.
    pub alpha: f64,
    /// `R1`, row-major.
    pub rect_from_left: Vec<Vec<f64>>,
    /// `R2`, row-major.
    pub rect_from_right: Vec<Vec<f64>>,
    /// `P1` (3x4), row-major.
    pub p1: Vec<Vec<f64>>,
    /// `P2` (3x4), row-major.
    pub p2: Vec<Vec<f64>>,
    /// `Q` (4x4), row-major.
    pub q: Vec<Vec<f64>>,
}

/// Per-pixel source coordinates for a remap: output pixel `(x, y)` samples the source image at
/// `(map_x[y·width + x], map_y[y·width + x])`, as OpenCV's `remap` with two `CV_32FC1` maps.
#[derive(Debug, Clone, PartialEq)]
pub struct RemapMaps {
    /// Output width.
    pub width: u32,
    /// Output height.
    pub height: u32,
    /// Width of the source images these maps expect.
    pub src_width: u32,
    /// Height of the source images these maps expect.
    pub src_height: u32,
    /// Source x per output pixel, row-major.
    pub map_x: Vec<f32>,
    /// Source y per output pixel, row-major.
    pub map_y: Vec<f32>,
}

/// A left/right pair of images of pixel type `P`.
pub type ImagePair<P> =
    (ImageBuffer<P, Vec<<P as Pixel>::Subpixel>>, ImageBuffer<P, Vec<<P as Pixel>::Subpixel>>);

/// A rectification with both remap tables precomputed: rectifies image pairs of the calibrated
/// raw size, frame after frame.
#[derive(Debug, Clone)]
pub struct StereoRectifier {
    /// The geometry.
    pub rect: StereoRectification,
    left: RemapTable,
    right: RemapTable,
}

impl StereoRectifier {
    /// Rectifies `calib` ([`stereo_rectify`]) and precomputes both tables.
    pub fn new(calib: &StereoCalibration, opts: &RectifyOptions) -> Result<Self> {
        Self::from_rectification(stereo_rectify(calib, opts)?)
    }

    /// Precomputes both tables of an existing rectification.
    pub fn from_rectification(rect: StereoRectification) -> Result<Self> {
        let (l, r) = (rect.maps(Side::Left), rect.maps(Side::Right));
        let left = RemapTable::new(&l, rect.raw_left.width, rect.raw_left.height)?;
        let right = RemapTable::new(&r, rect.raw_right.width, rect.raw_right.height)?;
        Ok(StereoRectifier { rect, left, right })
    }

    /// The precomputed remap table of one side.
    pub fn table(&self, side: Side) -> &RemapTable {
        match side {
            Side::Left => &self.left,
            Side::Right => &self.right,
        }
    }

    /// Rectifies one raw image of `side`; `what` names it in errors (e.g. the file name).
    pub fn rectify<P>(
        &self,
        side: Side,
        img: &ImageBuffer<P, Vec<P::Subpixel>>,
        what: &str,
    ) -> Result<ImageBuffer<P, Vec<P::Subpixel>>>
    where
        P: Pixel,
        P::Subpixel: RemapSample,
    {
        self.rect.check_raw_size(side, img.width(), img.height(), what)?;
        match side {
            Side::Left => self.left.apply(img),
            Side::Right => self.right.apply(img),
        }
    }

    /// Rectifies a raw pair (both images checked against the calibration's sizes).
    pub fn rectify_pair<P>(
        &self,
        left: &ImageBuffer<P, Vec<P::Subpixel>>,
        right: &ImageBuffer<P, Vec<P::Subpixel>>,
    ) -> Result<ImagePair<P>>
    where
        P: Pixel,
        P::Subpixel: RemapSample,
    {
        Ok((
            self.rectify(Side::Left, left, "left image")?,
            self.rectify(Side::Right, right, "right image")?,
        ))
    }
}

/// Vertical disparity statistics at one depth, from [`vertical_disparity`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct VerticalDisparity {
    /// Depth of the test points (z in the left camera frame), metres.
    pub depth_m: f64,
    /// Number of points seen by both cameras and rectified.
    pub points: usize,
    /// RMS of `v_left − v_right` over the points, rectified pixels.
    pub rms_px: f64,
    /// Largest `|v_left − v_right|`, rectified pixels.
    pub max_px: f64,
}

/// Measures how far true correspondences are from sharing a rectified row: a grid of
/// `grid.0 × grid.1` pixels over the left image is back-projected through the *exact* left model
/// onto the plane `z = depth_m` (left camera frame), each point is projected through the exact
/// right model (placed by `left_from_right_exact`), both raw pixels are rectified with `rect`
/// (made from an approximate calibration), and `v_left − v_right` is collected.
///
/// For exact central cameras whose calibration is `rect`'s, the result is zero up to rounding;
/// for refractive housings rectified with a central approximation it is the residual the matcher
/// must tolerate. Points outside either raw image are skipped.
pub fn vertical_disparity(
    left_exact: &dyn CameraModel,
    right_exact: &dyn CameraModel,
    left_from_right_exact: &Isometry3<f64>,
    rect: &StereoRectification,
    depth_m: f64,
    grid: (usize, usize),
) -> Result<VerticalDisparity> {
    crate::error::ensure_positive("depth_m", depth_m)?;
    let (lw, lh) = left_exact.image_size();
    let (rw, rh) = right_exact.image_size();
    let right_from_left = left_from_right_exact.inverse();
    let inside = |p: &Vector2<f64>, w: u32, h: u32| {
        p.x >= 0.0 && p.y >= 0.0 && p.x <= (w - 1) as f64 && p.y <= (h - 1) as f64
    };
    let (gx, gy) = (grid.0.max(2), grid.1.max(2));
    let (mut n, mut sum2, mut max) = (0usize, 0.0f64, 0.0f64);
    for j in 0..gy {
        for i in 0..gx {
            let pl = Vector2::new(
                i as f64 / (gx - 1) as f64 * (lw - 1) as f64,
                j as f64 / (gy - 1) as f64 * (lh - 1) as f64,
            );
            let Some(ray) = left_exact.backproject(pl) else { continue };
            let Some(t) = ray.intersect_plane(&Vector3::z(), depth_m) else { continue };
            let x = ray.at(t);
            let Some(pr) =
                right_exact.project(&(right_from_left * nalgebra::Point3::from(x)).coords)
            else {
                continue;
            };
            if !inside(&pr, rw, rh) {
                continue;
            }
            let (Some(ql), Some(qr)) =
                (rect.rectify_point(Side::Left, pl), rect.rectify_point(Side::Right, pr))
            else {
                continue;
            };
            let dv = ql.y - qr.y;
            n += 1;
            sum2 += dv * dv;
            max = max.max(dv.abs());
        }
    }
    if n == 0 {
        return Err(Error::Numerical(format!(
            "no grid point at depth {depth_m} m is seen by both cameras"
        )));
    }
    Ok(VerticalDisparity { depth_m, points: n, rms_px: (sum2 / n as f64).sqrt(), max_px: max })
}

/// [`vertical_disparity`] of a physical (exact, refractive) rig rectified with the approximate
/// central calibration `approx`, at each of `depths_m`: the residual row misalignment of true
/// correspondences that remains under water when rectifying with a calibration made at one depth.
pub fn vertical_disparity_vs_depth(
    phys: &PhysicalRig,
    approx: &StereoCalibration,
    opts: &RectifyOptions,
    depths_m: &[f64],
    grid: (usize, usize),
) -> Result<Vec<VerticalDisparity>> {
    let rect = stereo_rectify(approx, opts)?;
    depths_m
        .iter()
        .map(|&d| {
            vertical_disparity(&phys.left, &phys.right, &phys.left_from_right, &rect, d, grid)
        })
        .collect()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::camera::Distortion;
    use crate::remap::remap;
    use crate::rng::Rng;
    use image::{ImageBuffer, Luma};
    use nalgebra::{Point3, Translation3, UnitQuaternion, Vector4};

    /// A slightly converging pair with different intrinsics and lens distortion, 320x240.
    pub(crate) fn calib() -> StereoCalibration {
        let left = PinholeCamera {
            width: 320,
            height: 240,
            fx: 300.0,
            fy: 301.0,
            cx: 161.0,
            cy: 118.5,
            distortion: Distortion { k1: -0.12, k2: 0.03, p1: 0.0008, p2: -0.0005, k3: 0.0 },
        };
        let right = PinholeCamera {
            width: 320,
            height: 240,
            fx: 305.0,
            fy: 304.0,
            cx: 158.0,
            cy: 121.0,
            distortion: Distortion { k1: -0.10, k2: 0.02, p1: -0.0004, p2: 0.0006, k3: 0.0 },
        };
        let rot = UnitQuaternion::from_euler_angles(0.01, -0.06, 0.008);
        StereoCalibration {
            depth_m: None,
            left,
            right,
            left_from_right: Isometry3::from_parts(Translation3::new(0.12, 0.004, -0.003), rot),
            rms_px: None,
            uncertainty: None,
        }
    }

    /// Random points in front of the rig that both raw cameras see.
    fn visible_points(
        c: &StereoCalibration,
        n: usize,
    ) -> Vec<(Vector3<f64>, Vector2<f64>, Vector2<f64>)> {
        let mut rng = Rng::new(7);
        let right_from_left = c.left_from_right.inverse();
        let inside = |p: &Vector2<f64>| p.x >= 0.0 && p.y >= 0.0 && p.x <= 319.0 && p.y <= 239.0;
        let mut out = Vec::new();
        while out.len() < n {
            let z = rng.range(0.4, 4.0);
            let x = Vector3::new(rng.range(-0.6, 0.6) * z, rng.range(-0.45, 0.45) * z, z);
            let pl = c.left.project(&x).unwrap();
            let Some(pr) = c.right.project(&(right_from_left * Point3::from(x)).coords) else {
                continue;
            };
            if inside(&pl) && inside(&pr) {
                out.push((x, pl, pr));
            }
        }
        out
    }

    /// Bouguet identities: R2·R·R1ᵀ = I and R2·T = (−B, 0, 0), to 1e-12.
    #[test]
    fn rectified_frames_are_parallel_with_baseline_along_x() {
        let c = calib();
        let r = stereo_rectify(&c, &RectifyOptions::default()).unwrap();
        let rl = c.left_from_right.inverse();
        let rot = rl.rotation.to_rotation_matrix();
        let id = r.rect_from_right * rot * r.rect_from_left.inverse();
        assert!((id.matrix() - Matrix3x4::identity().fixed_view::<3, 3>(0, 0)).abs().max() < 1e-12);
        let t = r.rect_from_right * rl.translation.vector;
        assert!((t - Vector3::new(-r.baseline_m, 0.0, 0.0)).norm() < 1e-12, "{t:?}");
        assert!((r.baseline_m - c.baseline_m()).abs() < 1e-15);
        assert_eq!(r.left.cy, r.right.cy);
        assert_eq!(r.left.cx, r.right.cx, "zero_disparity is the default");
    }

    /// Property (a): true correspondences of exact pinhole cameras share a rectified row:
    /// vertical disparity < 1e-6 px RMS, and the disparity is positive and gives the depth through
    /// Q to 1e-9 relative (with and without a shared principal point).
    #[test]
    fn exact_correspondences_have_no_vertical_disparity_and_q_gives_depth() {
        let c = calib();
        for zero_disparity in [true, false] {
            let r = stereo_rectify(&c, &RectifyOptions { zero_disparity, ..Default::default() })
                .unwrap();
            let mut sum2 = 0.0;
            let pts = visible_points(&c, 200);
            for (x, pl, pr) in &pts {
                let ql = r.rectify_point(Side::Left, *pl).unwrap();
                let qr = r.rectify_point(Side::Right, *pr).unwrap();
                sum2 += (ql.y - qr.y).powi(2);
                let d = ql.x - qr.x;
                let x_rect = r.rect_from_left * x;
                if zero_disparity {
                    assert!(d > 0.0);
                }
                let z = r.depth_from_disparity(d);
                assert!((z - x_rect.z).abs() < 1e-9 * x_rect.z, "{z} vs {}", x_rect.z);
                let h = r.q() * Vector4::new(ql.x, ql.y, d, 1.0);
                assert!((h.xyz() / h.w - x_rect).norm() < 1e-9 * x_rect.z);
                // P1 and P2 project the rectified-left point onto the rectified pixels.
                let p1 = r.p1() * x_rect.push(1.0);
                let p2 = r.p2() * x_rect.push(1.0);
                assert!((p1.xy() / p1.z - ql).norm() < 1e-7 && (p2.xy() / p2.z - qr).norm() < 1e-7);
            }
            let rms = (sum2 / pts.len() as f64).sqrt();
            assert!(rms < 1e-6, "vertical disparity RMS {rms}");
            // The measuring function agrees when the exact model is the calibration itself.
            let v = vertical_disparity(&c.left, &c.right, &c.left_from_right, &r, 1.2, (15, 11))
                .unwrap();
            assert!(v.points > 50 && v.rms_px < 1e-6 && v.max_px < 1e-5, "{v:?}");
        }
    }

    /// Property (b): unrectify_point(rectify_point(p)) = p within 1e-6 px over the raw image of
    /// both cameras, and the maps hold unrectify_point within f32 rounding (1e-3 px).
    #[test]
    fn rectify_point_round_trips_and_maps_agree() {
        let c = calib();
        let r = stereo_rectify(&c, &RectifyOptions { alpha: 0.5, ..Default::default() }).unwrap();
        for side in [Side::Left, Side::Right] {
            for j in 0..=12 {
                for i in 0..=16 {
                    let p = Vector2::new(i as f64 * 319.0 / 16.0, j as f64 * 239.0 / 12.0);
                    let q = r.rectify_point(side, p).unwrap();
                    let back = r.unrectify_point(side, q).unwrap();
                    assert!((back - p).norm() < 1e-6, "{side:?} {p:?} -> {q:?} -> {back:?}");
                }
            }
            let maps = r.maps(side);
            for &(x, y) in &[(0usize, 0usize), (100, 50), (319, 239), (200, 170)] {
                let m =
                    Vector2::new(maps.map_x[y * 320 + x] as f64, maps.map_y[y * 320 + x] as f64);
                let u = r.unrectify_point(side, Vector2::new(x as f64, y as f64)).unwrap();
                assert!((m - u).norm() < 1e-3);
            }
        }
    }

    /// alpha = 0: every rectified pixel of both cameras has a source pixel (maps inside the raw
    /// image, 0.5 px slack); alpha = 1: every raw border pixel lands inside the rectified image
    /// (1 px slack for the border sampling), and f shrinks.
    #[test]
    fn alpha_zero_keeps_only_valid_pixels_and_alpha_one_keeps_all() {
        let c = calib();
        let r0 = stereo_rectify(&c, &RectifyOptions { alpha: 0.0, ..Default::default() }).unwrap();
        for side in [Side::Left, Side::Right] {
            let m = r0.maps(side);
            for (&x, &y) in m.map_x.iter().zip(&m.map_y) {
                assert!(x > -0.5 && y > -0.5 && x < 319.5 && y < 239.5, "{side:?}: ({x}, {y})");
            }
        }
        let r1 = stereo_rectify(&c, &RectifyOptions { alpha: 1.0, ..Default::default() }).unwrap();
        assert!(r1.focal_px() < r0.focal_px());
        for side in [Side::Left, Side::Right] {
            for k in 0..=200 {
                let t = k as f64 / 200.0;
                for p in [
                    Vector2::new(t * 319.0, 0.0),
                    Vector2::new(t * 319.0, 239.0),
                    Vector2::new(0.0, t * 239.0),
                    Vector2::new(319.0, t * 239.0),
                ] {
                    let q = r1.rectify_point(side, p).unwrap();
                    assert!(
                        q.x > -1.0 && q.y > -1.0 && q.x < 320.0 && q.y < 240.0,
                        "{side:?}: {p:?} -> {q:?}"
                    );
                }
            }
        }
    }

    /// Bad input gives errors that name the problem: alpha out of range, right camera on the
    /// left, image size mismatch naming both sizes.
    #[test]
    fn errors_name_the_input_and_the_fix() {
        let mut c = calib();
        let e = stereo_rectify(&c, &RectifyOptions { alpha: 1.5, ..Default::default() })
            .unwrap_err()
            .to_string();
        assert!(e.contains("alpha"), "{e}");
        let r = stereo_rectify(&c, &RectifyOptions::default()).unwrap();
        let e = r.check_raw_size(Side::Right, 640, 480, "R.png").unwrap_err().to_string();
        assert!(e.contains("R.png") && e.contains("640x480") && e.contains("320x240"), "{e}");
        c.left_from_right = c.left_from_right.inverse();
        let e = stereo_rectify(&c, &RectifyOptions::default()).unwrap_err().to_string();
        assert!(e.contains("Swap left and right"), "{e}");
    }

    /// Property (a) on images: Gaussian dots rendered into both raw 16-bit images at the true
    /// projections, rectified by remap, have centroids whose vertical disparity is < 0.05 px RMS.
    #[test]
    fn rectified_images_of_true_points_share_rows() {
        let c = calib();
        let rect = StereoRectifier::new(&c, &RectifyOptions::default()).unwrap();
        let pts: Vec<_> = visible_points(&c, 400)
            .into_iter()
            .filter(|(_, pl, pr)| {
                [pl, pr].iter().all(|p| p.x > 30.0 && p.x < 290.0 && p.y > 30.0 && p.y < 210.0)
            })
            .take(6)
            .collect();
        let sigma = 1.6;
        let render = |centre: Vector2<f64>| {
            ImageBuffer::<Luma<u16>, Vec<u16>>::from_fn(320, 240, |x, y| {
                let d2 = (x as f64 - centre.x).powi(2) + (y as f64 - centre.y).powi(2);
                Luma([(60000.0 * (-d2 / (2.0 * sigma * sigma)).exp()).round() as u16])
            })
        };
        let centroid = |img: &ImageBuffer<Luma<u16>, Vec<u16>>, guess: Vector2<f64>| {
            let (mut s, mut sx, mut sy) = (0.0, 0.0, 0.0);
            for y in (guess.y as i64 - 7)..=(guess.y as i64 + 7) {
                for x in (guess.x as i64 - 7)..=(guess.x as i64 + 7) {
                    let v = img.get_pixel(x as u32, y as u32)[0] as f64;
                    s += v;
                    sx += v * x as f64;
                    sy += v * y as f64;
                }
            }
            Vector2::new(sx / s, sy / s)
        };
        let mut sum2 = 0.0;
        for (_, pl, pr) in &pts {
            let (l, r) = rect.rectify_pair(&render(*pl), &render(*pr)).unwrap();
            let gl = rect.rect.rectify_point(Side::Left, *pl).unwrap();
            let gr = rect.rect.rectify_point(Side::Right, *pr).unwrap();
            let (cl, cr) = (centroid(&l, gl), centroid(&r, gr));
            sum2 += (cl.y - cr.y).powi(2);
        }
        let rms = (sum2 / pts.len() as f64).sqrt();
        assert!(pts.len() == 6 && rms < 0.05, "vertical disparity of rectified dots {rms} px RMS");
        // Plain float-map remap gives the same images as the precomputed table.
        let img = render(pts[0].1);
        assert_eq!(
            remap(&img, &rect.rect.maps(Side::Left)).unwrap(),
            rect.rectify(Side::Left, &img, "x").unwrap()
        );
    }

    /// Under water (built-in `housing` rig, exact refraction) rectified with the central fit at 0.6
    /// m: vertical disparity is small at the calibration depth (< 0.05 px max; measured 0.02) and
    /// larger away from it (1.2 m > 0.6 m); with the port removed (exact pinhole, in air) and the
    /// in-air cameras as calibration it is zero (< 1e-6 px).
    #[test]
    fn underwater_vertical_disparity_grows_away_from_calibration_depth() {
        let rig = crate::presets::builtin_rig("housing").unwrap();
        let phys = rig.physical.unwrap();
        let opts = crate::analysis::AnalysisOptions {
            calib_depth_m: 0.6,
            range_m: (0.6, 0.6),
            fit_grid: (9, 7),
            eval_grid: (3, 3),
            ..Default::default()
        };
        let approx = crate::analysis::analyze(&phys, &opts).unwrap().calibration;
        let v = vertical_disparity_vs_depth(
            &phys,
            &approx,
            &RectifyOptions::default(),
            &[0.6, 1.2],
            (9, 7),
        )
        .unwrap();
        assert!(v[0].max_px < 0.05 && v[1].rms_px > v[0].rms_px, "{v:?}");
        let mut air = phys;
        air.left.port = None;
        air.right.port = None;
        let calib = StereoCalibration {
            depth_m: None,
            left: air.left.camera,
            right: air.right.camera,
            left_from_right: air.left_from_right,
            rms_px: None,
            uncertainty: None,
        };
        let v = vertical_disparity_vs_depth(
            &air,
            &calib,
            &RectifyOptions::default(),
            &[0.5, 2.0],
            (9, 7),
        )
        .unwrap();
        assert!(v.iter().all(|r| r.max_px < 1e-6 && r.points > 20), "{v:?}");
    }
}
