//! The journal: accepted pairs on disk before they are acknowledged.
//!
//! `DIR/journal/pending/<id>.pair` holds one accepted pair: the magic `UWPAIR1\n`, a `u32` header
//! length and a JSON header (id, stamps, size, which masks), the raw RGB pixels of both images
//! (and the masks), then an FNV-1a 64 checksum of everything before it. It is written to a
//! temporary name, fsynced, renamed into place and the folder fsynced: only then is the pair
//! acknowledged (`202`). A pair whose result is in the recording (fsynced) is appended to
//! `DIR/journal/done.log` (`<id> <status> <recording>`, fsynced) and its file removed. On start,
//! every pending file not in `done.log` is processed again, so no acknowledged pair is lost
//! (at-least-once: a crash between the recording's fsync and `done.log` repeats one pair).

use anyhow::{Context, Result, bail};
use image::{GrayImage, RgbImage};
use std::collections::HashMap;
use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use uw_capture::ingest::PushedPair;

const MAGIC: &[u8; 8] = b"UWPAIR1\n";

fn fnv(bytes: &[u8], mut h: u64) -> u64 {
    for &b in bytes {
        h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
    }
    h
}
const FNV0: u64 = 0xcbf2_9ce4_8422_2325;

/// How a done pair ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DoneEntry {
    /// `done` or `failed`.
    pub status: String,
    /// The recording holding its result (`-` when failed), or the failure reason.
    pub detail: String,
}

/// The journal folder.
#[derive(Debug)]
pub struct Journal {
    pending: PathBuf,
    done_log: std::sync::Mutex<File>,
    done_path: PathBuf,
}

fn sync_dir(dir: &Path) -> std::io::Result<()> {
    File::open(dir)?.sync_all()
}

