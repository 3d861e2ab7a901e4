//! The workers: each takes a pair from the queue and reconstructs it through the shared
//! pipeline (on the one thread pool); one writer thread writes each result into the recording,
//! fsyncs it, and only then marks the pair done in the journal (under the recorder's lock: see
//! [`super::recorder`]). Writing (mesh and image encoding, compression, the fsync) overlaps
//! the next reconstruction, as `process`'s writer thread does.

use super::journal::Finished;
use super::state::{Job, PairState, Shared};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::sync::mpsc::{Receiver, SyncSender};
use std::time::{Duration, Instant};
use uw_pipeline::{Reconstruction, StereoInput};

/// A reconstructed pair on its way to the writer.
pub struct Computed {
    job: Job,
    left_ns: u64,
    right_ns: u64,
    recon: Reconstruction,
    /// When the worker took the pair.
    started: Instant,
}

/// The channel from the workers to the writer: one result waiting per worker at most.
pub fn channel(workers: usize) -> (SyncSender<Computed>, Receiver<Computed>) {
    std::sync::mpsc::sync_channel(workers.max(1))
}

/// Takes jobs until the queue is empty and the server stops; results go to `out`.
pub fn worker(shared: &Arc<Shared>, out: &SyncSender<Computed>) {
    loop {
        let job = {
            let mut q = shared.queue.lock().unwrap_or_else(|p| p.into_inner());
            loop {
                if let Some(j) = q.pop_front() {
                    break Some(j);
                }
                if shared.stop_workers.load(Ordering::Acquire) {
                    break None;
                }
                q = shared
                    .wake
                    .wait_timeout(q, Duration::from_millis(200))
                    .unwrap_or_else(|p| p.into_inner())
                    .0;
            }
        };
        let Some(job) = job else { return };
        if let Some(c) = compute(shared, job) {
            if let Err(back) = out.send(c) {
                // The writer is gone (it is not while workers run): the journal keeps the pair.
                set_state(shared, back.0.job.id, PairState::Queued);
                shared.release();
            }
        } else {
            shared.release();
        }
    }
}

/// Writes results until every worker has stopped.
pub fn writer(shared: &Arc<Shared>, results: Receiver<Computed>) {
    for c in results.iter() {
        record(shared, c);
        shared.release();
    }
}

fn set_state(shared: &Shared, id: u64, st: PairState) {
    shared.states.lock().unwrap_or_else(|p| p.into_inner()).set(id, st);
}

fn fail(shared: &Shared, id: u64, reason: String) {
    let f = Finished::Failed { reason };
    if let Err(e) = shared.journal.finish(id, &f) {
        shared.set_error(format!("{e:#}"));
    }
    shared.metrics.failed.fetch_add(1, Ordering::Relaxed);
    set_state(shared, id, PairState::Finished(f));
}

/// Reconstructs `job`'s pair; `None` if it failed (marked so in the journal).
fn compute(shared: &Arc<Shared>, job: Job) -> Option<Computed> {
    set_state(shared, job.id, PairState::Processing);
    let pair = match job.pair.clone() {
        Some(p) => p,
        None => match shared.journal.read(job.id) {
            Ok(p) => Arc::new(p),
            Err(e) => {
                fail(shared, job.id, format!("{e:#}"));
                return None;
            }
        },
    };
    let (left_ns, right_ns) = (pair.left_ns, pair.right_ns);
    let input = StereoInput {
        left: pair.left.clone(),
        right: pair.right.clone(),
        left_mask: pair.left_mask.clone(),
        right_mask: pair.right_mask.clone(),
    };
    drop(pair);
    let started = Instant::now();
    match shared.cfg.pipeline.reconstruct(&shared.cfg.rig, &input, &mut |_, _| {}) {
        Ok(recon) => {
            Some(Computed { job: Job { pair: None, ..job }, left_ns, right_ns, recon, started })
        }
        Err(e) => {
            fail(shared, job.id, e.to_string());
            None
        }
    }
}

/// Records a reconstructed pair and marks it done.
fn record(shared: &Arc<Shared>, c: Computed) {
    let Computed { job, left_ns, right_ns, recon, started: t } = c;
    let rec = uw_capture::process::frame_record(job.id, left_ns, right_ns, &recon, None, &[]);
    let mut metrics = serde_json::to_value(&rec).unwrap_or_default();
    // Seconds from the 202 to the result being written (the load script's latency).
    metrics["latency_s"] = serde_json::json!(job.accepted.elapsed().as_secs_f64());
    let out = uw_capture::FrameOutput {
        index: job.id,
        stamp_ns: left_ns,
        recon: &recon,
        metrics: &metrics,
    };
    // Write and fsync; on failure keep the pair in the journal and retry (the queue stays).
    let (points, triangles) = (rec.scores.points.unwrap_or(0), rec.triangles);
    let mut backoff = Duration::from_millis(200);
    let done = loop {
        let res = shared.recorder.lock().unwrap_or_else(|p| p.into_inner()).write(
            &out,
            &shared.journal,
            |recording| Finished::Done {
                recording,
                points,
                triangles,
                seconds: t.elapsed().as_secs_f64(),
            },
        );
        match res {
            Ok((done, bytes, not_noted)) => {
                shared.metrics.recorded_bytes.store(bytes, Ordering::Relaxed);
                if let Some(e) = not_noted {
                    // The result is in the recording, which stays unsealed: the next start
                    // finds it there.
                    shared.set_error(format!("{e:#}"));
                }
                break Some(done);
            }
            Err(e) => {
                shared.metrics.record_errors.fetch_add(1, Ordering::Relaxed);
                shared.set_error(format!(
                    "recording pair {}: {e:#} (retrying; the pair stays in the journal)",
                    job.id
                ));
                if shared.stop_workers.load(Ordering::Acquire)
                    || (shared.draining.load(Ordering::Acquire) && backoff > Duration::from_secs(4))
                {
                    // Shutting down with a broken output: the journal keeps the pair for the next run.
                    break None;
                }
                std::thread::sleep(backoff);
                backoff = (backoff * 2).min(Duration::from_secs(5));
            }
        }
    };
    let Some(done) = done else {
        set_state(shared, job.id, PairState::Queued);
        return;
    };
    if let Some(l) = &shared.live {
        l.publish(&out);
    }
    shared.metrics.processed.fetch_add(1, Ordering::Relaxed);
    shared.metrics.latency(job.accepted.elapsed().as_secs_f64());
    shared.completed();
    set_state(shared, job.id, PairState::Finished(done));
}
