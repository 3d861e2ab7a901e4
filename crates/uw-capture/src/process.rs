//! Offline processing of a recording: frames in, pairs reconstructed by the one
//! [`uw_pipeline::Pipeline`], results out ([`crate::sink`]), with a summary.
//!
//! # Stages overlapped across frames
//!
//! Three threads, each holding at most [`ProcessOptions::queue`] pairs in flight: the **reader**
//! streams the recording (decompression, message decoding), pairs frames by time and attaches
//! masks and ground truth; the **compute** thread decodes the images of a pair and runs the
//! pipeline; the **writer** (the calling thread) scores the pair against its truth and writes it.
//! While pair `i` is reconstructed, pair `i + 1` is read and pair `i − 1` is scored and written.
//! The CPU-heavy parts (pipeline stages, ICP) run on the shared pool ([`uw_core::par`]); the
//! threads themselves are fixed (three per run, never one per pair).
//!
//! # Segments
//!
//! [`ProcessOptions::first_pair`] and [`ProcessOptions::max_pairs`] select a range of pair
//! indices (pairing is deterministic, so every run pairs the same way); pairs outside it are
//! never decoded. A batch splits a recording into such segments and runs them anywhere (see
//! `python -m uwcore.batch`): the per-frame results are the same as one run over the whole
//! recording.

use crate::error::{CaptureError, Result};
use crate::msgs::{Decoded, ImageLimits};
use crate::pairing::{Paired, Pairer, PairingOptions, PairingStats};
use crate::sink::{FolderSink, FrameOutput, McapSink, SinkOptions};
use crate::source::{Frame, McapSource, SourceEvent, SourceOptions, Truth};
use image::GrayImage;
use serde::Serialize;
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::time::Instant;
use uw_core::mesh::TriMesh;
use uw_core::pfm::FloatImage;
use uw_core::rectify::Side;
use uw_core::rig::Rig;
use uw_eval::{GroundTruth, Scores};
use uw_pipeline::{Pipeline, Reconstruction, StereoInput};

/// Options of [`process`].
#[derive(Debug, Clone)]
pub struct ProcessOptions {
    /// The reconstruction pipeline (matcher, depth range, ...).
    pub pipeline: Pipeline,
    /// Left/right pairing.
    pub pairing: PairingOptions,
    /// Topics and reader limits.
    pub source: SourceOptions,
    /// The recording sink.
    pub sink: SinkOptions,
    /// The rig; `None`: the recording's (`rig.json` attachment or calibration messages).
    pub rig: Option<Rig>,
    /// Score pairs that have ground truth (disparity metrics, shape RMSE after ICP).
    pub score: bool,
    /// First pair index processed.
    pub first_pair: u64,
    /// Pairs processed from `first_pair` on (`None`: all).
    pub max_pairs: Option<u64>,
    /// Image size limits.
    pub limits: ImageLimits,
    /// Also write each pair in `reconstruct`'s folder layout under this folder.
    pub folder_out: Option<PathBuf>,
    /// Pairs in flight between two stages.
    pub queue: usize,
}

impl Default for ProcessOptions {
    fn default() -> Self {
        ProcessOptions {
            pipeline: Pipeline::default(),
            pairing: PairingOptions::default(),
            source: SourceOptions::default(),
            sink: SinkOptions::default(),
            rig: None,
            score: true,
            first_pair: 0,
            max_pairs: None,
            limits: ImageLimits::default(),
            folder_out: None,
            queue: 2,
        }
    }
}

/// One pair ready for the compute stage: its frames (still encoded), masks and truth.
#[derive(Debug, Clone)]
pub struct PairJob {
    /// Pair index.
    pub index: u64,
    /// Left stamp, ns.
    pub left_ns: u64,
    /// Right stamp, ns.
    pub right_ns: u64,
    /// Left frame.
    pub left: Frame,
    /// Right frame.
    pub right: Frame,
    /// Left target mask.
    pub left_mask: Option<Frame>,
    /// Right target mask.
    pub right_mask: Option<Frame>,
    /// Ground-truth disparity (rectified left frame).
    pub truth_disparity: Option<FloatImage>,
    /// Ground-truth surface (left camera frame).
    pub truth_mesh: Option<TriMesh>,
    /// The rig.
    pub rig: Option<Arc<Rig>>,
}

