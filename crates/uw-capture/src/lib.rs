//! `uw-capture`: frame pairs in, results out.
//!
//! # Room
//!
//! Above the pipeline (`uw-pipeline`), the evaluation (`uw-eval`, for scoring against ground
//! truth) and the simulator (`uw-sim`, whose sequences it records); below `uw-recon` (the command line and the ingest server) and `uw-py`. It turns
//! recordings, folders and pushed frames into the pipeline's [`uw_pipeline::StereoInput`]s and
//! writes reconstructions out. It holds no reconstruction stage of its own: every pair goes
//! through [`uw_pipeline::Pipeline`].
//!
//! - [`reader`]: MCAP recordings, message by message with bounded memory, read up to the first
//!   damage with a report of where it is (sans-io: `mcap`'s `LinearReader` over any `Read`).
//! - [`msgs`]: Foxglove schemas (`RawImage`, `CompressedImage`, `CameraCalibration`,
//!   `PointCloud`, `SceneUpdate`, `FrameTransform`) and ROS 2 `sensor_msgs/msg/Image`.
//! - [`source`]: frame sources (MCAP recordings, PNG folders) yielding frames, masks, truth, rig.
//! - [`pairing`]: left/right pairing by timestamp within a tolerance; unpaired and duplicate
//!   frames counted with reasons.
//! - [`sink`]: results as an MCAP recording with Foxglove schemas, or `reconstruct`'s folders.
//! - [`process`]: offline processing with the stages overlapped across frames.
//! - [`ingest`]: a pushed pair from the `multipart/form-data` body of the ingest server's
//!   `POST /v1/pairs` (`multer`), checked as it arrives and decoded within a budget; the HTTP
//!   framing itself is the server's (`hyper`, in `uw-recon`).
//! - [`record_sequence`]: a simulated swimming fish written as a two-camera recording with
//!   ground truth (`uw-recon synth sequence`).
//! - [`fuzz`]: the mutation fuzzer used by the tests and `examples/fuzz.rs`.
//!
//! # Crate choice
//!
//! `foxglove` (the Foxglove SDK, default features off; `websocket`, `lz4`, `zstd`) provides the
//! message schemas as protobuf types with the descriptors the Foxglove app reads, and the live
//! WebSocket server that `uw-recon serve` uses. Recordings are read and written with `mcap`
//! directly (the version `foxglove` itself uses, so it is built once): its sans-io reader and a
//! writer whose chunks we close and fsync ourselves.
//!
//! # Conventions
//!
//! Stamps are nanoseconds since the Unix epoch; a pair's stamp is its left frame's. Frames as
//! `uw-core`: `camera_left` is the raw left camera frame (OpenCV axes, metres).

pub mod error;
pub mod fuzz;
pub mod ingest;
pub mod msgs;
pub mod pairing;
pub mod process;
pub mod reader;
pub mod record_sequence;
pub mod recover;
pub mod sink;
pub mod source;

pub use error::{CaptureError, Result};
pub use pairing::{Pairer, PairingOptions, PairingStats, Unpaired};
pub use process::{
    FrameRecord, ProcessOptions, ProcessProgress, ProcessSummary, process, process_file,
};
pub use reader::{Damage, ReadOptions, RecordingReader};
pub use sink::{FolderSink, FrameOutput, McapSink, SinkOptions};
pub use source::{FolderSource, Frame, ImagePayload, McapSource, SourceEvent, SourceOptions};
