//! Frame sources: MCAP recordings ([`McapSource`]) and folders of PNG pairs ([`FolderSource`]).
//!
//! A source yields [`SourceEvent`]s: camera frames (left or right, with their stamp and their
//! still-encoded image), target masks, ground truth, calibration and the rig. Decoding the
//! pixels is left to the consumer ([`ImagePayload::decode`]), so that a reader can run ahead of
//! the (parallel) decoding and frames outside a segment are never decoded.
//!
//! # Topics of an MCAP recording
//!
//! Camera images are messages with schema `foxglove.RawImage`, `foxglove.CompressedImage` (PNG)
//! or `sensor_msgs/msg/Image` (ROS 2, CDR) on a topic that names the camera: one containing
//! `left` and one containing `right` (e.g. `/left/image`, `/stereo/right/image_raw`), unless
//! [`SourceOptions::left_topic`] / [`SourceOptions::right_topic`] name them. An image topic that
//! also contains `mask` carries that camera's target mask (stamped like its image). A frame's
//! stamp is the message's own `timestamp` (or ROS header stamp) when set, else its log time.
//!
//! The rig comes from an attachment named `rig.json` (a uw rig file) or, failing that, from a
//! pair of `foxglove.CameraCalibration` messages on `left` / `right` topics
//! ([`crate::msgs::stereo_from_calibrations`]). Ground truth written by `uw-recon synth
//! sequence`: `/truth/disparity` (`RawImage` `32FC1`, rectified left frame), `/truth/mesh`
//! (`SceneUpdate`, left camera frame), stamped with the left frame's stamp.

use crate::error::{CaptureError, Result};
use crate::msgs::{self, Decoded, ImageLimits};
use crate::reader::{Item, McapMessage, ReadOptions, RecordingReader};
use foxglove::messages::{CameraCalibration, CompressedImage, RawImage, SceneUpdate};
use std::io::Read;
use std::path::{Path, PathBuf};
use uw_core::mesh::TriMesh;
use uw_core::pfm::FloatImage;
use uw_core::rectify::Side;
use uw_core::rig::Rig;

/// An image still in its recorded encoding.
#[derive(Debug, Clone, PartialEq)]
pub enum ImagePayload {
    /// A Foxglove `RawImage` message.
    Raw(RawImage),
    /// A Foxglove `CompressedImage` message.
    Compressed(CompressedImage),
    /// A ROS 2 `sensor_msgs/msg/Image` in CDR.
    Ros2(Vec<u8>),
    /// PNG file bytes.
    Png(Vec<u8>),
    /// An image already decoded (frames pushed by the server, folder sources).
    Decoded(Decoded),
}

impl ImagePayload {
    /// Decodes the pixels (bounded by `limits`); `what` names the frame in errors.
    pub fn decode(&self, limits: &ImageLimits, what: &str) -> Result<Decoded> {
        match self {
            ImagePayload::Raw(m) => msgs::decode_raw_image(m, limits, what),
            ImagePayload::Compressed(m) => msgs::decode_compressed_image(m, limits, what),
            ImagePayload::Ros2(b) => msgs::decode_ros2_image(b, limits, what).map(|(_, _, d)| d),
            ImagePayload::Png(b) => msgs::decode_png(b, limits, what),
            ImagePayload::Decoded(d) => Ok(d.clone()),
        }
    }

    /// Bytes held.
    pub fn len(&self) -> usize {
        match self {
            ImagePayload::Raw(m) => m.data.len(),
            ImagePayload::Compressed(m) => m.data.len(),
            ImagePayload::Ros2(b) | ImagePayload::Png(b) => b.len(),
            ImagePayload::Decoded(d) => {
                let (w, h) = d.dimensions();
                w as usize * h as usize * 3
            }
        }
    }

    /// Whether it holds no bytes.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// One camera frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Its camera.
    pub side: Side,
    /// Capture stamp, ns since the epoch.
    pub stamp_ns: u64,
    /// Where it came from (topic or file), for messages.
    pub origin: String,
    /// The image.
    pub image: ImagePayload,
}