/// What became of one pair.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameRecord {
    /// Pair index.
    pub index: u64,
    /// Left stamp, ns.
    pub left_stamp_ns: u64,
    /// Right stamp, ns.
    pub right_stamp_ns: u64,
    /// Triangles of the 2.5-D mesh.
    pub triangles: usize,
    /// FNV-1a digest of the disparity map's bits (equal maps, equal digests).
    pub disparity_digest: String,
    /// The scores ([`Scores`]: points and seconds always, the metrics against truth where the
    /// recording has it; all `None` for a failed pair), flattened into this record's JSON.
    #[serde(flatten)]
    pub scores: Scores,
    /// Seconds per stage (decode, the pipeline's stages, score, write).
    pub stage_seconds: BTreeMap<String, f64>,
    /// Why the pair failed (`None`: processed).
    pub error: Option<String>,
}

/// Progress of a run, reported after every pair.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessProgress {
    /// Pairs done (processed or failed).
    pub done: u64,
    /// Of those, failed.
    pub failed: u64,
    /// Pairs expected in the selected range, once known (`None` while reading).
    pub expected: Option<u64>,
    /// Seconds since the start.
    pub elapsed_s: f64,
    /// A line to show the user once, with the first pair of a new rig: what the rig's central
    /// approximation check says ([`uw_pipeline::ApproximationNotice::message`]), if anything.
    pub notice: Option<String>,
}

/// The result of [`process`]. `to_json` gives the documented summary keys.
#[derive(Debug, Clone, Default)]
pub struct ProcessSummary {
    /// Camera frames read (left + right).
    pub frames_read: u64,
    /// Pairing counts.
    pub pairing: PairingStats,
    /// Pairs in the selected range.
    pub selected: u64,
    /// Per-pair records of the selected range, in order.
    pub frames: Vec<FrameRecord>,
    /// Messages skipped (corrupt frames, unknown channels), with the first reasons.
    pub skipped: u64,
    /// The first skipped messages' reasons.
    pub skipped_examples: Vec<String>,
    /// Where the recording was damaged, if it was.
    pub damage: Option<String>,
    /// Wall seconds from the first byte to the last pair written.
    pub seconds: f64,
    /// The recording written.
    pub output: Option<PathBuf>,
    /// The matcher's name.
    pub matcher: String,
    /// Why the run stopped before the end of the selection (a learned stage's device or runtime
    /// failed: every later pair would fail the same way), with how to resume. The pairs before
    /// it are written; `frames_read`, the pairing counts and `selected` cover only what was read.
    pub stopped: Option<String>,
    /// The pair index it stopped at (the `--first-pair` that resumes it).
    pub stopped_at: Option<u64>,
    /// What the central approximation check said of each rig used (one line per rig that
    /// gave one: `warning: ...` or `note: ...`), as reported through the progress.
    pub notices: Vec<String>,
}

impl ProcessSummary {
    /// Pairs processed.
    pub fn processed(&self) -> u64 {
        self.frames.iter().filter(|f| f.error.is_none()).count() as u64
    }

    /// Pairs failed.
    pub fn failed(&self) -> u64 {
        self.frames.iter().filter(|f| f.error.is_some()).count() as u64
    }

    /// The summary: `frames_read`, `pairs`, `processed`, `failed` (count) with `failures`
    /// (index, stamp, reason), `pairs_per_second` (pairs done per wall second), `rmse_mm` (mean
    /// over the pairs with truth, `null` without), the pairing counts with reasons, skipped
    /// messages, damage, mean seconds per stage, `stopped` / `stopped_at` (why and where a lost
    /// device stopped the run, `null` if it ran to the end), `notices` (what the approximation
    /// check said of each rig) and every pair's record.
    pub fn to_json(&self) -> serde_json::Value {
        let done = self.frames.len() as f64;
        let rmse: Vec<f64> = self.frames.iter().filter_map(|f| f.scores.rmse_mm).collect();
        let means = Scores::mean(self.frames.iter().map(|f| &f.scores));
        let median = |v: &[f64]| {
            let mut s = v.to_vec();
            s.sort_by(f64::total_cmp);
            s.get(s.len() / 2).copied()
        };
        let mut stage: BTreeMap<String, (f64, usize)> = BTreeMap::new();
        for f in self.frames.iter().filter(|f| f.error.is_none()) {
            for (k, v) in &f.stage_seconds {
                let e = stage.entry(k.clone()).or_default();
                e.0 += v;
                e.1 += 1;
            }
        }
        let stage_mean: serde_json::Map<String, serde_json::Value> =
            stage.into_iter().map(|(k, (s, n))| (k, serde_json::json!(s / n as f64))).collect();
        let failures: Vec<_> = self
            .frames
            .iter()
            .filter_map(|f| f.error.as_ref().map(|e| serde_json::json!({"index": f.index, "left_stamp_ns": f.left_stamp_ns, "reason": e})))
            .collect();
        serde_json::json!({
            "frames_read": self.frames_read,
            "pairs": self.pairing.pairs,
            "selected_pairs": self.selected,
            "processed": self.processed(),
            "failed": self.failed(),
            "failures": failures,
            "pairs_per_second": if self.seconds > 0.0 { done / self.seconds } else { 0.0 },
            "seconds": self.seconds,
            "rmse_mm": means.rmse_mm,
            "rmse_mm_median": median(&rmse),
            "scored_pairs": rmse.len(),
            "bad_2_percent": means.bad_2_percent,
            "pairing": self.pairing.to_json(),
            "skipped_messages": self.skipped,
            "skipped_examples": self.skipped_examples,
            "damage": self.damage,
            "stage_seconds_mean": stage_mean,
            "matcher": self.matcher,
            "stopped": self.stopped,
            "stopped_at": self.stopped_at,
            "notices": self.notices,
            "output": self.output,
            "frames": self.frames,
        })
    }
}

