//! Writing a simulated sequence ([`uw_sim::sequence`]) as an MCAP recording of two cameras, with
//! per-frame ground truth: what `uw-recon synth sequence` and `uwcore.synth_sequence` write.
//!
//! Topics (log time = the camera's stamp): `/left/image`, `/right/image` (`foxglove.CompressedImage`,
//! PNG), `/left/mask`, `/right/mask` (the simulator's target masks, PNG, stamped like their
//! image), `/left/calibration`, `/right/calibration` (`foxglove.CameraCalibration`, once), and the
//! truth of each left frame: `/truth/disparity` (`RawImage` `32FC1`, rectified left frame, NaN
//! off the target), `/truth/mesh` (`SceneUpdate`, left camera frame), `/truth/pose`
//! (`FrameTransforms` `camera_left` → `fish`), `/truth/frame` (JSON: index, time, wave phase,
//! both stamps). The rig (with the central calibration the simulator fits) is attached as
//! `rig.json`. A camera that drops a frame writes neither its image nor its mask.

use crate::error::{CaptureError, Result};
use crate::msgs;
use crate::sink::{McapSink, SinkOptions};
use foxglove::messages::FrameTransforms;
use image::DynamicImage;
use std::path::{Path, PathBuf};
use std::time::Instant;
use uw_core::rig::Rig;
use uw_sim::sequence::SequenceSpec;

/// What [`write_sequence`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceSummary {
    /// The recording.
    pub path: PathBuf,
    /// Frames rendered.
    pub frames: usize,
    /// Frames the left camera dropped.
    pub dropped_left: usize,
    /// Frames the right camera dropped.
    pub dropped_right: usize,
    /// Messages written.
    pub messages: u64,
    /// Bytes of the recording.
    pub bytes: u64,
    /// Seconds spent rendering.
    pub render_seconds: f64,
    /// Seconds in all.
    pub seconds: f64,
}

/// Renders every frame of `spec` with `rig` and writes the recording to `path`; `progress`
/// gets the number of frames done.
pub fn write_sequence(
    spec: &SequenceSpec,
    rig: &Rig,
    path: &Path,
    progress: &mut dyn FnMut(usize),
) -> Result<SequenceSummary> {
    spec.validate()?;
    let stamps = spec.stamps();
    let t0 = Instant::now();
    let mut sink = McapSink::create(path, SinkOptions::default())?;
    let (mut dropped_left, mut dropped_right) = (0usize, 0usize);
    let mut render_seconds = 0.0;
    let png = |img: DynamicImage, t: u64, frame: &str| msgs::png_image(&img, t, frame);
    for (i, st) in stamps.iter().enumerate() {
        let tr = Instant::now();
        let f = spec.render_frame(rig, i)?;
        render_seconds += tr.elapsed().as_secs_f64();
        let r = &f.render;
        let nominal = spec.start_ns + (i as f64 * 1e9 / spec.fps).round() as u64;
        if i == 0 {
            sink.attach_rig(&r.rig, nominal)?;
            let rect = r.rectifier.as_ref().ok_or_else(|| {
                CaptureError::Input("the simulator did not rectify its render".into())
            })?;
            let (cl, cr) = msgs::calibration_messages(&rect.rect, nominal);
            sink.log("/left/calibration", &cl, nominal)?;
            sink.log("/right/calibration", &cr, nominal)?;
        }
        if let Some(t) = st.left_ns {
            sink.log(
                "/left/mask",
                &png(DynamicImage::ImageLuma8(r.mask.clone()), t, "camera_left")?,
                t,
            )?;
            if let Some(d) = &r.disparity {
                sink.log("/truth/disparity", &msgs::raw_f32(d, t, "rectified_left"), t)?;
            }
            sink.log(
                "/truth/mesh",
                &msgs::scene_update(&r.mesh, "fish_truth", t, "camera_left", [0.3, 0.8, 0.4, 0.6]),
                t,
            )?;
            let tf = FrameTransforms {
                transforms: vec![msgs::frame_transform(
                    "camera_left",
                    "fish",
                    &f.left_from_fish,
                    t,
                )],
            };
            sink.log("/truth/pose", &tf, t)?;
            let meta = serde_json::json!({"index": i, "time_s": f.time_s, "wave_phase": f.wave_phase, "left_stamp_ns": st.left_ns, "right_stamp_ns": st.right_ns});
            sink.log_json("/truth/frame", "uw.SequenceFrame", &meta, t)?;
            sink.log(
                "/left/image",
                &png(DynamicImage::ImageRgb8(r.left.clone()), t, "camera_left")?,
                t,
            )?;
        } else {
            dropped_left += 1;
        }
        if let Some(t) = st.right_ns {
            sink.log(
                "/right/mask",
                &png(DynamicImage::ImageLuma8(r.mask_right.clone()), t, "camera_right")?,
                t,
            )?;
            sink.log(
                "/right/image",
                &png(DynamicImage::ImageRgb8(r.right.clone()), t, "camera_right")?,
                t,
            )?;
        } else {
            dropped_right += 1;
        }
        progress(i + 1);
    }
    let messages = sink.messages();
    let path = sink.finish()?;
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    Ok(SequenceSummary {
        path,
        frames: stamps.len(),
        dropped_left,
        dropped_right,
        messages,
        bytes,
        render_seconds,
        seconds: t0.elapsed().as_secs_f64(),
    })
}