/// Ground truth of one left frame (by its stamp).
#[derive(Debug, Clone, PartialEq)]
pub enum Truth {
    /// Disparity in the rectified left frame of the rig's calibration.
    Disparity(FloatImage),
    /// The target surface, left camera frame.
    Mesh(TriMesh),
}

/// What a source yields, in recording order.
#[derive(Debug, Clone, PartialEq)]
pub enum SourceEvent {
    /// A camera image.
    Frame(Frame),
    /// A target mask of a camera (non-zero = target), stamped like its image.
    Mask(Frame),
    /// Ground truth of the left frame stamped `stamp_ns`.
    Truth {
        /// Stamp of the left frame it belongs to.
        stamp_ns: u64,
        /// The truth.
        truth: Box<Truth>,
    },
    /// The rig (from an attachment or calibration messages).
    Rig(Box<Rig>),
    /// A message that could not be used (undecodable calibration or truth, unknown channel):
    /// reported, skipped, and reading goes on.
    Skipped(String),
}

/// Options of [`McapSource`].
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SourceOptions {
    /// Topic of the left images (default: the image topic containing `left` and not `mask`).
    pub left_topic: Option<String>,
    /// Topic of the right images.
    pub right_topic: Option<String>,
    /// Reader limits.
    pub read: ReadOptions,
}

/// The kind of an image topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    Image(Side),
    Mask(Side),
}

/// Camera frames (and masks, truth, rig) of an MCAP recording; see the module documentation.
#[derive(Debug)]
pub struct McapSource<R> {
    reader: RecordingReader<R>,
    options: SourceOptions,
    calibrations: [Option<CameraCalibration>; 2],
    rig_sent: bool,
}

impl McapSource<std::io::BufReader<std::fs::File>> {
    /// Opens a recording file.
    pub fn open(path: &Path, options: SourceOptions) -> Result<Self> {
        let reader = RecordingReader::open(path, options.read)?;
        Ok(McapSource { reader, options, calibrations: [None, None], rig_sent: false })
    }
}

impl<R: Read> McapSource<R> {
    /// A source over any reader (`name` names it in messages).
    pub fn new(source: R, name: &Path, options: SourceOptions) -> Self {
        McapSource {
            reader: RecordingReader::new(source, name, options.read),
            options,
            calibrations: [None, None],
            rig_sent: false,
        }
    }

    /// The underlying reader (its damage report once the source is exhausted).
    pub fn reader(&self) -> &RecordingReader<R> {
        &self.reader
    }

    fn role(&self, topic: &str) -> Option<Role> {
        let t = topic.to_ascii_lowercase();
        for (side, explicit) in
            [(Side::Left, &self.options.left_topic), (Side::Right, &self.options.right_topic)]
        {
            if let Some(name) = explicit
                && topic == name
            {
                return Some(Role::Image(side));
            }
        }
        let side = if t.contains("left") {
            Side::Left
        } else if t.contains("right") {
            Side::Right
        } else {
            return None;
        };
        if t.contains("mask") {
            return Some(Role::Mask(side));
        }
        let explicit =
            if side == Side::Left { &self.options.left_topic } else { &self.options.right_topic };
        match explicit {
            Some(_) => None, // another topic is that camera's
            None => Some(Role::Image(side)),
        }
    }

    fn image(&self, m: &McapMessage) -> Option<Result<(u64, ImagePayload)>> {
        let what = m.describe();
        let stamp = |t: Option<&foxglove::messages::Timestamp>| {
            t.map(msgs::nanos).filter(|&n| n > 0).unwrap_or(m.log_time)
        };
        Some(match m.channel.schema_name.as_str() {
            "foxglove.RawImage" => msgs::decode::<RawImage>(&m.data, &what)
                .map(|r| (stamp(r.timestamp.as_ref()), ImagePayload::Raw(r))),
            "foxglove.CompressedImage" => msgs::decode::<CompressedImage>(&m.data, &what)
                .map(|c| (stamp(c.timestamp.as_ref()), ImagePayload::Compressed(c))),
            "sensor_msgs/msg/Image" => {
                // The stamp is in the header; parse it without decoding the pixels.
                match msgs::decode_ros2_image(
                    &m.data,
                    &ImageLimits { max_side_px: u32::MAX, max_pixels: u64::MAX },
                    &what,
                ) {
                    Ok((s, _, _)) => {
                        Ok((if s > 0 { s } else { m.log_time }, ImagePayload::Ros2(m.data.clone())))
                    }
                    Err(e) => Err(e),
                }
            }
            _ => return None,
        })
    }