/// FNV-1a over the disparity's f32 bits, as 16 hex digits ([`uw_core::digest`]).
pub fn disparity_digest(d: &FloatImage) -> String {
    uw_core::digest::f32_digest_hex(d.as_raw())
}

/// A mask (non-zero = target) of any decoded image.
fn mask_of(d: Decoded, what: &str) -> Result<GrayImage> {
    d.into_grey(what)
}

/// Decodes a job's images and masks into the pipeline's input.
pub fn decode_job(job: &PairJob, limits: &ImageLimits) -> Result<StereoInput> {
    let img = |f: &Frame| f.image.decode(limits, &f.origin).and_then(|d| d.into_rgb(&f.origin));
    let mask = |f: &Option<Frame>| {
        f.as_ref()
            .map(|f| f.image.decode(limits, &f.origin).and_then(|d| mask_of(d, &f.origin)))
            .transpose()
    };
    Ok(StereoInput {
        left: img(&job.left)?,
        right: img(&job.right)?,
        left_mask: mask(&job.left_mask)?,
        right_mask: mask(&job.right_mask)?,
    })
}

/// The per-frame figures written to `/metrics` and kept in [`FrameRecord`].
pub fn frame_record(
    job_index: u64,
    left_ns: u64,
    right_ns: u64,
    recon: &Reconstruction,
    scores: Option<&Scores>,
    extra: &[(&str, f64)],
) -> FrameRecord {
    let mut stage_seconds: BTreeMap<String, f64> = recon.timings.iter().cloned().collect();
    for (k, v) in extra {
        stage_seconds.insert(k.to_string(), *v);
    }
    let scores = scores.copied().unwrap_or(Scores {
        points: Some(recon.cloud.len()),
        seconds: Some(recon.seconds),
        ..Default::default()
    });
    FrameRecord {
        index: job_index,
        left_stamp_ns: left_ns,
        right_stamp_ns: right_ns,
        triangles: recon.mesh.as_ref().map_or(0, |m| m.triangles.len()),
        disparity_digest: disparity_digest(&recon.disparity.disparity),
        scores,
        stage_seconds,
        error: None,
    }
}

/// Scores a reconstruction against the job's truth (`None` without truth).
pub fn score_job(
    recon: &Reconstruction,
    truth_disparity: Option<&FloatImage>,
    truth_mesh: Option<&TriMesh>,
) -> Result<Option<Scores>> {
    if truth_disparity.is_none() && truth_mesh.is_none() {
        return Ok(None);
    }
    let gt = GroundTruth {
        disparity: truth_disparity.cloned(),
        mesh: truth_mesh.cloned(),
        depth_m: None,
    };
    Ok(Some(uw_eval::score(recon, &gt)?))
}

/// Bounded map: keeps the newest `cap` entries by insertion.
#[derive(Debug)]
struct Recent<K, V> {
    map: HashMap<K, V>,
    order: VecDeque<K>,
    cap: usize,
}

