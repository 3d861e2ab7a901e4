//! Result sinks: an MCAP recording with Foxglove schemas ([`McapSink`]) and the folder layout
//! `uw-recon reconstruct` writes ([`FolderSink`]).
//!
//! # Topics written per processed pair (log time = the left frame's stamp)
//!
//! | topic | schema | frame | content |
//! |---|---|---|---|
//! | `/rectified/left`, `/rectified/right` | `foxglove.RawImage` (`rgb8`) | `rectified_left` / `_right` | the rectified pair |
//! | `/disparity` | `foxglove.RawImage` (`32FC1`) | `rectified_left` | disparity, px; NaN where invalid |
//! | `/cloud` | `foxglove.PointCloud` | `camera_left` | the cleaned cloud (x y z float32, rgba) |
//! | `/mesh` | `foxglove.SceneUpdate` | `camera_left` | the textured 2.5-D mesh, vertex colours (every [`SinkOptions::mesh_step`]-th pixel) |
//! | `/tf` | `foxglove.FrameTransforms` | | `world`→`camera_left` (identity), `camera_left`→`camera_right`, `camera_left`→`rectified_left` |
//! | `/calibration/left`, `/calibration/right` | `foxglove.CameraCalibration` | raw cameras | K, D, rectification R, rectified P (right `Tx = −f·B`) |
//! | `/metrics` | JSON (`uw.FrameMetrics`) | | per-frame figures: points, triangles, timings, scores |
//!
//! The recording is chunked (4 MiB, zstd). [`McapSink::sync`] closes the current chunk and
//! fsyncs: everything before it survives a crash of the writer, readable by
//! [`crate::reader::RecordingReader`] and by any MCAP reader that streams.

use crate::error::{CaptureError, Result};
use crate::msgs;
use foxglove::Encode;
use foxglove::messages::FrameTransforms;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{Seek, Write};
use std::path::{Path, PathBuf};
use uw_core::mesh::{DisparityMeshOptions, TriMesh, mesh_from_disparity};
use uw_core::rig::Rig;
use uw_core::triangulate::DisparityCloud;
use uw_pipeline::Reconstruction;

/// Options of [`McapSink`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SinkOptions {
    /// Target uncompressed chunk size, bytes.
    pub chunk_bytes: u64,
    /// zstd level (0: the library default).
    pub compression_level: u32,
    /// The recorded mesh is the 2.5-D mesh of every `mesh_step`-th pixel in x and y (1: the
    /// pipeline's mesh itself); the folder outputs keep the full mesh.
    pub mesh_step: u32,
    /// Write the rectified images.
    pub images: bool,
}

impl Default for SinkOptions {
    /// 4 MiB chunks, zstd level 1 (fast: the sink keeps up with the pipeline), mesh every 2nd
    /// pixel, images on.
    fn default() -> Self {
        SinkOptions { chunk_bytes: 4 << 20, compression_level: 1, mesh_step: 2, images: true }
    }
}

/// One processed pair as the sink writes it.
#[derive(Debug, Clone, Copy)]
pub struct FrameOutput<'a> {
    /// Pair index.
    pub index: u64,
    /// Left stamp (the log time of everything written for it), ns.
    pub stamp_ns: u64,
    /// The reconstruction.
    pub recon: &'a Reconstruction,
    /// Per-frame figures (`/metrics`).
    pub metrics: &'a serde_json::Value,
}

/// A `File` that can be fsynced while `mcap`'s writer owns the stream.
#[derive(Debug)]
struct SyncedFile {
    file: File,
}

impl Write for SyncedFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.file.write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

impl Seek for SyncedFile {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        self.file.seek(pos)
    }
}

/// Writes reconstructions into an MCAP recording (see the module documentation).
pub struct McapSink {
    writer: mcap::Writer<std::io::BufWriter<SyncedFile>>,
    sync_handle: File,
    path: PathBuf,
    options: SinkOptions,
    schemas: HashMap<String, u16>,
    channels: HashMap<String, u16>,
    sequence: u32,
    messages: u64,
    failed: bool,
}

impl std::fmt::Debug for McapSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapSink")
            .field("path", &self.path)
            .field("messages", &self.messages)
            .finish()
    }
}

