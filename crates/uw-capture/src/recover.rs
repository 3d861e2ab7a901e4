//! Recovering a recording whose writer was killed: everything intact up to the damage is
//! rewritten into a complete recording (summary, footer), replacing the damaged file.

use crate::error::{CaptureError, Result};
use crate::reader::{Item, ReadOptions, RecordingReader};
use crate::sink::{McapSink, SinkOptions};
use std::path::Path;

/// What [`recover`] did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recovery {
    /// Messages kept.
    pub messages: u64,
    /// Where and why the original was damaged.
    pub damage: String,
}

/// Checks `path`; if it does not end properly (no data end record, or damaged), rewrites its
/// intact messages and attachments into a complete recording at the same path (written beside
/// it, fsynced, renamed over it). `Ok(None)`: the recording was complete and is untouched.
pub fn recover(path: &Path) -> Result<Option<Recovery>> {
    let mut r = RecordingReader::open(path, ReadOptions::default())?;
    for _ in r.by_ref() {}
    if r.complete() {
        return Ok(None);
    }
    let damage = r.damage().map(|d| d.to_string()).unwrap_or_else(|| {
        format!("{}: the recording ends without its data end record", path.display())
    });
    let tmp = path.with_extension("mcap.recovering");
    let mut sink = McapSink::create(&tmp, SinkOptions::default())?;
    let mut reader = RecordingReader::open(path, ReadOptions::default())?;
    for item in reader.by_ref() {
        match item {
            Item::Message(m) => sink.copy_message(&m)?,
            Item::Attachment(a) => sink.copy_attachment(&a)?,
            Item::Skipped { .. } => {}
        }
    }
    let messages = sink.messages();
    sink.finish()?;
    std::fs::rename(&tmp, path).map_err(|e| CaptureError::io(path, e))?;
    if let Some(dir) = path.parent() {
        let _ = std::fs::File::open(dir).and_then(|d| d.sync_all());
    }
    Ok(Some(Recovery { messages, damage }))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A recording cut mid-chunk is rewritten complete with the messages before the cut; a
    /// complete one is left alone.
    #[test]
    fn recovers_a_cut_recording() {
        let dir = std::env::temp_dir().join(format!("uw-recover-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.mcap");
        let mut s =
            McapSink::create(&p, SinkOptions { chunk_bytes: 1000, ..Default::default() }).unwrap();
        for i in 0..100u64 {
            s.log_json("/m", "t", &serde_json::json!({"i": i, "pad": "x".repeat(100)}), i).unwrap();
        }
        s.finish().unwrap();
        assert_eq!(recover(&p).unwrap(), None);
        let full = std::fs::read(&p).unwrap();
        std::fs::write(&p, &full[..full.len() / 2]).unwrap();
        let rec = recover(&p).unwrap().expect("damaged");
        assert!(rec.messages > 20 && rec.messages < 100, "{rec:?}");
        let mut r = RecordingReader::open(&p, ReadOptions::default()).unwrap();
        let n = r.by_ref().filter(|i| matches!(i, Item::Message(_))).count() as u64;
        assert!(r.complete() && n == rec.messages);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