impl<K: std::hash::Hash + Eq + Clone, V> Recent<K, V> {
    fn new(cap: usize) -> Self {
        Recent { map: HashMap::new(), order: VecDeque::new(), cap }
    }
    fn get_mut_or(&mut self, k: K, make: impl FnOnce() -> V) -> &mut V {
        if !self.map.contains_key(&k) {
            if self.order.len() >= self.cap
                && let Some(old) = self.order.pop_front()
            {
                self.map.remove(&old);
            }
            self.order.push_back(k.clone());
            self.map.insert(k.clone(), make());
        }
        self.map.get_mut(&k).expect("inserted")
    }
    fn insert(&mut self, k: K, v: V) {
        if let Some(slot) = self.map.get_mut(&k) {
            *slot = v;
        } else {
            self.get_mut_or(k, || v);
        }
    }
    fn take(&mut self, k: &K) -> Option<V> {
        self.map.remove(k)
    }
}

/// What the reader thread reports at the end.
#[derive(Debug, Default)]
struct ReadReport {
    frames_read: u64,
    pairing: PairingStats,
    selected: u64,
    skipped: u64,
    skipped_examples: Vec<String>,
    damage: Option<String>,
}

/// Pairs frames, attaches masks and truth, and sends the selected pairs on.
struct Assembler {
    pairer: Pairer<Frame>,
    masks: Recent<(u8, u64), Frame>,
    truth: Recent<u64, (Option<FloatImage>, Option<TriMesh>)>,
    pending: VecDeque<Paired<Frame>>,
    rig: Option<Arc<Rig>>,
    fixed_rig: bool,
    tolerance: u64,
    first: u64,
    end: u64,
    report: ReadReport,
}

impl Assembler {
    fn event(&mut self, e: SourceEvent, tx: &mut dyn FnMut(PairJob) -> bool) -> bool {
        let stamp = match &e {
            SourceEvent::Frame(f) | SourceEvent::Mask(f) => Some(f.stamp_ns),
            SourceEvent::Truth { stamp_ns, .. } => Some(*stamp_ns),
            _ => None,
        };
        match e {
            SourceEvent::Frame(f) => {
                self.report.frames_read += 1;
                let paired = self.pairer.push(f.side, f.stamp_ns, f);
                self.pending.extend(paired);
            }
            SourceEvent::Mask(f) => {
                let k = (if f.side == Side::Left { 0 } else { 1 }, f.stamp_ns);
                self.masks.insert(k, f);
            }
            SourceEvent::Truth { stamp_ns, truth } => {
                let slot = self.truth.get_mut_or(stamp_ns, || (None, None));
                match *truth {
                    Truth::Disparity(d) => slot.0 = Some(d),
                    Truth::Mesh(m) => slot.1 = Some(m),
                }
            }
            SourceEvent::Rig(r) => {
                if !self.fixed_rig {
                    self.rig = Some(Arc::new(*r));
                }
            }
            SourceEvent::Skipped(reason) => {
                self.report.skipped += 1;
                if self.report.skipped_examples.len() < 100 {
                    self.report.skipped_examples.push(reason);
                }
            }
        }
        // A pair is complete once the stream has moved past it (its masks and truth, written
        // around its images, have been seen).
        if let Some(s) = stamp {
            while self
                .pending
                .front()
                .is_some_and(|p| p.left_ns.max(p.right_ns).saturating_add(self.tolerance) < s)
            {
                let p = self.pending.pop_front().expect("front");
                if !self.send(p, tx) {
                    return false;
                }
            }
        }
        true
    }

    /// Sends a settled pair on if it is in the selected range; `false` when the consumer hung up.
    fn send(&mut self, p: Paired<Frame>, tx: &mut dyn FnMut(PairJob) -> bool) -> bool {
        if p.index < self.first || p.index >= self.end {
            return true;
        }
        self.report.selected += 1;
        let (td, tm) = self.truth.take(&p.left_ns).unwrap_or((None, None));
        let job = PairJob {
            index: p.index,
            left_ns: p.left_ns,
            right_ns: p.right_ns,
            left_mask: self.masks.take(&(0, p.left_ns)),
            right_mask: self.masks.take(&(1, p.right_ns)),
            left: p.left,
            right: p.right,
            truth_disparity: td,
            truth_mesh: tm,
            rig: self.rig.clone(),
        };
        tx(job)
    }
}

/// Reads `events` to their end (or until `send` returns `false`), pairs the frames with
/// `opts.pairing` (its tolerance, and its overflow guard: a camera that stops sending does not
/// make the other one's frames pile up), attaches masks and ground truth (bounded: the newest
/// 256 masks and 64 truths wait for their pair) and hands each pair of the selected range
/// (`first_pair`, `max_pairs`) to `send`, in pairing order. This is what [`process`] reads with;
/// the server's `--replay` uses it too, so that both pair a recording the same way.
pub fn assemble_pairs<I: Iterator<Item = SourceEvent>>(
    events: &mut I,
    opts: &ProcessOptions,
    send: &mut dyn FnMut(PairJob) -> bool,
) -> PairingStats {
    assemble(events, opts, send).pairing
}