impl McapSink {
    /// Creates (or truncates) `path`.
    pub fn create(path: &Path, options: SinkOptions) -> Result<Self> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| CaptureError::io(dir, e))?;
        }
        let file = File::create(path).map_err(|e| CaptureError::io(path, e))?;
        let sync_handle = file.try_clone().map_err(|e| CaptureError::io(path, e))?;
        let opts = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(options.compression_level)
            // One thread pool for CPU work: the sink compresses on its own (I/O) thread only.
            .compression_threads(0)
            .chunk_size(Some(options.chunk_bytes))
            .profile("")
            .library(concat!("uw-capture ", env!("CARGO_PKG_VERSION")));
        let writer = mcap::Writer::with_options(
            std::io::BufWriter::with_capacity(1 << 20, SyncedFile { file }),
            opts,
        )
        .map_err(|e| mcap_err(path, "cannot start the recording", e))?;
        Ok(McapSink {
            writer,
            sync_handle,
            path: path.into(),
            options,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            sequence: 0,
            messages: 0,
            failed: false,
        })
    }

    /// The recording's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Messages written.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Attaches the rig (`rig.json`, a uw rig file) so the recording can be processed again.
    pub fn attach_rig(&mut self, rig: &Rig, log_time: u64) -> Result<()> {
        let text = serde_json::to_vec_pretty(rig)
            .map_err(|e| CaptureError::Input(format!("rig does not serialise: {e}")))?;
        let path = self.path.clone();
        self.writer
            .attach(&mcap::Attachment {
                log_time,
                create_time: log_time,
                name: "rig.json".into(),
                media_type: "application/json".into(),
                data: text.into(),
            })
            .map_err(|e| mcap_err(&path, "cannot write the rig attachment", e))
    }

    fn channel_for(
        &mut self,
        topic: &str,
        schema: (String, String, Vec<u8>),
        encoding: &str,
    ) -> Result<u16> {
        if let Some(&c) = self.channels.get(topic) {
            return Ok(c);
        }
        let path = self.path.clone();
        let (name, senc, data) = schema;
        let sid = match self.schemas.get(&name) {
            Some(&s) => s,
            None => {
                let s = self
                    .writer
                    .add_schema(&name, &senc, &data)
                    .map_err(|e| mcap_err(&path, "cannot add a schema", e))?;
                self.schemas.insert(name, s);
                s
            }
        };
        let c = self
            .writer
            .add_channel(sid, topic, encoding, &BTreeMap::new())
            .map_err(|e| mcap_err(&path, "cannot add a channel", e))?;
        self.channels.insert(topic.to_string(), c);
        Ok(c)
    }

    fn write_raw(&mut self, channel: u16, data: &[u8], log_time: u64) -> Result<()> {
        if self.failed {
            return Err(CaptureError::Mcap {
                path: self.path.clone(),
                reason: "an earlier write failed; the recording is closed".into(),
            });
        }
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time,
            publish_time: log_time,
        };
        let path = self.path.clone();
        if let Err(e) = self.writer.write_to_known_channel(&header, data) {
            self.failed = true;
            return Err(mcap_err(&path, "cannot write", e));
        }
        self.messages += 1;
        Ok(())
    }

    /// Writes one Foxglove message on `topic` (schema from its type).
    pub fn log<T: Encode>(&mut self, topic: &'static str, msg: &T, log_time: u64) -> Result<()> {
        let schema =
            T::get_schema().map(|s| (s.name, s.encoding, s.data.into_owned())).unwrap_or_default();
        let c = self.channel_for(topic, schema, &T::get_message_encoding())?;
        self.write_raw(c, &msgs::encode(msg), log_time)
    }

    /// Writes a JSON value on `topic` (schema `schema_name`, an open JSON schema).
    pub fn log_json(
        &mut self,
        topic: &'static str,
        schema_name: &str,
        value: &serde_json::Value,
        log_time: u64,
    ) -> Result<()> {
        let schema =
            (schema_name.to_string(), "jsonschema".to_string(), br#"{"type":"object"}"#.to_vec());
        let c = self.channel_for(topic, schema, "json")?;
        let bytes = serde_json::to_vec(value)
            .map_err(|e| CaptureError::Input(format!("metrics do not serialise: {e}")))?;
        self.write_raw(c, &bytes, log_time)
    }

    /// Copies a message read from another recording (same topic, schema and time).
    pub fn copy_message(&mut self, m: &crate::reader::McapMessage) -> Result<()> {
        let ch = &m.channel;
        let c = self.channel_for(
            &ch.topic,
            (ch.schema_name.clone(), ch.schema_encoding.clone(), ch.schema_data.clone()),
            &ch.message_encoding,
        )?;
        self.write_raw(c, &m.data, m.log_time)
    }

    /// Copies an attachment read from another recording.
    pub fn copy_attachment(&mut self, a: &crate::reader::Attachment) -> Result<()> {
        let path = self.path.clone();
        self.writer
            .attach(&mcap::Attachment {
                log_time: 0,
                create_time: 0,
                name: a.name.clone(),
                media_type: a.media_type.clone(),
                data: a.data.clone().into(),
            })
            .map_err(|e| mcap_err(&path, "cannot copy an attachment", e))
    }

    /// Bytes written to the file so far (an estimate while a chunk is open).
    pub fn bytes_written(&self) -> u64 {
        self.sync_handle.metadata().map(|m| m.len()).unwrap_or(0)
    }

    /// Writes an encoded message on its topic.
    pub fn write_encoded(&mut self, m: &Encoded) -> Result<()> {
        let c = self.channel_for(
            m.topic,
            (m.schema_name.clone(), m.schema_encoding.clone(), m.schema_data.clone()),
            &m.message_encoding,
        )?;
        self.write_raw(c, &m.data, m.log_time)
    }

    /// Writes every topic of one processed pair (see the module documentation).
    pub fn write_frame(&mut self, f: &FrameOutput<'_>) -> Result<()> {
        for m in encode_frame(f, &self.options) {
            self.write_encoded(&m)?;
        }
        Ok(())
    }

    /// Ends the current chunk and flushes it to the file (not yet fsynced).
    pub fn flush(&mut self) -> Result<()> {
        let path = self.path.clone();
        self.writer.flush().map_err(|e| mcap_err(&path, "cannot flush", e))
    }

    /// [`Self::flush`], then fsync: what was written survives a crash.
    pub fn sync(&mut self) -> Result<()> {
        self.flush()?;
        self.sync_handle.sync_data().map_err(|e| CaptureError::io(&self.path, e))
    }

    /// Writes the summary and footer, and fsyncs. The file is complete.
    pub fn finish(mut self) -> Result<PathBuf> {
        let path = self.path.clone();
        self.writer.finish().map_err(|e| mcap_err(&path, "cannot finish the recording", e))?;
        self.sync_handle.sync_all().map_err(|e| CaptureError::io(&path, e))?;
        Ok(path)
    }
}