    fn event(&mut self, m: McapMessage) -> Option<SourceEvent> {
        let what = m.describe();
        let topic = m.channel.topic.clone();
        let schema = m.channel.schema_name.as_str();
        if schema == "foxglove.CameraCalibration" {
            let side = self.role(&topic).map(|r| match r {
                Role::Image(s) | Role::Mask(s) => s,
            });
            let side = side?;
            match msgs::decode::<CameraCalibration>(&m.data, &what) {
                Ok(c) => {
                    self.calibrations[if side == Side::Left { 0 } else { 1 }] = Some(c);
                    return self.rig_from_calibrations();
                }
                Err(e) => return Some(SourceEvent::Skipped(e.to_string())),
            }
        }
        if topic == "/truth/disparity" || topic == "/truth/mesh" {
            let truth = if schema == "foxglove.RawImage" {
                msgs::decode::<RawImage>(&m.data, &what).and_then(|r| {
                    let stamp = r.timestamp.as_ref().map(msgs::nanos).unwrap_or(m.log_time);
                    match msgs::decode_raw_image(&r, &ImageLimits::default(), &what)? {
                        Decoded::Float(f) => Ok((stamp, Truth::Disparity(f))),
                        _ => Err(CaptureError::decode(&what, "truth disparity must be 32FC1")),
                    }
                })
            } else if schema == "foxglove.SceneUpdate" {
                msgs::decode::<SceneUpdate>(&m.data, &what).and_then(|u| {
                    let stamp = u
                        .entities
                        .first()
                        .and_then(|e| e.timestamp.as_ref())
                        .map(msgs::nanos)
                        .unwrap_or(m.log_time);
                    Ok((stamp, Truth::Mesh(msgs::mesh_from_scene_update(&u, &what)?)))
                })
            } else {
                Err(CaptureError::decode(
                    &what,
                    format!("unexpected schema {schema:?} for ground truth"),
                ))
            };
            return Some(match truth {
                Ok((stamp_ns, truth)) => SourceEvent::Truth { stamp_ns, truth: Box::new(truth) },
                Err(e) => SourceEvent::Skipped(e.to_string()),
            });
        }
        let role = self.role(&topic)?;
        let (stamp_ns, image) = match self.image(&m)? {
            Ok(v) => v,
            Err(e) => return Some(SourceEvent::Skipped(format!("corrupt frame skipped: {e}"))),
        };
        Some(match role {
            Role::Image(side) => SourceEvent::Frame(Frame { side, stamp_ns, origin: what, image }),
            Role::Mask(side) => SourceEvent::Mask(Frame { side, stamp_ns, origin: what, image }),
        })
    }

    fn rig_from_calibrations(&mut self) -> Option<SourceEvent> {
        if self.rig_sent {
            return None;
        }
        let (Some(l), Some(r)) = (&self.calibrations[0], &self.calibrations[1]) else {
            return None;
        };
        Some(match msgs::stereo_from_calibrations(l, r, None) {
            Ok(c) => {
                self.rig_sent = true;
                let mut rig = Rig::new("from calibration messages");
                rig.calibrations = vec![c];
                SourceEvent::Rig(Box::new(rig))
            }
            Err(e) => SourceEvent::Skipped(format!("calibration messages not usable: {e}")),
        })
    }
}

impl<R: Read> Iterator for McapSource<R> {
    type Item = SourceEvent;