fn assemble<I: Iterator<Item = SourceEvent>>(
    events: &mut I,
    opts: &ProcessOptions,
    send: &mut dyn FnMut(PairJob) -> bool,
) -> ReadReport {
    let end = opts.max_pairs.map_or(u64::MAX, |n| opts.first_pair.saturating_add(n));
    let mut a = Assembler {
        pairer: Pairer::new(opts.pairing),
        masks: Recent::new(256),
        truth: Recent::new(64),
        pending: VecDeque::new(),
        rig: opts.rig.clone().map(Arc::new),
        fixed_rig: opts.rig.is_some(),
        tolerance: opts.pairing.tolerance_ns,
        first: opts.first_pair,
        end,
        report: ReadReport::default(),
    };
    let mut open = true;
    for e in events.by_ref() {
        if !a.event(e, send) {
            open = false;
            break;
        }
    }
    if open {
        let (rest, stats) = std::mem::replace(&mut a.pairer, Pairer::new(opts.pairing)).finish();
        a.pending.extend(rest);
        a.report.pairing = stats;
        while let Some(p) = a.pending.pop_front() {
            if !a.send(p, send) {
                break;
            }
        }
    } else {
        a.report.pairing = a.pairer.stats().clone();
    }
    a.report
}

/// Processes the frames of `events` (any source) with `opts`, writing into `sink` (and the
/// folder layout with [`ProcessOptions::folder_out`]); `name` names the input in messages and
/// `damage` is asked at the end for where the input was damaged. See the module documentation.
pub fn process<I>(
    events: I,
    damage: impl FnOnce(&I) -> Option<String> + Send,
    mut sink: Option<&mut McapSink>,
    opts: &ProcessOptions,
    progress: &mut dyn FnMut(&ProcessProgress, Option<&FrameRecord>),
) -> Result<ProcessSummary>
where
    I: Iterator<Item = SourceEvent> + Send,
{
    let t0 = Instant::now();
    let q = opts.queue.max(1);
    let (job_tx, job_rx) = sync_channel::<PairJob>(q);
    let (res_tx, res_rx) = sync_channel::<(PairJob, Result<(Reconstruction, f64)>)>(q);
    let mut summary = ProcessSummary {
        matcher: opts.pipeline.estimator.name().to_string(),
        ..Default::default()
    };
    let mut rig_attached = false;
    let mut checked_rig: Option<Arc<Rig>> = None;
    let mut first_error: Option<CaptureError> = None;
    let report = std::thread::scope(|scope| -> Result<ReadReport> {
        let reader = std::thread::Builder::new()
            .name("uw-process-read".into())
            .spawn_scoped(scope, move || {
                let mut events = events;
                let mut report = assemble(&mut events, opts, &mut |job| job_tx.send(job).is_ok());
                report.damage = damage(&events);
                report
            })
            .map_err(|e| CaptureError::Input(format!("cannot start the reader thread: {e}")))?;
        let compute = std::thread::Builder::new()
            .name("uw-process-compute".into())
            .spawn_scoped(scope, move || compute_loop(job_rx, res_tx, opts))
            .map_err(|e| CaptureError::Input(format!("cannot start the compute thread: {e}")))?;
        // The writer: this thread.
        let folder = opts.folder_out.as_ref().map(|d| FolderSink { dir: d.clone() });
        for (job, res) in res_rx.iter() {
            // Once per rig (a recording may bring a new calibration): the approximation check.
            // A rig whose calibrations cannot be checked fails its pairs with the reason anyway.
            let notice = match &job.rig {
                Some(r) if !checked_rig.as_ref().is_some_and(|c| Arc::ptr_eq(c, r)) => {
                    checked_rig = Some(r.clone());
                    opts.pipeline.approximation_notice(r).ok().and_then(|n| n.message())
                }
                _ => None,
            };
            summary.notices.extend(notice.clone());
            let rec = match res {
                Ok((recon, decode_s)) => {
                    let ts = Instant::now();
                    let scores = if opts.score {
                        score_job(&recon, job.truth_disparity.as_ref(), job.truth_mesh.as_ref())
                    } else {
                        Ok(None)
                    };
                    let score_s = ts.elapsed().as_secs_f64();
                    match scores {
                        Ok(scores) => {
                            let mut rec = frame_record(
                                job.index,
                                job.left_ns,
                                job.right_ns,
                                &recon,
                                scores.as_ref(),
                                &[("decode", decode_s), ("score", score_s)],
                            );
                            let tw = Instant::now();
                            let metrics = serde_json::to_value(&rec).unwrap_or_default();
                            let out = FrameOutput {
                                index: job.index,
                                stamp_ns: job.left_ns,
                                recon: &recon,
                                metrics: &metrics,
                            };
                            let written = (|| -> Result<()> {
                                if let Some(s) = sink.as_deref_mut() {
                                    if !rig_attached && let Some(rig) = &job.rig {
                                        s.attach_rig(rig, job.left_ns)?;
                                        rig_attached = true;
                                    }
                                    s.write_frame(&out)?;
                                }
                                if let Some(f) = &folder {
                                    let truth = job.truth_mesh.as_ref().filter(|_| opts.score);
                                    f.write_frame(&out, truth)?;
                                }
                                Ok(())
                            })();
                            rec.stage_seconds.insert("write".into(), tw.elapsed().as_secs_f64());
                            if let Err(e) = written {
                                // The output is broken: stop reading, report what was done.
                                first_error.get_or_insert(e);
                                break;
                            }
                            rec
                        }
                        Err(e) => failed_record(&job, format!("scoring failed: {e}")),
                    }
                }
                Err(e) if e.is_device() => {
                    // The device is gone: later pairs would fail the same way. Stop reading
                    // after this pair; what was written stays and the caller finishes the output.
                    let rest = opts.max_pairs.map_or(String::new(), |m| {
                        let end = opts.first_pair.saturating_add(m);
                        format!(" --max-pairs {}", end.saturating_sub(job.index))
                    });
                    summary.stopped_at = Some(job.index);
                    summary.stopped = Some(format!(
                        "stopped at pair {}: {e}; {} pairs before it were written (the pairing \
                         counts cover only what was read). Once the device works, or on the CPU \
                         backend, rerun the rest with --first-pair {}{rest} and another --out \
                         (the same --out would be overwritten)",
                        job.index,
                        summary.processed(),
                        job.index
                    ));
                    failed_record(&job, e.to_string())
                }
                Err(e) => failed_record(&job, e.to_string()),
            };
            let p = ProcessProgress {
                done: summary.frames.len() as u64 + 1,
                failed: summary.failed() + rec.error.is_some() as u64,
                expected: None,
                elapsed_s: t0.elapsed().as_secs_f64(),
                notice,
            };
            progress(&p, Some(&rec));
            summary.frames.push(rec);
            if summary.stopped.is_some() {
                break;
            }
        }
        drop(res_rx);
        compute.join().map_err(|_| CaptureError::Input("the compute thread panicked".into()))??;
        reader.join().map_err(|_| CaptureError::Input("the reader thread panicked".into()))
    })?;
    if let Some(e) = first_error {
        return Err(e);
    }
    summary.frames_read = report.frames_read;
    summary.pairing = report.pairing;
    summary.selected = report.selected;
    summary.skipped = report.skipped;
    summary.skipped_examples = report.skipped_examples;
    summary.damage = report.damage;
    summary.seconds = t0.elapsed().as_secs_f64();
    summary.output = sink.map(|s| s.path().to_path_buf());
    Ok(summary)
}

