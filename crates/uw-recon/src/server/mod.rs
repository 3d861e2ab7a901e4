//! The ingest server behind `uw-recon serve`.
//!
//! # Parts
//!
//! - [`connections`]: the HTTP edge (hyper on tokio) and its limits against hostile clients;
//! - [`state`]: the queue, its admission rule, what became of each pair;
//! - [`workers`]: reconstruction, recording, marking done;
//! - [`replay`]: `--replay`, a recording's pairs submitted as if live;
//! - [`journal`], [`recorder`]: what is on disk; [`live`]: the Foxglove view; [`metrics`].
//!
//! # Durability
//!
//! A pair is acknowledged (`202` with its id) only once it is in the journal on disk
//! ([`journal`]): written, fsynced, renamed, folder fsynced. Workers take pairs from a bounded
//! queue, reconstruct them through the shared pipeline, write the result into a recording the
//! journal names as open, fsync it, and only then mark the pair done in the journal (that line
//! is made durable before the recording is finished and sealed). Every folder whose entries
//! change (a new recording, a journal entry, the journal's own folders) is fsynced before a
//! pair that depends on it is acknowledged or dropped from the journal, so a power cut, not
//! only a killed process, loses no acknowledged pair. At the next start, every recording that
//! was being written is recovered up to its last intact chunk ([`uw_capture::recover`]); every
//! id found in a recording left unsealed is marked done, and every other acknowledged pair not
//! marked done is processed again: every acknowledged id ends up in exactly one recording. `SIGTERM` (or `SIGINT`)
//! drains: new pairs get `503`, queued ones are finished, the recording is closed, the process
//! exits 0.
//!
//! # Back-pressure
//!
//! The queue holds at most `--queue` pairs (waiting or being processed). A pair beyond that is
//! refused with `429 Too Many Requests` and a `Retry-After` (seconds: the queue depth over the
//! recent processing rate), before its body is read; a pair that cannot be journaled (disk
//! full, folder unwritable) gets `503` with the reason and the queue carries on.
//!
//! # Memory
//!
//! Bounded by the limits ([`connections::Limits`]): connections, uploads in flight (each at most
//! the body limit), the decode budget, the queue; finished pairs' states are kept for the most
//! recent [`state::FINISHED_IN_MEMORY`], older ones are read from the journal when asked for.
//!
//! # Threads
//!
//! The tokio runtime (two I/O threads, and its blocking pool for decoding images and
//! journaling, bounded by the uploads in flight), `--workers` workers (each reconstructs on the
//! shared pool), one writer (recordings and the journal's `done` lines), a replay thread with `--replay`, and the Foxglove WebSocket server's runtime.

pub mod connections;
pub mod journal;
pub mod live;
pub mod metrics;
pub mod recorder;
pub mod replay;
pub mod state;
pub mod workers;

use anyhow::{Context, Result, bail};
pub use connections::Limits;
use journal::{Finished, Journal, create_dir_durable, sync_dir};
use metrics::Metrics;
use recorder::Recorder;
use state::{Job, PairStates, Shared};
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::io::Write;
use std::net::{SocketAddr, TcpListener};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};
use uw_capture::ingest::IngestRules;
use uw_core::rig::Rig;
use uw_pipeline::Pipeline;

/// Everything `serve` is configured with.
#[derive(Debug, Clone)]
pub struct Config {
    /// Address to listen on.
    pub listen: SocketAddr,
    /// Bearer token required on every request (required for non-loopback addresses).
    pub token: Option<String>,
    /// Journal and recordings.
    pub out: PathBuf,
    /// Queue capacity (pairs waiting or being processed).
    pub queue: usize,
    /// The rig.
    pub rig: Rig,
    /// The pipeline.
    pub pipeline: Pipeline,
    /// Workers.
    pub workers: usize,
    /// Largest left/right stamp difference, ns.
    pub tolerance_ns: u64,
    /// A new recording after this many pairs.
    pub roll_pairs: u64,
    /// A new recording after this many bytes.
    pub roll_bytes: u64,
    /// Foxglove live WebSocket address (loopback), `None`: off.
    pub live: Option<SocketAddr>,
    /// Replay this recording as if live, at this rate.
    pub replay: Option<(PathBuf, f64)>,
    /// Limits of the HTTP edge.
    pub limits: Limits,
    /// Mesh step of the recorded mesh.
    pub mesh_step: u32,
}