impl Journal {
    /// Opens (creating) `dir/journal`; returns it with the ids already done and the pending
    /// pairs to process again (id order).
    pub fn open(dir: &Path) -> Result<(Journal, HashMap<u64, DoneEntry>, Vec<u64>)> {
        let root = dir.join("journal");
        let pending = root.join("pending");
        std::fs::create_dir_all(&pending).with_context(|| {
            format!("cannot create the journal folder {}; give a writable --out", pending.display())
        })?;
        let done_path = root.join("done.log");
        let mut done = HashMap::new();
        if let Ok(text) = std::fs::read_to_string(&done_path) {
            for line in text.lines() {
                let mut it = line.splitn(3, ' ');
                if let (Some(id), Some(status), detail) =
                    (it.next().and_then(|s| s.parse::<u64>().ok()), it.next(), it.next())
                {
                    done.insert(
                        id,
                        DoneEntry {
                            status: status.to_string(),
                            detail: detail.unwrap_or("").to_string(),
                        },
                    );
                }
                // A torn last line (a crash mid-append) is ignored: that pair is still pending.
            }
        }
        let done_log = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&done_path)
            .with_context(|| format!("cannot open {}", done_path.display()))?;
        let mut todo = Vec::new();
        for e in std::fs::read_dir(&pending)
            .with_context(|| format!("cannot list {}", pending.display()))?
        {
            let p = e?.path();
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if name.starts_with('.') {
                // A temporary file of a write that never finished: never acknowledged.
                let _ = std::fs::remove_file(&p);
                continue;
            }
            let Some(id) = name.strip_suffix(".pair").and_then(|s| s.parse::<u64>().ok()) else {
                continue;
            };
            if done.contains_key(&id) {
                let _ = std::fs::remove_file(&p);
            } else {
                todo.push(id);
            }
        }
        todo.sort_unstable();
        Ok((Journal { pending, done_log: std::sync::Mutex::new(done_log), done_path }, done, todo))
    }

    fn path(&self, id: u64) -> PathBuf {
        self.pending.join(format!("{id:012}.pair"))
    }

    /// Writes pair `id` durably (see the module documentation). An error leaves nothing behind.
    pub fn write(&self, id: u64, pair: &PushedPair) -> Result<()> {
        let (w, h) = pair.left.dimensions();
        let header = serde_json::json!({
            "id": id,
            "left_ns": pair.left_ns,
            "right_ns": pair.right_ns,
            "width": w,
            "height": h,
            "left_mask": pair.left_mask.is_some(),
            "right_mask": pair.right_mask.is_some(),
        });
        let header = serde_json::to_vec(&header)?;
        let tmp = self.pending.join(format!(".{id:012}.tmp"));
        let res = (|| -> std::io::Result<()> {
            let mut f = std::io::BufWriter::with_capacity(1 << 20, File::create(&tmp)?);
            let mut h = FNV0;
            let mut put = |f: &mut std::io::BufWriter<File>, b: &[u8]| -> std::io::Result<()> {
                h = fnv(b, h);
                f.write_all(b)
            };
            put(&mut f, MAGIC)?;
            put(&mut f, &(header.len() as u32).to_le_bytes())?;
            put(&mut f, &header)?;
            put(&mut f, pair.left.as_raw())?;
            put(&mut f, pair.right.as_raw())?;
            for m in [&pair.left_mask, &pair.right_mask].into_iter().flatten() {
                put(&mut f, m.as_raw())?;
            }
            f.write_all(&h.to_le_bytes())?;
            let f = f.into_inner().map_err(|e| e.into_error())?;
            f.sync_all()?;
            std::fs::rename(&tmp, self.path(id))?;
            sync_dir(&self.pending)
        })();
        if let Err(e) = res {
            let _ = std::fs::remove_file(&tmp);
            let hint = if e.raw_os_error() == Some(28) {
                ": the disk is full; free space under --out"
            } else {
                ""
            };
            bail!("cannot journal pair {id} in {}: {e}{hint}", self.pending.display());
        }
        Ok(())
    }

    /// Reads pending pair `id` back (checksum verified).
    pub fn read(&self, id: u64) -> Result<PushedPair> {
        let p = self.path(id);
        let mut bytes = Vec::new();
        File::open(&p)
            .and_then(|mut f| f.read_to_end(&mut bytes))
            .with_context(|| format!("cannot read {}", p.display()))?;
        let bad = |r: &str| anyhow::anyhow!("{}: {r}; the journal entry is damaged", p.display());
        if bytes.len() < 20 || &bytes[..8] != MAGIC {
            return Err(bad("not a journal entry"));
        }
        let (body, sum) = bytes.split_at(bytes.len() - 8);
        if fnv(body, FNV0).to_le_bytes() != sum {
            return Err(bad("checksum mismatch"));
        }
        let hl = u32::from_le_bytes(body[8..12].try_into().expect("4 bytes")) as usize;
        let header: serde_json::Value =
            serde_json::from_slice(body.get(12..12 + hl).ok_or_else(|| bad("short header"))?)?;
        let g = |k: &str| header[k].as_u64().ok_or_else(|| bad("header field missing"));
        let (w, h) = (g("width")? as u32, g("height")? as u32);
        let n = w as usize * h as usize;
        let mut o = 12 + hl;
        let mut take = |len: usize| -> Result<Vec<u8>> {
            let s = body.get(o..o + len).ok_or_else(|| bad("short pixel data"))?.to_vec();
            o += len;
            Ok(s)
        };
        let left = RgbImage::from_raw(w, h, take(3 * n)?).ok_or_else(|| bad("bad size"))?;
        let right = RgbImage::from_raw(w, h, take(3 * n)?).ok_or_else(|| bad("bad size"))?;
        let left_mask = if header["left_mask"].as_bool() == Some(true) {
            GrayImage::from_raw(w, h, take(n)?)
        } else {
            None
        };
        let right_mask = if header["right_mask"].as_bool() == Some(true) {
            GrayImage::from_raw(w, h, take(n)?)
        } else {
            None
        };
        Ok(PushedPair {
            left_ns: g("left_ns")?,
            right_ns: g("right_ns")?,
            left,
            right,
            left_mask,
            right_mask,
        })
    }

    /// Marks `id` done (`status` `done` with its recording, or `failed` with the reason): appended
    /// and fsynced, then the pending file is removed.
    pub fn finish(&self, id: u64, status: &str, detail: &str) -> Result<()> {
        let detail: String = detail.chars().map(|c| if c.is_control() { ' ' } else { c }).collect();
        let mut log = self.done_log.lock().unwrap_or_else(|p| p.into_inner());
        writeln!(log, "{id} {status} {detail}")
            .and_then(|_| log.sync_data())
            .with_context(|| format!("cannot append to {}", self.done_path.display()))?;
        let _ = std::fs::remove_file(self.path(id));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pair(v: u8) -> PushedPair {
        PushedPair {
            left_ns: 5,
            right_ns: 6,
            left: RgbImage::from_pixel(4, 3, image::Rgb([v, 2, 3])),
            right: RgbImage::from_pixel(4, 3, image::Rgb([4, v, 6])),
            left_mask: Some(GrayImage::from_pixel(4, 3, image::Luma([255]))),
            right_mask: None,
        }
    }

    /// A written pair reads back equal; after a restart unfinished ids are pending and finished
    /// ones are done; a flipped byte is caught by the checksum.
    #[test]
    fn journal_round_trip_and_restart() {
        let dir = std::env::temp_dir().join(format!("uw-journal-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let (j, done, todo) = Journal::open(&dir).unwrap();
        assert!(done.is_empty() && todo.is_empty());
        j.write(1, &pair(1)).unwrap();
        j.write(2, &pair(2)).unwrap();
        assert_eq!(j.read(2).unwrap(), pair(2));
        j.finish(1, "done", "rec.mcap").unwrap();
        drop(j);
        let (j, done, todo) = Journal::open(&dir).unwrap();
        assert_eq!(todo, vec![2]);
        assert_eq!(done[&1], DoneEntry { status: "done".into(), detail: "rec.mcap".into() });
        let p = j.path(2);
        let mut b = std::fs::read(&p).unwrap();
        b[40] ^= 1;
        std::fs::write(&p, b).unwrap();
        assert!(j.read(2).unwrap_err().to_string().contains("checksum"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
