//! The rolling recording: results go to `DIR/recordings/uw-<start ms>-<seq>.mcap`; a new file
//! starts after `roll_pairs` pairs or `roll_bytes` bytes, and the old one is finished (summary,
//! footer). A new file's name is made durable (the folder fsynced) before anything is written
//! into it, and every pair is fsynced before it counts as done.

use super::journal::sync_dir;
use anyhow::{Context, Result};
use std::path::PathBuf;
use uw_capture::{FrameOutput, McapSink, SinkOptions};
use uw_core::rig::Rig;

/// The current recording and when to roll it.
#[derive(Debug)]
pub struct Recorder {
    dir: PathBuf,
    roll_pairs: u64,
    roll_bytes: u64,
    rig: Rig,
    mesh_step: u32,
    current: Option<(McapSink, String)>,
    pairs: u64,
    seq: u64,
    run: u128,
}

impl Recorder {
    /// Recordings go into `dir` (which exists).
    pub fn new(dir: PathBuf, roll_pairs: u64, roll_bytes: u64, rig: Rig, mesh_step: u32) -> Self {
        let run = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_millis())
            .unwrap_or(0);
        Recorder {
            dir,
            roll_pairs: roll_pairs.max(1),
            roll_bytes: roll_bytes.max(1 << 20),
            rig,
            mesh_step,
            current: None,
            pairs: 0,
            seq: 0,
            run,
        }
    }

    /// Name of the file being written.
    pub fn current_name(&self) -> Option<String> {
        self.current.as_ref().map(|c| c.1.clone())
    }

    /// Writes one pair and fsyncs; `before` is called with the recording's name once the file
    /// exists and before the pair's first byte is written (the journal's `writing` line).
    /// Returns the recording's name and its size. A failed write drops the broken file's writer
    /// (the next write starts a new file).
    pub fn write(
        &mut self,
        out: &FrameOutput<'_>,
        before: impl FnOnce(&str) -> Result<()>,
    ) -> Result<(String, u64)> {
        if self.current.is_none() {
            self.seq += 1;
            let name = format!("uw-{}-{:04}.mcap", self.run, self.seq);
            let path = self.dir.join(&name);
            let mut sink = McapSink::create(
                &path,
                SinkOptions { mesh_step: self.mesh_step, ..Default::default() },
            )
            .with_context(|| format!("cannot create the recording {}", path.display()))?;
            sync_dir(&self.dir)
                .with_context(|| format!("cannot fsync the folder {}", self.dir.display()))?;
            sink.attach_rig(&self.rig, out.stamp_ns)?;
            self.current = Some((sink, name));
            self.pairs = 0;
        }
        let (sink, name) = self.current.as_mut().expect("opened above");
        before(name)?;
        let res = sink.write_frame(out).and_then(|_| sink.sync());
        if let Err(e) = res {
            // Whatever was fsynced before stays readable (and is recovered on the next start).
            self.current = None;
            return Err(e.into());
        }
        let (name, bytes) = (name.clone(), sink.bytes_written());
        self.pairs += 1;
        if self.pairs >= self.roll_pairs || bytes >= self.roll_bytes {
            self.close()?;
        }
        Ok((name, bytes))
    }

    /// Finishes the current recording (summary and footer, fsynced).
    pub fn close(&mut self) -> Result<()> {
        if let Some((sink, name)) = self.current.take() {
            sink.finish().with_context(|| format!("cannot finish the recording {name}"))?;
        }
        Ok(())
    }
}
