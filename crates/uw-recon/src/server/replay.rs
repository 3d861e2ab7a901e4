//! `--replay`: the pairs of a recording submitted as if they arrived live, paired by
//! `process`'s assembler ([`uw_capture::process::assemble_pairs`]: the same tolerance, overflow
//! guard and mask matching), paced by their stamps / `rate` (`rate` 0: as fast as the queue
//! takes them), waiting while the queue is full.

use super::state::Shared;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use uw_capture::ingest::PushedPair;
use uw_capture::process::{PairJob, decode_job};

/// Replays `path` into the queue until it ends, the server drains or `stop` is set.
pub fn replay_loop(shared: &Arc<Shared>, path: &Path, rate: f64, stop: &AtomicBool) {
    let mut opts =
        uw_capture::ProcessOptions { rig: Some(shared.cfg.rig.clone()), ..Default::default() };
    opts.pairing.tolerance_ns = shared.cfg.tolerance_ns;
    let src = match uw_capture::McapSource::open(path, Default::default()) {
        Ok(s) => s,
        Err(e) => {
            shared.set_error(format!("--replay: {e}"));
            return;
        }
    };
    let (tx, rx) = std::sync::mpsc::sync_channel::<PairJob>(2);
    let t0 = Instant::now();
    let mut first: Option<u64> = None;
    std::thread::scope(|scope| {
        let opts = &opts;
        scope.spawn(move || {
            let mut src = src;
            let stats = uw_capture::process::assemble_pairs(&mut src, opts, &mut |job| {
                tx.send(job).is_ok()
            });
            if stats.unpaired_total() > 0 {
                eprintln!("serve: --replay: pairing {}", stats.to_json()["unpaired_by_reason"]);
            }
        });
        for job in rx.iter() {
            if stop.load(Ordering::Acquire) || shared.draining.load(Ordering::Acquire) {
                break;
            }
            let f = *first.get_or_insert(job.left_ns);
            if rate > 0.0 {
                let due =
                    Duration::from_secs_f64(job.left_ns.saturating_sub(f) as f64 / 1e9 / rate);
                if let Some(wait) = due.checked_sub(t0.elapsed()) {
                    std::thread::sleep(wait);
                }
            }
            let input = match decode_job(&job, &opts.limits) {
                Ok(i) => i,
                Err(e) => {
                    shared.set_error(format!("--replay: pair {}: {e}", job.index));
                    continue;
                }
            };
            let pair = Arc::new(PushedPair {
                left_ns: job.left_ns,
                right_ns: job.right_ns,
                left: input.left,
                right: input.right,
                left_mask: input.left_mask,
                right_mask: input.right_mask,
            });
            loop {
                match shared.admit(pair.clone()) {
                    Ok(_) => {
                        shared.metrics.replayed.fetch_add(1, Ordering::Relaxed);
                        break;
                    }
                    Err((429, _)) if !stop.load(Ordering::Acquire) => {
                        std::thread::sleep(Duration::from_millis(20))
                    }
                    Err((_, msg)) => {
                        shared.set_error(format!("--replay: {msg}"));
                        break;
                    }
                }
            }
        }
        drop(rx);
    });
}