/// One message ready for a sink: topic, schema, encoding, bytes, log time.
#[derive(Debug, Clone, PartialEq)]
pub struct Encoded {
    /// Topic.
    pub topic: &'static str,
    /// Schema name (`foxglove.RawImage`, ...).
    pub schema_name: String,
    /// Schema encoding (`protobuf`, `jsonschema`).
    pub schema_encoding: String,
    /// Schema data.
    pub schema_data: Vec<u8>,
    /// Message encoding (`protobuf`, `json`).
    pub message_encoding: String,
    /// The message.
    pub data: Vec<u8>,
    /// Log time, ns.
    pub log_time: u64,
}

impl Encoded {
    /// A Foxglove message.
    pub fn of<T: Encode>(topic: &'static str, msg: &T, log_time: u64) -> Self {
        let (schema_name, schema_encoding, schema_data) =
            T::get_schema().map(|s| (s.name, s.encoding, s.data.into_owned())).unwrap_or_default();
        Encoded {
            topic,
            schema_name,
            schema_encoding,
            schema_data,
            message_encoding: T::get_message_encoding(),
            data: msgs::encode(msg),
            log_time,
        }
    }

    /// A JSON message with an open schema named `schema_name`.
    pub fn json(
        topic: &'static str,
        schema_name: &str,
        value: &serde_json::Value,
        log_time: u64,
    ) -> Self {
        Encoded {
            topic,
            schema_name: schema_name.into(),
            schema_encoding: "jsonschema".into(),
            schema_data: br#"{"type":"object"}"#.to_vec(),
            message_encoding: "json".into(),
            data: serde_json::to_vec(value).unwrap_or_default(),
            log_time,
        }
    }
}

/// The messages of one processed pair, in the order they are written (see the module
/// documentation): what both the recording and the live view receive.
pub fn encode_frame(f: &FrameOutput<'_>, options: &SinkOptions) -> Vec<Encoded> {
    let r = f.recon;
    let t = f.stamp_ns;
    let rect = &r.rectification;
    let mut out = Vec::with_capacity(10);
    if options.images {
        out.push(Encoded::of(
            "/rectified/left",
            &msgs::raw_rgb(&r.rectified_left, t, "rectified_left"),
            t,
        ));
        out.push(Encoded::of(
            "/rectified/right",
            &msgs::raw_rgb(&r.rectified_right, t, "rectified_right"),
            t,
        ));
    }
    out.push(Encoded::of(
        "/disparity",
        &msgs::raw_f32(&r.disparity.disparity, t, "rectified_left"),
        t,
    ));
    out.push(Encoded::of("/cloud", &msgs::point_cloud(&r.cloud, t, "camera_left"), t));
    if let Some(mesh) = recorded_mesh(r, options.mesh_step) {
        out.push(Encoded::of(
            "/mesh",
            &msgs::scene_update(&mesh, "reconstruction", t, "camera_left", [0.8, 0.8, 0.8, 1.0]),
            t,
        ));
    }
    let left_from_rect = UnitQuaternion::from_rotation_matrix(&rect.rect_from_left.inverse());
    let right_rot = UnitQuaternion::from_rotation_matrix(&rect.rect_from_right);
    let left_from_right = Isometry3::from_parts(
        Translation3::from(left_from_rect * Vector3::new(rect.baseline_m, 0.0, 0.0)),
        left_from_rect * right_rot,
    );
    let tf = FrameTransforms {
        transforms: vec![
            msgs::frame_transform("world", "camera_left", &Isometry3::identity(), t),
            msgs::frame_transform("camera_left", "camera_right", &left_from_right, t),
            msgs::frame_transform(
                "camera_left",
                "rectified_left",
                &Isometry3::from_parts(Translation3::identity(), left_from_rect),
                t,
            ),
        ],
    };
    out.push(Encoded::of("/tf", &tf, t));
    let (cl, cr) = msgs::calibration_messages(rect, t);
    out.push(Encoded::of("/calibration/left", &cl, t));
    out.push(Encoded::of("/calibration/right", &cr, t));
    let mut m = f.metrics.clone();
    m["index"] = serde_json::json!(f.index);
    out.push(Encoded::json("/metrics", "uw.FrameMetrics", &m, t));
    out
}

