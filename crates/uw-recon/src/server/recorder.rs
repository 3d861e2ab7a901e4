//! The rolling recording: results go to `DIR/recordings/uw-<start ms>-<seq>.mcap`; a new file
//! starts after `roll_pairs` pairs or `roll_bytes` bytes, and the old one is finished (summary,
//! footer). A new file's name is made durable (the folder fsynced) and named in the journal
//! (`open`) before anything is written into it; every pair is fsynced before it counts as done,
//! and its `done` line is appended under the same lock (without an fsync of its own). Before a
//! recording is finished the journal is fsynced and the recording sealed, so a recording left
//! unsealed is the only place a result without a durable `done` line can be.

use super::journal::{Finished, Journal, sync_dir};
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
    /// Whether every result in the current recording has its `done` line in the journal.
    noted: bool,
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
            noted: true,
            pairs: 0,
            seq: 0,
            run,
        }
    }

    /// Name of the file being written.
    pub fn current_name(&self) -> Option<String> {
        self.current.as_ref().map(|c| c.1.clone())
    }

    /// Writes pair `id` and fsyncs, then marks it done in `journal` with what `done` makes of
    /// the recording's name ([`Journal::recorded`]). Returns how it ended, the recording's size,
    /// and the journal's error if the `done` line could not be appended (the result is
    /// recorded all the same; the recording is then left unsealed, so the next start finds the
    /// result there). A failed write drops the broken file's writer (the next write starts a
    /// new file) and marks nothing.
    pub fn write(
        &mut self,
        out: &FrameOutput<'_>,
        journal: &Journal,
        done: impl FnOnce(String) -> Finished,
    ) -> Result<(Finished, u64, Option<anyhow::Error>)> {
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
            journal.opened(&name)?;
            sink.attach_rig(&self.rig, out.stamp_ns)?;
            self.current = Some((sink, name));
            self.noted = true;
            self.pairs = 0;
        }
        let (sink, name) = self.current.as_mut().expect("opened above");
        let res = sink.write_frame(out).and_then(|_| sink.sync());
        if let Err(e) = res {
            // Whatever was fsynced before stays readable (and is recovered on the next start).
            self.current = None;
            return Err(e.into());
        }
        let (name, bytes) = (name.clone(), sink.bytes_written());
        let fin = done(name);
        let not_noted = journal.recorded(out.index, &fin).err();
        self.noted &= not_noted.is_none();
        self.pairs += 1;
        if self.pairs >= self.roll_pairs || bytes >= self.roll_bytes {
            self.close(journal)?;
        }
        Ok((fin, bytes, not_noted))
    }

    /// Finishes the current recording (summary and footer, fsynced) and seals it in `journal`
    /// once every `done` line of it is durable.
    pub fn close(&mut self, journal: &Journal) -> Result<()> {
        if let Some((sink, name)) = self.current.take() {
            let synced = journal.sync();
            sink.finish().with_context(|| format!("cannot finish the recording {name}"))?;
            synced?;
            if self.noted {
                journal.sealed(&name)?;
            }
        }
        Ok(())
    }
}
