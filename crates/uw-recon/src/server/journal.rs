//! The journal: accepted pairs on disk before they are acknowledged, and what became of them.
//!
//! # Files
//!
//! `DIR/journal/pending/<id>.pair` holds one accepted pair: the magic `UWPAIR1\n`, a `u32` header
//! length and a JSON header (id, stamps, size, which masks), the raw RGB pixels of both images
//! (and the masks), then an FNV-1a 64 checksum of everything before it. It is written to a
//! temporary name, fsynced, renamed into place and the folder fsynced: only then is the pair
//! acknowledged (`202`).
//!
//! `DIR/journal/done.log` says what became of pairs and which recordings may hold results it
//! does not name yet, one line each:
//!
//! - `open <recording>`: the server started writing this recording (appended and fsynced when
//!   the file is created, before any result goes into it);
//! - `<id> done <recording> <points> <triangles> <seconds>`: its result is in the recording,
//!   fsynced. Appended *without* an fsync once the recording's fsync returned; the pending file
//!   is removed then. `done.log` is fsynced before the recording is finished;
//! - `sealed <recording>`: the recording was finished and every result in it has a durable
//!   `done` line;
//! - `<id> failed <reason>`: it could not be reconstructed (appended and fsynced);
//! - `<id> writing <recording>`: written by earlier versions before each result; still read.
//!
//! A power cut can thus lose `done` lines and keep the removal of pending files, but only for
//! results in a recording that is `open` and not `sealed`: the next start reads those
//! recordings whole and marks every id in them done (see [`Startup::unsealed`]). Per pair this
//! costs two fsyncs before the `202` (the entry and its folder) and one after the result (the
//! recording), where one `writing` and one `done` fsync came on top before.
//!
//! # Start: compaction, replay, duplicates
//!
//! [`Journal::open`] compacts `done.log`: its first line is a fixed-width header giving the
//! length of the part sorted by id; the lines after it are those of the last run. The two are
//! merged into a new sorted file (written aside, fsynced, renamed over, folder fsynced), keeping
//! one line per finished id, followed by the `open` lines of recordings not sealed. Memory: the
//! last run's lines, never the whole history. Pending files whose id is finished are removed;
//! the others are returned to be processed again. The caller reads the unsealed recordings,
//! marks the ids it finds there done instead of reconstructing them again (so that no id is
//! recorded twice) and seals them.
//!
//! [`Journal::lookup`] finds a finished id on disk: a binary search over the sorted part, then
//! a scan of this run's lines.
//!
//! # Directories
//!
//! A new file's name is durable only once its folder is fsynced, and a new folder's only once
//! its parent is: [`create_dir_durable`] creates folders that way, every rename or creation here
//! fsyncs its folder before the pair is acknowledged or dropped from the journal.

use anyhow::{Context, Result, bail};
use image::{GrayImage, RgbImage};
use std::collections::{BTreeMap, BTreeSet};
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use uw_capture::ingest::PushedPair;
use uw_core::digest::{Fnv1a, fnv1a};

const MAGIC: &[u8; 8] = b"UWPAIR1\n";

/// The header of a compacted `done.log`; the number is the byte where the sorted part ends.
const HEADER_PREFIX: &str = "# uw done.log v2, sorted up to byte ";
const HEADER_LEN: usize = HEADER_PREFIX.len() + 20 + 1;

/// A failure reason is kept to this many characters in `done.log`.
const MAX_REASON_CHARS: usize = 240;

/// How a pair ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Finished {
    /// Its result is in `recording`.
    Done {
        /// The recording's file name.
        recording: String,
        /// Points of the cleaned cloud.
        points: usize,
        /// Triangles of the mesh.
        triangles: usize,
        /// Seconds from the worker taking it to the result being recorded.
        seconds: f64,
    },
    /// It could not be reconstructed.
    Failed {
        /// Why.
        reason: String,
    },
}

impl Finished {
    fn line(&self, id: u64) -> String {
        match self {
            Finished::Done { recording, points, triangles, seconds } => {
                format!("{id} done {recording} {points} {triangles} {seconds:.3}\n")
            }
            Finished::Failed { reason } => {
                let r: String = reason
                    .chars()
                    .map(|c| if c.is_control() { ' ' } else { c })
                    .take(MAX_REASON_CHARS)
                    .collect();
                format!("{id} failed {r}\n")
            }
        }
    }
}