fn mcap_err(path: &Path, what: &str, e: mcap::McapError) -> CaptureError {
    let reason = match &e {
        mcap::McapError::Io(io) if io.raw_os_error() == Some(28) => {
            format!("{what}: the disk is full ({io}); free space or give another output directory")
        }
        _ => format!("{what}: {e}"),
    };
    CaptureError::Mcap { path: path.into(), reason }
}

/// The mesh the recording carries: the pipeline's 2.5-D mesh (`step` 1) or the 2.5-D mesh of
/// every `step`-th pixel, built by the same [`mesh_from_disparity`] with its edge limits
/// scaled by `step` (the folder outputs keep the full mesh).
pub fn recorded_mesh(r: &Reconstruction, step: u32) -> Option<TriMesh> {
    let full = r.mesh.as_ref()?;
    if step <= 1 {
        return Some(full.clone());
    }
    let keep: Vec<usize> = (0..r.pixels.len())
        .filter(|&i| r.pixels[i][0].is_multiple_of(step) && r.pixels[i][1].is_multiple_of(step))
        .collect();
    let dc = DisparityCloud {
        cloud: r.cloud.select(&keep),
        pixels: keep.iter().map(|&i| r.pixels[i]).collect(),
    };
    let d = DisparityMeshOptions::default();
    let opts = DisparityMeshOptions {
        max_edge_px: d.max_edge_px * step as f64,
        max_edge_depth_ratio: d.max_edge_depth_ratio * step as f64,
    };
    let mut mesh =
        mesh_from_disparity(&dc, r.rectified_left.dimensions(), r.rectified_mask.as_ref(), &opts)
            .ok()?;
    // Vertices on no triangle are not worth recording.
    let mut used = vec![u32::MAX; mesh.positions.len()];
    let mut next = 0u32;
    for t in &mut mesh.triangles {
        for v in t.iter_mut() {
            if used[*v as usize] == u32::MAX {
                used[*v as usize] = next;
                next += 1;
            }
            *v = used[*v as usize];
        }
    }
    let mut order = vec![0usize; next as usize];
    for (old, &new) in used.iter().enumerate() {
        if new != u32::MAX {
            order[new as usize] = old;
        }
    }
    fn pick<T: Copy>(v: &Option<Vec<T>>, order: &[usize]) -> Option<Vec<T>> {
        v.as_ref().map(|a| order.iter().map(|&i| a[i]).collect())
    }
    Some(TriMesh {
        positions: order.iter().map(|&i| mesh.positions[i]).collect(),
        normals: pick(&mesh.normals, &order),
        colors: pick(&mesh.colors, &order),
        uvs: pick(&mesh.uvs, &order),
        triangles: mesh.triangles,
    })
}

/// Writes each processed pair into `dir/frame_NNNNNN/` in `uw-recon reconstruct`'s layout
/// ([`uw_pipeline::write_outputs`], `shape.png` included; `error.png` where the pair has a
/// truth mesh: [`uw_eval::write_error_png_into`]).
#[derive(Debug, Clone)]
pub struct FolderSink {
    /// The output folder.
    pub dir: PathBuf,
}

impl FolderSink {
    /// Writes one pair (and its `error.png` against `truth_mesh`, the surface in the raw left
    /// camera frame, when given); returns the files.
    pub fn write_frame(
        &self,
        f: &FrameOutput<'_>,
        truth_mesh: Option<&uw_core::mesh::TriMesh>,
    ) -> Result<Vec<PathBuf>> {
        let dir = self.dir.join(format!("frame_{:06}", f.index));
        let mut files = uw_pipeline::write_outputs(f.recon, &dir, Some(f.metrics))?;
        if let Some((p, _)) = uw_eval::write_error_png_into(&dir, f.recon, truth_mesh)? {
            files.push(p);
        }
        Ok(files)
    }
}