fn failed_record(job: &PairJob, reason: String) -> FrameRecord {
    FrameRecord {
        index: job.index,
        left_stamp_ns: job.left_ns,
        right_stamp_ns: job.right_ns,
        triangles: 0,
        disparity_digest: String::new(),
        scores: Scores::default(),
        stage_seconds: BTreeMap::new(),
        error: Some(reason),
    }
}

/// The compute stage: decode, check the rig, reconstruct. A pair without a rig fails the run
/// (nothing can be reconstructed without one).
fn compute_loop(
    rx: Receiver<PairJob>,
    tx: SyncSender<(PairJob, Result<(Reconstruction, f64)>)>,
    opts: &ProcessOptions,
) -> Result<()> {
    for job in rx.iter() {
        let Some(rig) = job.rig.clone() else {
            return Err(CaptureError::Input(
                "no rig: the recording has no rig.json attachment and no left/right foxglove.CameraCalibration messages before its first pair; give one with --rig".into(),
            ));
        };
        let t = Instant::now();
        let res = decode_job(&job, &opts.limits).and_then(|input| {
            let decode_s = t.elapsed().as_secs_f64();
            let recon = opts.pipeline.reconstruct(&rig, &input, &mut |_, _| {})?;
            Ok((recon, decode_s))
        });
        if tx.send((job, res)).is_err() {
            break;
        }
    }
    Ok(())
}