    fn next(&mut self) -> Option<SourceEvent> {
        loop {
            match self.reader.next()? {
                Item::Message(m) => {
                    if let Some(e) = self.event(m) {
                        return Some(e);
                    }
                }
                Item::Attachment(a) if a.name == "rig.json" => {
                    let text = String::from_utf8_lossy(&a.data);
                    return Some(match Rig::from_json(&text, Path::new("rig.json attachment")) {
                        Ok(rig) => {
                            self.rig_sent = true;
                            SourceEvent::Rig(Box::new(rig))
                        }
                        Err(e) => SourceEvent::Skipped(e.to_string()),
                    });
                }
                Item::Attachment(_) => {}
                Item::Skipped { reason } => return Some(SourceEvent::Skipped(reason)),
            }
        }
    }
}

/// Frames of a folder of PNG pairs: `left_NNN.png` / `right_NNN.png` (any number of digits, the
/// same `NNN` for one pair), optional masks `mask_left_NNN.png` / `mask_right_NNN.png`, and a
/// `rig.json`. Frame `NNN` is stamped `NNN / fps` seconds. Files are read as they are yielded;
/// one that cannot be read is reported ([`SourceEvent::Skipped`]) and the rest go on.
#[derive(Debug)]
pub struct FolderSource {
    rig: Option<Rig>,
    fps: f64,
    files: std::vec::IntoIter<(u64, u8, PathBuf)>,
}

impl FolderSource {
    /// Lists `dir` and reads its `rig.json` (if any).
    pub fn open(dir: &Path, fps: f64) -> Result<Self> {
        if !(fps.is_finite() && fps > 0.0) {
            return Err(CaptureError::Input(format!("--fps must be a positive number, got {fps}")));
        }
        let entries = std::fs::read_dir(dir).map_err(|e| CaptureError::io(dir, e))?;
        let mut files: Vec<(u64, u8, PathBuf)> = Vec::new();
        for e in entries {
            let p = e.map_err(|e| CaptureError::io(dir, e))?.path();
            let Some(name) = p.file_name().and_then(|n| n.to_str()) else { continue };
            let Some(stem) = name.strip_suffix(".png") else { continue };
            for (prefix, kind) in
                [("mask_left_", 2u8), ("mask_right_", 3), ("left_", 0), ("right_", 1)]
            {
                if let Some(num) = stem.strip_prefix(prefix) {
                    if let Ok(n) = num.parse::<u64>() {
                        files.push((n, kind, p.clone()));
                    }
                    break;
                }
            }
        }
        if !files.iter().any(|f| f.1 == 0) {
            return Err(CaptureError::Input(format!(
                "{}: no left_NNN.png images; a folder source holds left_NNN.png / right_NNN.png pairs",
                dir.display()
            )));
        }
        // Masks before their images, left before right, in frame order.
        files.sort_by_key(|f| (f.0, [2, 3, 0, 1][f.1 as usize]));
        let rig_path = dir.join("rig.json");
        let rig = if rig_path.is_file() { Some(Rig::load(&rig_path)?) } else { None };
        Ok(FolderSource { rig, fps, files: files.into_iter() })
    }
}

impl Iterator for FolderSource {
    type Item = SourceEvent;
    fn next(&mut self) -> Option<SourceEvent> {
        if let Some(rig) = self.rig.take() {
            return Some(SourceEvent::Rig(Box::new(rig)));
        }
        let (n, kind, path) = self.files.next()?;
        let bytes = match std::fs::read(&path) {
            Ok(b) => b,
            Err(e) => return Some(SourceEvent::Skipped(format!("{}: {e}", path.display()))),
        };
        let side = if kind % 2 == 0 { Side::Left } else { Side::Right };
        let stamp_ns = (n as f64 * 1e9 / self.fps).round() as u64;
        let f = Frame {
            side,
            stamp_ns,
            origin: path.display().to_string(),
            image: ImagePayload::Png(bytes),
        };
        Some(if kind >= 2 { SourceEvent::Mask(f) } else { SourceEvent::Frame(f) })
    }
}