impl Config {
    /// The image size pairs must have: the rig's first calibration's.
    pub fn image_size(&self) -> Option<(u32, u32)> {
        self.rig.calibrations.first().map(|c| (c.left.width, c.left.height))
    }
}

impl Shared {
    /// What a pushed pair must satisfy.
    pub fn ingest_rules(&self) -> IngestRules {
        IngestRules {
            tolerance_ns: self.cfg.tolerance_ns,
            size: self.cfg.image_size(),
            max_body_bytes: self.cfg.limits.max_body_bytes,
            ..Default::default()
        }
    }
}

/// Runs the server until SIGTERM/SIGINT (then drains and returns).
pub fn run(cfg: Config) -> Result<()> {
    if !cfg.listen.ip().is_loopback() && cfg.token.is_none() {
        bail!(
            "--listen {} is not a loopback address: give --token TOKEN (clients send `Authorization: Bearer TOKEN`)",
            cfg.listen
        );
    }
    let approximation =
        cfg.pipeline.approximation_notice(&cfg.rig).context("the rig's calibration")?.message();
    if let Some(m) = &approximation {
        eprintln!("serve: {m}");
    }
    let rec_dir = cfg.out.join("recordings");
    create_dir_durable(&rec_dir)
        .with_context(|| format!("cannot create {}; give a writable --out", rec_dir.display()))?;
    recover_recordings(&rec_dir);
    let (journal, startup) = Journal::open(&cfg.out)?;
    let mut pending = startup.pending.clone();
    // Results recorded by the last run in recordings it did not seal: their `done` lines may
    // have been lost (and the pending files removed).
    let pending_set: BTreeSet<u64> = pending.iter().copied().collect();
    let found = recorded_ids(&rec_dir, &startup.unsealed, |id| {
        pending_set.contains(&id) || matches!(journal.lookup(id), Ok(None))
    });
    for (id, done) in &found {
        journal.recorded(*id, done)?;
    }
    journal.sync()?;
    for rec in &startup.unsealed {
        journal.sealed(rec)?;
    }
    journal.sync()?;
    pending.retain(|id| !found.contains_key(id));
    let max_id = startup.max_id.max(found.keys().next_back().copied().unwrap_or(0));
    if !found.is_empty() {
        eprintln!(
            "serve: {} acknowledged pairs were already in a recording; marked done",
            found.len()
        );
    }
    let live = match cfg.live {
        Some(addr) => Some(live::Live::start(addr).with_context(|| format!("--live {addr}"))?),
        None => None,
    };
    let listener = TcpListener::bind(cfg.listen)
        .with_context(|| format!("cannot listen on {}", cfg.listen))?;
    listener.set_nonblocking(true)?;
    let local = listener.local_addr()?;
    let recorder =
        Recorder::new(rec_dir, cfg.roll_pairs, cfg.roll_bytes, cfg.rig.clone(), cfg.mesh_step);
    let budget_kib = cfg.limits.decode_budget_bytes.div_ceil(1024).min(u32::MAX as u64) as usize;
    let shared = Arc::new(Shared {
        metrics: Metrics::default(),
        journal,
        states: Mutex::new(PairStates::default()),
        queue: Mutex::new(VecDeque::new()),
        wake: Condvar::new(),
        depth: AtomicUsize::new(0),
        next_id: AtomicU64::new(max_id + 1),
        draining: AtomicBool::new(false),
        stop_workers: AtomicBool::new(false),
        connections: AtomicUsize::new(0),
        posts_in_flight: AtomicUsize::new(0),
        recorder: Mutex::new(recorder),
        live,
        last_error: Mutex::new(None),
        done_times: Mutex::new(VecDeque::new()),
        started: Instant::now(),
        decode_budget: tokio::sync::Semaphore::new(budget_kib),
        approximation,
        cfg,
    });
    shared.metrics.queue_capacity.store(shared.cfg.queue as u64, Ordering::Relaxed);
    // Pairs acknowledged before a crash: first in line (they may exceed the capacity).
    for id in &pending {
        shared.depth.fetch_add(1, Ordering::AcqRel);
        shared.push(Job { id: *id, pair: None, accepted: Instant::now() });
    }
    shared.metrics.recovered.store(pending.len() as u64, Ordering::Relaxed);
    if !pending.is_empty() {
        eprintln!("serve: {} acknowledged pairs from the journal are queued again", pending.len());
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .max_blocking_threads(shared.cfg.limits.max_inflight_posts.max(1) + 4)
        .thread_name("uw-serve-io")
        .enable_all()
        .build()
        .context("cannot start the I/O runtime")?;
    // Signals are caught from here on (before the address line: a script may signal at once).
    let (mut term, mut int) = rt.block_on(async {
        use tokio::signal::unix::{SignalKind, signal};
        Ok::<_, std::io::Error>((
            signal(SignalKind::terminate())?,
            signal(SignalKind::interrupt())?,
        ))
    })?;
    let (results_tx, results_rx) = workers::channel(shared.cfg.workers);
    let mut workers = Vec::new();
    for w in 0..shared.cfg.workers.max(1) {
        let s = shared.clone();
        let tx = results_tx.clone();
        workers.push(
            std::thread::Builder::new()
                .name(format!("uw-serve-worker-{w}"))
                .spawn(move || workers::worker(&s, &tx))?,
        );
    }
    drop(results_tx);
    let writer = {
        let s = shared.clone();
        std::thread::Builder::new()
            .name("uw-serve-writer".into())
            .spawn(move || workers::writer(&s, results_rx))?
    };
    let stop_replay = Arc::new(AtomicBool::new(false));
    let replay = shared.cfg.replay.clone().map(|(path, rate)| {
        let s = shared.clone();
        let stop = stop_replay.clone();
        std::thread::Builder::new()
            .name("uw-serve-replay".into())
            .spawn(move || replay::replay_loop(&s, &path, rate, &stop))
    });
    // The address line is what scripts wait for.
    println!(
        "{}",
        serde_json::json!({"listening": local.to_string(), "live": shared.live.as_ref().map(|l| l.addr().to_string()), "out": shared.cfg.out, "queued_from_journal": pending.len()})
    );
    std::io::stdout().flush().ok();
    let s = shared.clone();
    let served = rt.block_on(async move {
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(connections::serve(s.clone(), listener, async move {
            let _ = stop_rx.await;
        }));
        tokio::select! {
            _ = term.recv() => {}
            _ = int.recv() => {}
        }
        // Drain: refuse new pairs, finish the queue (still answering status and health).
        eprintln!(
            "serve: shutting down; draining {} queued pairs",
            s.depth.load(Ordering::Relaxed)
        );
        s.draining.store(true, Ordering::Release);
        while s.depth.load(Ordering::Acquire) > 0 {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let _ = stop_tx.send(());
        server.await
    });
    stop_replay.store(true, Ordering::Release);
    if let Some(Ok(h)) = replay {
        let _ = h.join();
    }
    shared.stop_workers.store(true, Ordering::Release);
    shared.wake.notify_all();
    for w in workers {
        let _ = w.join();
    }
    // The workers' senders are gone: the writer finishes what they handed it and stops.
    let _ = writer.join();
    let closed = shared.recorder.lock().unwrap_or_else(|p| p.into_inner()).close(&shared.journal);
    if let Err(e) = closed {
        eprintln!("serve: {e:#}");
    }
    rt.shutdown_timeout(Duration::from_secs(1));
    match served {
        Ok(Ok(())) => {}
        Ok(Err(e)) => eprintln!("serve: {e}"),
        Err(e) => eprintln!("serve: the HTTP task failed: {e}"),
    }
    eprintln!(
        "serve: stopped; {} accepted, {} processed, {} failed",
        shared.metrics.accepted.load(Ordering::Relaxed),
        shared.metrics.processed.load(Ordering::Relaxed),
        shared.metrics.failed.load(Ordering::Relaxed)
    );
    Ok(())
}

/// Recordings a killed run left unfinished (they do not end with the MCAP magic) are rewritten
/// complete, up to their damage; one with nothing intact is moved aside (`*.mcap.damaged`), an
/// empty one removed; then the folder is fsynced.
fn recover_recordings(rec_dir: &Path) {
    let mut entries: Vec<PathBuf> = match std::fs::read_dir(rec_dir) {
        Ok(d) => d.filter_map(|e| e.ok().map(|e| e.path())).collect(),
        Err(e) => {
            eprintln!("serve: cannot list {}: {e}", rec_dir.display());
            return;
        }
    };
    entries.sort();
    for p in entries {
        match p.extension().and_then(|e| e.to_str()) {
            Some("recovering") => {
                let _ = std::fs::remove_file(&p);
                continue;
            }
            Some("mcap") => {}
            _ => continue,
        }
        if ends_complete(&p) {
            continue;
        }
        match uw_capture::recover::recover(&p) {
            Ok(Some(r)) => eprintln!(
                "serve: recovered {} ({} messages kept): {}",
                p.display(),
                r.messages,
                r.damage
            ),
            Ok(None) => {}
            Err(e) => {
                // Created but nothing made durable in it (a power cut right after creating it):
                // there is no result in it to keep.
                if std::fs::metadata(&p).is_ok_and(|m| m.len() == 0) {
                    let _ = std::fs::remove_file(&p);
                    continue;
                }
                let aside = p.with_extension("mcap.damaged");
                eprintln!(
                    "serve: {} is not readable ({e}); moved to {}",
                    p.display(),
                    aside.display()
                );
                let _ = std::fs::rename(&p, &aside);
            }
        }
    }
    if let Err(e) = sync_dir(rec_dir) {
        eprintln!("serve: cannot fsync {}: {e}", rec_dir.display());
    }
}

/// Whether a recording ends with the MCAP magic, as every recording the server finished does
/// (the footer and the magic are its last bytes, written and fsynced last): one cut short by a
/// crash never does, so the full read of [`uw_capture::recover::recover`] is needed only for
/// those, not for every finished recording at every start.
fn ends_complete(path: &Path) -> bool {
    use std::io::{Read, Seek, SeekFrom};
    const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
    let mut tail = [0u8; 8];
    std::fs::File::open(path)
        .and_then(|mut f| {
            f.seek(SeekFrom::End(-8))?;
            f.read_exact(&mut tail)
        })
        .is_ok_and(|_| &tail == MAGIC)
}

/// The ids in `recordings` (their `/metrics` messages) that `wanted` accepts, with what the
/// message says.
fn recorded_ids(
    rec_dir: &Path,
    recordings: &BTreeSet<String>,
    wanted: impl Fn(u64) -> bool,
) -> BTreeMap<u64, Finished> {
    use uw_capture::reader::{Item, ReadOptions, RecordingReader};
    let mut found = BTreeMap::new();
    for rec in recordings {
        if rec.contains('/') || rec.contains("..") {
            continue;
        }
        let Ok(mut r) = RecordingReader::open(&rec_dir.join(rec), ReadOptions::default()) else {
            continue;
        };
        for item in r.by_ref() {
            let Item::Message(m) = item else { continue };
            if m.channel.topic != "/metrics" {
                continue;
            }
            let Ok(v) = serde_json::from_slice::<serde_json::Value>(&m.data) else { continue };
            if let Some(id) = v["index"].as_u64().filter(|id| wanted(*id)) {
                let n = |k: &str| v[k].as_u64().unwrap_or(0) as usize;
                found.insert(
                    id,
                    Finished::Done {
                        recording: rec.to_string(),
                        points: n("points"),
                        triangles: n("triangles"),
                        seconds: v["latency_s"].as_f64().unwrap_or(0.0),
                    },
                );
            }
        }
    }
    found
}