/// One parsed `done.log` line.
#[derive(Debug, Clone, PartialEq)]
enum Line {
    Writing(String),
    Finished(Finished),
}

/// A `done.log` line about a recording rather than a pair.
#[derive(Debug, Clone, PartialEq)]
enum Mark {
    Open(String),
    Sealed(String),
}

/// Parses an `open` or `sealed` line without its newline.
fn parse_mark(line: &str) -> Option<Mark> {
    let (what, rec) = line.split_once(' ')?;
    if rec.is_empty() || rec.contains(' ') {
        return None;
    }
    match what {
        "open" => Some(Mark::Open(rec.to_string())),
        "sealed" => Some(Mark::Sealed(rec.to_string())),
        _ => None,
    }
}

/// Parses a line without its newline; `None` for a torn or foreign line (or a [`Mark`]).
fn parse_line(line: &str) -> Option<(u64, Line)> {
    let mut it = line.splitn(3, ' ');
    let id = it.next()?.parse::<u64>().ok()?;
    let status = it.next()?;
    let rest = it.next().unwrap_or("");
    let l = match status {
        "writing" if !rest.is_empty() && !rest.contains(' ') => Line::Writing(rest.to_string()),
        "done" => {
            let mut f = rest.split(' ');
            let recording = f.next().filter(|r| !r.is_empty())?.to_string();
            // A `done` line of the first journal format names only the recording.
            let n = |s: Option<&str>| s.and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
            let (p, t, s) = (n(f.next()), n(f.next()), n(f.next()));
            Line::Finished(Finished::Done {
                recording,
                points: p as usize,
                triangles: t as usize,
                seconds: s,
            })
        }
        "failed" => Line::Finished(Finished::Failed { reason: rest.to_string() }),
        _ => return None,
    };
    Some((id, l))
}

/// What [`Journal::open`] found.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Startup {
    /// Acknowledged pairs not finished, in id order.
    pub pending: Vec<u64>,
    /// Recordings that may hold results without a durable `done` line: opened and not sealed
    /// by the last run (and those that `writing` lines of pending pairs name).
    pub unsealed: BTreeSet<String>,
    /// The largest id the journal knows.
    pub max_id: u64,
    /// Finished ids in the compacted log.
    pub finished: u64,
}

/// The journal folder.
#[derive(Debug)]
pub struct Journal {
    pending: PathBuf,
    done_log: std::sync::Mutex<File>,
    done_path: PathBuf,
    /// Where the sorted part of `done.log` ends (this run's lines follow).
    sorted_end: u64,
}

/// fsyncs a folder (its entries: names created, renamed or removed in it).
pub fn sync_dir(dir: &Path) -> std::io::Result<()> {
    File::open(dir)?.sync_all()
}

/// Creates `dir` and any missing parents so that they survive a power cut: each new folder is
/// fsynced, and so is the folder it was created in.
pub fn create_dir_durable(dir: &Path) -> std::io::Result<()> {
    let mut missing = Vec::new();
    let mut d = Some(dir);
    while let Some(p) = d {
        if p.as_os_str().is_empty() || p.is_dir() {
            break;
        }
        missing.push(p.to_path_buf());
        d = p.parent();
    }
    std::fs::create_dir_all(dir)?;
    for p in missing.iter().rev() {
        sync_dir(p)?;
        if let Some(parent) = p.parent().filter(|q| !q.as_os_str().is_empty()) {
            sync_dir(parent)?;
        }
    }
    Ok(())
}

/// Writes `bytes` to `path` durably: a temporary file beside it, fsynced, renamed over `path`,
/// the folder fsynced.
fn replace_durably(
    path: &Path,
    write: impl FnOnce(&mut File) -> std::io::Result<()>,
) -> Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let tmp =
        dir.join(format!(".{}.tmp", path.file_name().and_then(|n| n.to_str()).unwrap_or("file")));
    let res = (|| -> std::io::Result<()> {
        let mut f = File::create(&tmp)?;
        write(&mut f)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)?;
        sync_dir(dir)
    })();
    if let Err(e) = res {
        let _ = std::fs::remove_file(&tmp);
        return Err(e).with_context(|| format!("cannot rewrite {}", path.display()));
    }
    Ok(())
}