/// [`process`] of an MCAP file into an MCAP file (`output`, `None`: no recording).
pub fn process_file(
    input: &Path,
    output: Option<&Path>,
    opts: &ProcessOptions,
    progress: &mut dyn FnMut(&ProcessProgress, Option<&FrameRecord>),
) -> Result<ProcessSummary> {
    let source = McapSource::open(input, opts.source.clone())?;
    let mut sink = output.map(|p| McapSink::create(p, opts.sink)).transpose()?;
    let summary = process(
        source,
        |s| s.reader().damage().map(|d| d.to_string()),
        sink.as_mut(),
        opts,
        progress,
    )?;
    if let Some(s) = sink {
        s.finish()?;
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use uw_pipeline::{DisparityEstimator, MatchPair, Sgm};

    /// SGM that loses its "device" on the third pair it is given.
    #[derive(Debug, Default)]
    struct LosesDevice {
        calls: AtomicUsize,
    }

    impl DisparityEstimator for LosesDevice {
        fn name(&self) -> &str {
            "sgm-then-lost"
        }
        fn estimate(
            &self,
            pair: &MatchPair<'_>,
        ) -> uw_pipeline::Result<uw_core::stereo::DisparityResult> {
            if self.calls.fetch_add(1, Ordering::SeqCst) == 2 {
                return Err(uw_pipeline::Error::Device {
                    stage: "match".into(),
                    backend: "test".into(),
                    source: uw_gpu::Error::Readback("device lost".into()),
                });
            }
            Sgm::default().estimate(pair)
        }
    }

    /// A device lost mid-run stops the run instead of failing every later pair: of pairs 1-4
    /// the first 2 are processed and written, the 3rd (pair 3) is recorded as failed with the
    /// device error, the last is not tried; the summary says where it stopped and how to resume
    /// the selection, and the output recording (finished as usual) holds the 2 written pairs.
    /// A recording of `frames` frames of the swimming fish at 0.6 m, 160x120, 1 sample per
    /// pixel, no dropped frames or jitter, through the built-in rig `rig`, written to `path`.
    fn write_fish_sequence(rig: &str, frames: usize, path: &Path) {
        let rig = uw_core::presets::builtin_rig(rig).unwrap();
        let mut scene = uw_sim::scene::SceneSpec::new(uw_sim::scene::SceneKind::Fish, 0.6);
        scene.size = Some((160, 120));
        scene.supersample = 1;
        let mut spec = uw_sim::sequence::SequenceSpec::fish(scene, frames);
        spec.drop_probability = 0.0;
        spec.jitter_s = 0.0;
        crate::record_sequence::write_sequence(&spec, &rig, path, &mut |_| {}).unwrap();
    }

    #[test]
    fn a_lost_device_stops_the_run_and_keeps_what_was_written() {
        let dir = std::env::temp_dir().join(format!("uw-process-device-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (input, output) = (dir.join("in.mcap"), dir.join("out.mcap"));
        write_fish_sequence("housing", 5, &input);

        // Pairs 1-4 of 0-4: the device goes at the third pair given, pair 3.
        let est = Arc::new(LosesDevice::default());
        let opts = ProcessOptions {
            pipeline: Pipeline::default().with_estimator(est.clone()),
            queue: 1,
            first_pair: 1,
            max_pairs: Some(4),
            ..Default::default()
        };
        let mut seen = Vec::new();
        let s = process_file(&input, Some(&output), &opts, &mut |_, r| {
            seen.extend(r.map(|r| r.index));
        })
        .unwrap();
        assert_eq!((s.processed(), s.failed(), s.frames.len()), (2, 1, 3), "{:?}", s.stopped);
        assert_eq!(seen, [1, 2, 3], "progress sees every tried pair, the failed one too");
        assert_eq!(s.stopped_at, Some(3));
        let why = s.stopped.as_deref().expect("the run says it stopped");
        assert!(why.contains("stopped at pair 3") && why.contains("device lost"), "{why}");
        assert!(why.contains("--first-pair 3 --max-pairs 2") && why.contains("2 pairs"), "{why}");
        assert!(s.frames[2].error.as_deref().is_some_and(|e| e.contains("device lost")));
        assert_eq!(s.to_json()["stopped"], serde_json::json!(why));
        // The two written pairs are in the finished output: two /metrics messages, pairs 1, 2.
        let bytes = std::fs::read(&output).unwrap();
        let metrics: Vec<u64> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| m.unwrap())
            .filter(|m| m.channel.topic == "/metrics")
            .map(|m| {
                serde_json::from_slice::<serde_json::Value>(&m.data).unwrap()["index"]
                    .as_u64()
                    .unwrap()
            })
            .collect();
        assert_eq!(metrics, [1, 2]);
        std::fs::remove_dir_all(&dir).ok();
    }
    /// The approximation check reaches the user once per rig, with the first pair: on the
    /// `tank` rig (50 mm air gap) a run that triangulates with the approximation gets a
    /// warning naming `--exact`, the default (`auto`, exact on this rig) a note; both are in
    /// the summary's `notices`. On the `housing` rig nothing is said.
    #[test]
    fn the_approximation_check_is_reported_once_per_rig() {
        let dir = std::env::temp_dir().join(format!("uw-process-approx-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let notices = |rig: &str, t: uw_pipeline::config::Triangulation| {
            let input = dir.join(format!("{rig}.mcap"));
            if !input.exists() {
                write_fish_sequence(rig, 3, &input);
            }
            let mut pipeline = Pipeline::default();
            pipeline.options.triangulation = t;
            let opts = ProcessOptions { pipeline, score: false, ..Default::default() };
            let mut seen = Vec::new();
            let s = process_file(&input, None, &opts, &mut |p, _| seen.extend(p.notice.clone()))
                .unwrap();
            assert_eq!(s.processed(), 3, "{:?}", s.frames);
            assert_eq!(seen, s.notices, "progress and summary say the same, once");
            assert_eq!(s.to_json()["notices"], serde_json::json!(s.notices));
            s.notices
        };
        use uw_pipeline::config::Triangulation;
        let n = notices("tank", Triangulation::Approximate);
        assert!(n.len() == 1 && n[0].starts_with("warning: ") && n[0].contains("--exact"), "{n:?}");
        let n = notices("tank", Triangulation::Auto);
        assert!(n.len() == 1 && n[0].starts_with("note: "), "{n:?}");
        assert_eq!(notices("housing", Triangulation::Approximate), Vec::<String>::new());
        std::fs::remove_dir_all(&dir).ok();
    }
    /// A recording that brings a second rig mid-way (new calibration messages) gets a notice
    /// for each rig: on the `tank` rig with the approximation, two warnings, the second with
    /// the first pair after the new rig; with the same stream and one rig, one warning.
    #[test]
    fn a_new_rig_mid_recording_gets_its_own_notice() {
        let dir = std::env::temp_dir().join(format!("uw-process-rigs-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let input = dir.join("tank.mcap");
        write_fish_sequence("tank", 4, &input);
        let events: Vec<SourceEvent> =
            McapSource::open(&input, Default::default()).unwrap().collect();
        let first_rig = events
            .iter()
            .find_map(|e| match e {
                SourceEvent::Rig(r) => Some(r.clone()),
                _ => None,
            })
            .expect("the recording carries its rig");
        // The same rig again after the frames of the first two pairs (4 camera frames).
        let mut frames = 0;
        let mut two_rigs = Vec::new();
        for e in events.iter().cloned() {
            if matches!(e, SourceEvent::Frame(_)) {
                if frames == 4 {
                    two_rigs.push(SourceEvent::Rig(first_rig.clone()));
                }
                frames += 1;
            }
            two_rigs.push(e);
        }
        let mut pipeline = Pipeline::default();
        pipeline.options.triangulation = uw_pipeline::config::Triangulation::Approximate;
        let opts = ProcessOptions { pipeline, score: false, ..Default::default() };
        let run = |ev: Vec<SourceEvent>| {
            let mut at = Vec::new();
            let s = process(ev.into_iter(), |_| None, None, &opts, &mut |p, r| {
                if p.notice.is_some() {
                    at.extend(r.map(|r| r.index));
                }
            })
            .unwrap();
            assert_eq!(s.processed(), 4, "{:?}", s.frames);
            assert!(s.notices.iter().all(|n| n.starts_with("warning: ")), "{:?}", s.notices);
            at
        };
        assert_eq!(run(events), [0], "one rig: one notice, with the first pair");
        assert_eq!(run(two_rigs), [0, 2], "a notice for each rig, with its first pair");
        std::fs::remove_dir_all(&dir).ok();
    }
}