impl Journal {
    /// Opens (creating) `dir/journal`, compacts `done.log` and returns the journal with what is
    /// left to do (see the module documentation).
    pub fn open(dir: &Path) -> Result<(Journal, Startup)> {
        let root = dir.join("journal");
        let pending = root.join("pending");
        create_dir_durable(&pending).with_context(|| {
            format!("cannot create the journal folder {}; give a writable --out", pending.display())
        })?;
        let done_path = root.join("done.log");
        // Pending files: the acknowledged pairs; temporary ones were never acknowledged.
        let mut pending_ids = BTreeSet::new();
        for e in std::fs::read_dir(&pending)
            .with_context(|| format!("cannot list {}", pending.display()))?
        {
            let p = e?.path();
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if name.starts_with('.') {
                let _ = std::fs::remove_file(&p);
                continue;
            }
            if let Some(id) = name.strip_suffix(".pair").and_then(|s| s.parse::<u64>().ok()) {
                pending_ids.insert(id);
            }
        }
        let Compacted { sorted_end, finished, max_id: max_finished, unsealed, done_pending } =
            compact(&done_path, &pending_ids)?;
        for id in &done_pending {
            let _ = std::fs::remove_file(pending.join(format!("{id:012}.pair")));
            pending_ids.remove(id);
        }
        if !done_pending.is_empty() {
            sync_dir(&pending).with_context(|| format!("cannot fsync {}", pending.display()))?;
        }
        let done_log = OpenOptions::new()
            .append(true)
            .open(&done_path)
            .with_context(|| format!("cannot open {}", done_path.display()))?;
        let max_id = max_finished.max(pending_ids.iter().next_back().copied().unwrap_or(0));
        let startup =
            Startup { pending: pending_ids.into_iter().collect(), unsealed, max_id, finished };
        Ok((
            Journal { pending, done_log: std::sync::Mutex::new(done_log), done_path, sorted_end },
            startup,
        ))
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
            let mut h = Fnv1a::new();
            let mut put = |f: &mut std::io::BufWriter<File>, b: &[u8]| -> std::io::Result<()> {
                h.update(b);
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
            f.write_all(&h.finish().to_le_bytes())?;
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
        if fnv1a(body).to_le_bytes() != sum {
            return Err(bad("checksum mismatch"));
        }
        let hl = u32::from_le_bytes(body[8..12].try_into().expect("4 bytes")) as usize;
        let header: serde_json::Value = serde_json::from_slice(
            body.get(12..12usize.saturating_add(hl)).ok_or_else(|| bad("short header"))?,
        )?;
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

    fn append(&self, line: &str, sync: bool) -> Result<()> {
        let mut log = self.done_log.lock().unwrap_or_else(|p| p.into_inner());
        log.write_all(line.as_bytes())
            .and_then(|_| if sync { log.sync_data() } else { Ok(()) })
            .with_context(|| format!("cannot append to {}", self.done_path.display()))
    }

    /// Says that the server starts writing `recording` (appended and fsynced): until it is
    /// sealed, the next start reads it for results whose `done` line was lost.
    pub fn opened(&self, recording: &str) -> Result<()> {
        self.append(&format!("open {recording}\n"), true)
    }

    /// Says that `recording` is finished and every result in it has a durable `done` line
    /// (call [`Journal::sync`] first). Not fsynced: if it is lost, the next start reads the
    /// recording once more, which changes nothing.
    pub fn sealed(&self, recording: &str) -> Result<()> {
        self.append(&format!("sealed {recording}\n"), false)
    }

    /// fsyncs `done.log`: every line appended so far is durable.
    pub fn sync(&self) -> Result<()> {
        let log = self.done_log.lock().unwrap_or_else(|p| p.into_inner());
        log.sync_data().with_context(|| format!("cannot fsync {}", self.done_path.display()))
    }

    /// Marks `id` done with its result in a recording that is fsynced and not sealed:
    /// appended without an fsync (the recording is read at the next start if the line is
    /// lost), then the pending file is removed. The file stays if the line could not be
    /// appended.
    pub fn recorded(&self, id: u64, how: &Finished) -> Result<()> {
        self.append(&how.line(id), false)?;
        let _ = std::fs::remove_file(self.path(id));
        Ok(())
    }

    /// Marks `id` finished: appended and fsynced, then the pending file is removed.
    pub fn finish(&self, id: u64, how: &Finished) -> Result<()> {
        self.append(&how.line(id), true)?;
        let _ = std::fs::remove_file(self.path(id));
        Ok(())
    }

    /// How `id` ended, from `done.log` (`None`: not finished, or never accepted).
    pub fn lookup(&self, id: u64) -> Result<Option<Finished>> {
        let mut f = File::open(&self.done_path)
            .with_context(|| format!("cannot read {}", self.done_path.display()))?;
        let io =
            |e| anyhow::Error::from(e).context(format!("reading {}", self.done_path.display()));
        if let Some(found) =
            search_sorted(&mut f, HEADER_LEN as u64, self.sorted_end, id).map_err(io)?
        {
            return Ok(Some(found));
        }
        // This run's lines: the last one about `id` counts.
        f.seek(SeekFrom::Start(self.sorted_end)).map_err(io)?;
        let mut last = None;
        for line in BufReader::new(f).lines() {
            let line = line.map_err(io)?;
            if let Some((i, Line::Finished(fin))) = parse_line(&line)
                && i == id
            {
                last = Some(fin);
            }
        }
        Ok(last)
    }
}

/// What [`compact`] found.
struct Compacted {
    /// Where the sorted part ends.
    sorted_end: u64,
    /// Finished ids in it.
    finished: u64,
    /// The largest finished id.
    max_id: u64,
    /// Recordings opened and not sealed (and those named by `writing` lines of pending ids).
    unsealed: BTreeSet<String>,
    /// Pending ids that are in fact finished.
    done_pending: Vec<u64>,
}

/// Reads the `done.log` at `path` and rewrites it compacted (see the module documentation).
fn compact(path: &Path, pending: &BTreeSet<u64>) -> Result<Compacted> {
    let mut old = match File::open(path) {
        Ok(f) => Some(f),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
    };
    // Where the sorted part of the old file ends (0: none, the first format or no file).
    let mut sorted_end = 0u64;
    if let Some(f) = old.as_mut() {
        let len = f.metadata()?.len();
        let mut head = vec![0u8; HEADER_LEN.min(len as usize)];
        f.read_exact(&mut head)?;
        if let Some(n) = std::str::from_utf8(&head)
            .ok()
            .and_then(|h| h.strip_prefix(HEADER_PREFIX))
            .and_then(|h| h.trim_end().parse::<u64>().ok())
        {
            sorted_end = n.clamp(HEADER_LEN as u64, len);
        }
    }
    // The last run's lines, in memory: the newest line about an id wins, a finished one over
    // a `writing` one; a recording is unsealed from its `open` line to its `sealed` line.
    let mut tail_finished: BTreeMap<u64, Finished> = BTreeMap::new();
    let mut writing: BTreeMap<u64, String> = BTreeMap::new();
    let mut unsealed: BTreeSet<String> = BTreeSet::new();
    if let Some(f) = old.as_mut() {
        f.seek(SeekFrom::Start(sorted_end))?;
        let mut r = BufReader::new(f.try_clone()?);
        let mut line = String::new();
        loop {
            line.clear();
            let n = r.read_line(&mut line)?;
            if n == 0 {
                break;
            }
            // A line without its newline is a torn append (a crash mid-write): not durable.
            let Some(l) = line.strip_suffix('\n') else { break };
            match parse_line(l) {
                Some((id, Line::Finished(fin))) => {
                    writing.remove(&id);
                    tail_finished.insert(id, fin);
                }
                Some((id, Line::Writing(rec))) if !tail_finished.contains_key(&id) => {
                    writing.insert(id, rec);
                }
                Some(_) => {}
                None => match parse_mark(l) {
                    Some(Mark::Open(rec)) => {
                        unsealed.insert(rec);
                    }
                    Some(Mark::Sealed(rec)) => {
                        unsealed.remove(&rec);
                    }
                    None => {}
                },
            }
        }
    }
    // An earlier version's `writing` line of a pair still pending names where it may be.
    for (id, rec) in writing {
        if pending.contains(&id) {
            unsealed.insert(rec);
        }
    }
    let mut done_pending = Vec::new();
    let mut finished = 0u64;
    let mut max_id = 0u64;
    let sorted_start = HEADER_LEN as u64;
    replace_durably(path, |out| {
        let mut w = std::io::BufWriter::new(&mut *out);
        w.write_all(format!("{HEADER_PREFIX}{:020}\n", 0).as_bytes())?;
        let mut written = HEADER_LEN as u64;
        let mut put = |w: &mut std::io::BufWriter<&mut File>, id: u64, line: &str| {
            finished += 1;
            max_id = max_id.max(id);
            if pending.contains(&id) {
                done_pending.push(id);
            }
            written += line.len() as u64;
            w.write_all(line.as_bytes())
        };
        // Merge the old sorted part (streamed) with the last run's lines (sorted in memory).
        let mut tail = tail_finished.iter().peekable();
        if let Some(f) = old.as_mut()
            && sorted_end > sorted_start
        {
            f.seek(SeekFrom::Start(sorted_start))?;
            let r = BufReader::new(f.try_clone()?.take(sorted_end - sorted_start));
            for line in r.lines() {
                let line = line?;
                let Some((id, Line::Finished(_))) = parse_line(&line) else { continue };
                while let Some(&(&tid, fin)) = tail.peek() {
                    if tid >= id {
                        break;
                    }
                    put(&mut w, tid, &fin.line(tid))?;
                    tail.next();
                }
                if tail.peek().is_some_and(|&(&tid, _)| tid == id) {
                    continue; // the newer line (from the tail) is written next
                }
                put(&mut w, id, &format!("{line}\n"))?;
            }
        }
        for (&tid, fin) in tail {
            put(&mut w, tid, &fin.line(tid))?;
        }
        // Unsealed recordings stay named (after the sorted part) until the caller seals them.
        for rec in &unsealed {
            w.write_all(format!("open {rec}\n").as_bytes())?;
        }
        w.flush()?;
        drop(w);
        out.seek(SeekFrom::Start(0))?;
        out.write_all(format!("{HEADER_PREFIX}{written:020}\n").as_bytes())?;
        sorted_end = written;
        Ok(())
    })?;
    Ok(Compacted { sorted_end, finished, max_id, unsealed, done_pending })
}

/// Finds `id` among the lines of `[lo, hi)` of `f`, sorted by id and each ending in a newline,
/// by bisection on byte offsets (constant memory).
fn search_sorted(f: &mut File, lo: u64, hi: u64, id: u64) -> std::io::Result<Option<Finished>> {
    // Invariant: `lo` is a line start, and a line about `id`, if any, starts in [lo, hi).
    let (mut lo, mut hi) = (lo, hi);
    let mut buf = Vec::new();
    while hi.saturating_sub(lo) > 16 << 10 {
        let mid = lo + (hi - lo) / 2;
        // The first line starting at or after `mid`.
        f.seek(SeekFrom::Start(mid - 1))?;
        let mut r = BufReader::new(&mut *f);
        buf.clear();
        let skipped = r.read_until(b'\n', &mut buf)? as u64;
        let start = mid - 1 + skipped;
        if start >= hi {
            hi = mid;
            continue;
        }
        buf.clear();
        r.read_until(b'\n', &mut buf)?;
        let line = String::from_utf8_lossy(&buf);
        match parse_line(line.trim_end_matches('\n')) {
            Some((lid, Line::Finished(fin))) if lid == id => return Ok(Some(fin)),
            Some((lid, _)) if lid < id => lo = start + buf.len() as u64,
            Some(_) => hi = start,
            // A line we cannot read cannot be bisected past: scan the rest.
            None => break,
        }
    }
    f.seek(SeekFrom::Start(lo))?;
    for line in BufReader::new(&mut *f).take(hi.saturating_sub(lo)).lines() {
        if let Some((lid, Line::Finished(fin))) = parse_line(&line?)
            && lid == id
        {
            return Ok(Some(fin));
        }
    }
    Ok(None)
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

    fn done(rec: &str) -> Finished {
        Finished::Done { recording: rec.into(), points: 7, triangles: 9, seconds: 0.5 }
    }

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("uw-journal-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    /// A written pair reads back equal; after a restart unfinished ids are pending and finished
    /// ones are looked up from disk; a flipped byte is caught by the checksum.
    #[test]
    fn journal_round_trip_and_restart() {
        let dir = scratch("rt");
        let (j, st) = Journal::open(&dir).unwrap();
        assert_eq!(st, Startup::default());
        j.write(1, &pair(1)).unwrap();
        j.write(2, &pair(2)).unwrap();
        assert_eq!(j.read(2).unwrap(), pair(2));
        j.opened("rec.mcap").unwrap();
        j.recorded(1, &done("rec.mcap")).unwrap();
        assert!(!j.path(1).exists(), "a recorded pair leaves the pending folder");
        assert_eq!(j.lookup(1).unwrap(), Some(done("rec.mcap")));
        j.sync().unwrap();
        j.sealed("rec.mcap").unwrap();
        drop(j);
        let (j, st) = Journal::open(&dir).unwrap();
        assert_eq!((st.pending, st.max_id, st.finished), (vec![2], 2, 1));
        assert!(st.unsealed.is_empty(), "a sealed recording is not read again");
        assert_eq!(j.lookup(1).unwrap(), Some(done("rec.mcap")));
        assert_eq!(j.lookup(2).unwrap(), None);
        let p = j.path(2);
        let mut b = std::fs::read(&p).unwrap();
        b[40] ^= 1;
        std::fs::write(&p, b).unwrap();
        assert!(j.read(2).unwrap_err().to_string().contains("checksum"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Compaction over several runs: every finished id is found (bisection over thousands of
    /// sorted lines, then this run's), each once, the newest line winning; a torn last line and
    /// `writing` lines are dropped; recordings opened and not sealed, and the recording an
    /// earlier version's `writing` line of a pending pair names, are reported unsealed and kept
    /// named through the compaction (until sealed); a pending file of a finished id is removed;
    /// the first journal format (no header) is read.
    #[test]
    fn compaction_keeps_one_line_per_id_and_lookups_find_them() {
        let dir = scratch("compact");
        std::fs::create_dir_all(dir.join("journal")).unwrap();
        // The first format: one line per id, no header, in completion order.
        let mut v1 = String::new();
        for id in (1..=3000u64).rev() {
            v1.push_str(&format!("{id} done old-{id}.mcap\n"));
        }
        std::fs::write(dir.join("journal/done.log"), v1).unwrap();
        let (j, st) = Journal::open(&dir).unwrap();
        assert_eq!((st.finished, st.max_id), (3000, 3000));
        for id in [1, 2, 1500, 2999, 3000] {
            let Some(Finished::Done { recording, .. }) = j.lookup(id).unwrap() else {
                panic!("{id}")
            };
            assert_eq!(recording, format!("old-{id}.mcap"));
        }
        assert_eq!(j.lookup(3001).unwrap(), None);
        // A second run: new ids, one id finished again (failed this time), one pending pair
        // that was being written, one whose pending file outlived its done line.
        j.write(3001, &pair(1)).unwrap();
        j.write(3002, &pair(2)).unwrap();
        j.opened("new.mcap").unwrap();
        j.opened("sealed.mcap").unwrap();
        j.append("3001 writing old.mcap\n", true).unwrap();
        j.recorded(3002, &done("new.mcap")).unwrap();
        j.sealed("sealed.mcap").unwrap();
        std::fs::write(j.path(3002), b"left behind by a crash").unwrap();
        j.finish(7, &Finished::Failed { reason: "line\nbreak".into() }).unwrap();
        {
            let mut log = j.done_log.lock().unwrap();
            log.write_all(b"3003 do").unwrap(); // torn
        }
        drop(j);
        let (j, st) = Journal::open(&dir).unwrap();
        assert_eq!(st.pending, vec![3001]);
        let unsealed: Vec<&str> = st.unsealed.iter().map(String::as_str).collect();
        assert_eq!(unsealed, ["new.mcap", "old.mcap"]);
        assert_eq!((st.finished, st.max_id), (3001, 3002));
        assert!(!j.path(3002).exists());
        assert_eq!(j.lookup(7).unwrap(), Some(Finished::Failed { reason: "line break".into() }));
        assert_eq!(j.lookup(3002).unwrap(), Some(done("new.mcap")));
        assert_eq!(j.lookup(3003).unwrap(), None);
        let text = std::fs::read_to_string(dir.join("journal/done.log")).unwrap();
        let (ids, marks): (Vec<&str>, Vec<&str>) =
            text.lines().skip(1).partition(|l| !l.starts_with("open "));
        let ids: Vec<u64> =
            ids.iter().map(|l| l.split(' ').next().unwrap().parse().unwrap()).collect();
        assert!(ids.windows(2).all(|w| w[0] < w[1]), "sorted, one line per id");
        assert_eq!(ids.len(), 3001);
        assert!(!text.contains("writing"));
        assert_eq!(marks, ["open new.mcap", "open old.mcap"], "after the sorted part");
        // Sealed, they are gone at the next start; the lookups still work.
        j.sealed("new.mcap").unwrap();
        j.sealed("old.mcap").unwrap();
        drop(j);
        let (j, st) = Journal::open(&dir).unwrap();
        assert!(st.unsealed.is_empty());
        assert_eq!(j.lookup(3002).unwrap(), Some(done("new.mcap")));
        assert!(j.lookup(1500).unwrap().is_some());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
