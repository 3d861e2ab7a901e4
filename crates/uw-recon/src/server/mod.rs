//! The ingest server behind `uw-recon serve`.
//!
//! # Durability
//!
//! A pair is acknowledged (`202` with its id) only once it is in the journal on disk
//! ([`journal`]): written, fsynced, renamed, folder fsynced. Workers take pairs from a bounded
//! queue, reconstruct them through the shared pipeline, write the result to the current
//! recording and fsync it, and only then mark the pair done in the journal. After a crash
//! (`kill -9`) and a restart, every acknowledged pair that is not marked done is processed
//! again, and every recording that was being written is recovered up to its last intact chunk
//! ([`uw_capture::recover`]), so it stays readable and every acknowledged id ends up in a
//! recording. `SIGTERM` (or `SIGINT`) drains: new pairs get `503`, queued ones are finished, the
//! recording is closed, the process exits 0.
//!
//! # Back-pressure
//!
//! The queue holds at most `--queue` pairs (waiting or being processed). A pair beyond that is
//! refused with `429 Too Many Requests` and a `Retry-After` (seconds: the queue depth over the
//! recent processing rate), before its body is read; a pair that cannot be journaled (disk
//! full, folder unwritable) gets `503` with the reason and the queue carries on.
//!
//! # Threads
//!
//! I/O threads only: one accept loop, one thread per open connection (at most
//! `--max-connections`), `--workers` workers (each reconstructs on the shared pool), a replay
//! thread with `--replay`, the signal thread, and the Foxglove WebSocket server's runtime.

pub mod journal;
pub mod live;
pub mod metrics;
pub mod recorder;

use anyhow::{Context, Result, bail};
use journal::Journal;
use metrics::Metrics;
use recorder::Recorder;
use std::collections::{HashMap, VecDeque};
use std::io::{BufReader, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};
use uw_capture::http::{Head, HttpError, HttpLimits, read_body, read_head, write_response};
use uw_capture::ingest::{IngestRules, PushedPair, parse_pair};
use uw_core::rig::Rig;
use uw_pipeline::{Pipeline, StereoInput};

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
    /// Open connections at most.
    pub max_connections: usize,
    /// HTTP limits.
    pub http: HttpLimits,
    /// Socket read/write timeout.
    pub io_timeout: Duration,
    /// Mesh step of the recorded mesh.
    pub mesh_step: u32,
}

/// The state of an accepted pair.
#[derive(Debug, Clone)]
enum PairState {
    Queued,
    Processing,
    Done { recording: String, points: usize, triangles: usize, seconds: f64 },
    Failed { reason: String },
}

/// A pair waiting for a worker (`pair` `None`: read it back from the journal).
struct Job {
    id: u64,
    pair: Option<Arc<PushedPair>>,
    accepted: Instant,
}

/// State shared by every thread.
struct Shared {
    cfg: Config,
    metrics: Metrics,
    journal: Journal,
    states: Mutex<HashMap<u64, PairState>>,
    queue: Mutex<VecDeque<Job>>,
    wake: Condvar,
    depth: AtomicUsize,
    next_id: AtomicU64,
    draining: AtomicBool,
    stop_accepting: AtomicBool,
    connections: AtomicUsize,
    recorder: Mutex<Recorder>,
    live: Option<live::Live>,
    last_error: Mutex<Option<(Instant, String)>>,
    /// Recent completion times, for the processing rate (`Retry-After`).
    done_times: Mutex<VecDeque<Instant>>,
    started: Instant,
}

impl Shared {
    fn set_error(&self, e: String) {
        eprintln!("serve: {e}");
        *self.last_error.lock().unwrap_or_else(|p| p.into_inner()) = Some((Instant::now(), e));
    }

    /// Pairs per second over the last completions (0 when unknown).
    fn rate(&self) -> f64 {
        let t = self.done_times.lock().unwrap_or_else(|p| p.into_inner());
        if t.len() < 2 {
            return 0.0;
        }
        let span = t.back().expect("len").duration_since(*t.front().expect("len")).as_secs_f64();
        if span > 0.0 { (t.len() - 1) as f64 / span } else { 0.0 }
    }

    /// Seconds a refused client should wait: the queue's drain time at the recent rate.
    fn retry_after(&self) -> u64 {
        let r = self.rate();
        let depth = self.depth.load(Ordering::Relaxed) as f64;
        if r > 0.0 { ((depth / r).ceil() as u64).clamp(1, 60) } else { 2 }
    }

    /// Reserves a queue slot; `false` when full.
    fn reserve(&self) -> bool {
        let cap = self.cfg.queue;
        self.depth
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |d| (d < cap).then_some(d + 1))
            .is_ok()
    }

    fn release(&self) {
        self.depth.fetch_sub(1, Ordering::AcqRel);
        self.metrics
            .queue_depth
            .store(self.depth.load(Ordering::Relaxed) as u64, Ordering::Relaxed);
    }

    fn push(&self, job: Job) {
        self.states.lock().unwrap_or_else(|p| p.into_inner()).insert(job.id, PairState::Queued);
        self.queue.lock().unwrap_or_else(|p| p.into_inner()).push_back(job);
        self.metrics
            .queue_depth
            .store(self.depth.load(Ordering::Relaxed) as u64, Ordering::Relaxed);
        self.wake.notify_one();
    }

    /// Journals and enqueues a checked pair: `Ok(id)`, or the status and message to answer.
    fn admit(&self, pair: Arc<PushedPair>) -> std::result::Result<u64, (u16, String)> {
        if self.draining.load(Ordering::Acquire) {
            return Err((
                503,
                "the server is shutting down; send the pair to the next instance".into(),
            ));
        }
        if !self.reserve() {
            self.metrics.rejected_full.fetch_add(1, Ordering::Relaxed);
            return Err((
                429,
                format!("the queue is full ({} pairs); retry later", self.cfg.queue),
            ));
        }
        let id = self.next_id.fetch_add(1, Ordering::AcqRel);
        if let Err(e) = self.journal.write(id, &pair) {
            self.release();
            self.metrics.rejected_unavailable.fetch_add(1, Ordering::Relaxed);
            self.set_error(format!("{e:#}"));
            return Err((503, format!("{e:#}; the pair was not accepted, queued pairs go on")));
        }
        self.metrics.accepted.fetch_add(1, Ordering::Relaxed);
        self.push(Job { id, pair: Some(pair), accepted: Instant::now() });
        Ok(id)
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
    let rec_dir = cfg.out.join("recordings");
    std::fs::create_dir_all(&rec_dir)
        .with_context(|| format!("cannot create {}; give a writable --out", rec_dir.display()))?;
    // Recordings a killed run left unfinished: rewrite them complete, up to their damage.
    let mut entries: Vec<PathBuf> =
        std::fs::read_dir(&rec_dir)?.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        if p.extension().and_then(|e| e.to_str()) == Some("recovering") {
            let _ = std::fs::remove_file(&p);
            continue;
        }
        if p.extension().and_then(|e| e.to_str()) != Some("mcap") {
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
            Err(e) => eprintln!("serve: cannot recover {}: {e}", p.display()),
        }
    }
    let (journal, done, todo) = Journal::open(&cfg.out)?;
    let max_id = done.keys().chain(todo.iter()).copied().max().unwrap_or(0);
    let mut states = HashMap::new();
    for (id, d) in &done {
        let st = if d.status == "done" {
            PairState::Done { recording: d.detail.clone(), points: 0, triangles: 0, seconds: 0.0 }
        } else {
            PairState::Failed { reason: d.detail.clone() }
        };
        states.insert(*id, st);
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
    let shared = Arc::new(Shared {
        metrics: Metrics::default(),
        journal,
        states: Mutex::new(states),
        queue: Mutex::new(VecDeque::new()),
        wake: Condvar::new(),
        depth: AtomicUsize::new(0),
        next_id: AtomicU64::new(max_id + 1),
        draining: AtomicBool::new(false),
        stop_accepting: AtomicBool::new(false),
        connections: AtomicUsize::new(0),
        recorder: Mutex::new(recorder),
        live,
        last_error: Mutex::new(None),
        done_times: Mutex::new(VecDeque::new()),
        started: Instant::now(),
        cfg,
    });
    shared.metrics.queue_capacity.store(shared.cfg.queue as u64, Ordering::Relaxed);
    // Pairs acknowledged before a crash: first in line (they may exceed the capacity).
    for id in &todo {
        shared.depth.fetch_add(1, Ordering::AcqRel);
        shared.push(Job { id: *id, pair: None, accepted: Instant::now() });
    }
    shared.metrics.recovered.store(todo.len() as u64, Ordering::Relaxed);
    if !todo.is_empty() {
        eprintln!("serve: {} acknowledged pairs from the journal are queued again", todo.len());
    }
    let stop = Arc::new(AtomicBool::new(false));
    signals(stop.clone())?;
    let mut workers = Vec::new();
    for w in 0..shared.cfg.workers.max(1) {
        let s = shared.clone();
        workers.push(
            std::thread::Builder::new()
                .name(format!("uw-serve-worker-{w}"))
                .spawn(move || worker(&s))?,
        );
    }
    let replay = shared.cfg.replay.clone().map(|(path, rate)| {
        let s = shared.clone();
        let stop = stop.clone();
        std::thread::Builder::new()
            .name("uw-serve-replay".into())
            .spawn(move || replay_loop(&s, &path, rate, &stop))
    });
    // The address line is what scripts wait for.
    println!(
        "{}",
        serde_json::json!({"listening": local.to_string(), "live": shared.live.as_ref().map(|l| l.addr().to_string()), "out": shared.cfg.out, "queued_from_journal": todo.len()})
    );
    std::io::stdout().flush().ok();
    accept_loop(&shared, &listener, &stop);
    // Drain: refuse new pairs, finish the queue, close the recording.
    eprintln!(
        "serve: shutting down; draining {} queued pairs",
        shared.depth.load(Ordering::Relaxed)
    );
    shared.draining.store(true, Ordering::Release);
    if let Some(Ok(h)) = replay {
        let _ = h.join();
    }
    loop {
        if shared.depth.load(Ordering::Acquire) == 0 {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    shared.stop_accepting.store(true, Ordering::Release);
    shared.wake.notify_all();
    for w in workers {
        let _ = w.join();
    }
    let closed = shared.recorder.lock().unwrap_or_else(|p| p.into_inner()).close();
    if let Err(e) = closed {
        eprintln!("serve: {e:#}");
    }
    // Let connection threads finish the answer they are writing.
    let t = Instant::now();
    while shared.connections.load(Ordering::Acquire) > 0 && t.elapsed() < Duration::from_secs(2) {
        std::thread::sleep(Duration::from_millis(10));
    }
    eprintln!(
        "serve: stopped; {} accepted, {} processed, {} failed",
        shared.metrics.accepted.load(Ordering::Relaxed),
        shared.metrics.processed.load(Ordering::Relaxed),
        shared.metrics.failed.load(Ordering::Relaxed)
    );
    Ok(())
}

/// SIGTERM and SIGINT set `stop` (a small tokio runtime on its own thread waits for them).
fn signals(stop: Arc<AtomicBool>) -> Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .build()
        .context("cannot start the signal handler")?;
    let (mut term, mut int) = rt.block_on(async {
        use tokio::signal::unix::{SignalKind, signal};
        Ok::<_, std::io::Error>((
            signal(SignalKind::terminate())?,
            signal(SignalKind::interrupt())?,
        ))
    })?;
    std::thread::Builder::new().name("uw-serve-signals".into()).spawn(move || {
        rt.block_on(async {
            tokio::select! {
                _ = term.recv() => {}
                _ = int.recv() => {}
            }
        });
        stop.store(true, Ordering::Release);
    })?;
    Ok(())
}

fn accept_loop(shared: &Arc<Shared>, listener: &TcpListener, stop: &AtomicBool) {
    while !stop.load(Ordering::Acquire) {
        match listener.accept() {
            Ok((stream, _)) => {
                let _ = stream.set_nonblocking(false);
                if shared.connections.load(Ordering::Acquire) >= shared.cfg.max_connections {
                    let mut s = stream;
                    let _ = s.set_write_timeout(Some(Duration::from_secs(1)));
                    shared.metrics.response(503);
                    let _ = write_response(
                        &mut s,
                        503,
                        "application/json",
                        &[("Retry-After", "1".into())],
                        br#"{"error":"too many open connections; retry"}"#,
                        false,
                    );
                    continue;
                }
                shared.connections.fetch_add(1, Ordering::AcqRel);
                let s = shared.clone();
                let spawned =
                    std::thread::Builder::new().name("uw-serve-conn".into()).spawn(move || {
                        connection(&s, stream);
                        s.connections.fetch_sub(1, Ordering::AcqRel);
                    });
                if spawned.is_err() {
                    shared.connections.fetch_sub(1, Ordering::AcqRel);
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(5))
            }
            Err(_) => std::thread::sleep(Duration::from_millis(20)),
        }
    }
}

/// A JSON error body.
fn err_body(msg: &str) -> Vec<u8> {
    serde_json::to_vec(&serde_json::json!({ "error": msg })).unwrap_or_default()
}

/// Constant-time comparison of the presented token.
fn token_ok(head: &Head, token: &Option<String>) -> bool {
    let Some(t) = token else { return true };
    let Some(given) = head.header("authorization").and_then(|v| v.strip_prefix("Bearer ")) else {
        return false;
    };
    let (a, b) = (given.as_bytes(), t.as_bytes());
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

fn connection(shared: &Arc<Shared>, stream: TcpStream) {
    let _ = stream.set_read_timeout(Some(shared.cfg.io_timeout));
    let _ = stream.set_write_timeout(Some(shared.cfg.io_timeout));
    let _ = stream.set_nodelay(true);
    let Ok(write_half) = stream.try_clone() else { return };
    let mut w = write_half;
    let mut r = BufReader::with_capacity(64 << 10, stream);
    for _ in 0..10_000 {
        let head = match read_head(&mut r, &shared.cfg.http) {
            Ok(h) => h,
            Err(HttpError::Closed) => return,
            Err(e) => {
                shared.metrics.bad_request(e.label());
                shared.metrics.response(e.status());
                let _ = write_response(
                    &mut w,
                    e.status(),
                    "application/json",
                    &[],
                    &err_body(&e.to_string()),
                    false,
                );
                return;
            }
        };
        let keep = head.keep_alive() && !shared.stop_accepting.load(Ordering::Acquire);
        let (status, ctype, extra, body) = route(shared, &head, &mut r, &mut w);
        shared.metrics.response(status);
        // A refused body that was not read cannot be skipped safely: close after answering, but
        // read (and drop) what the client is still sending first, so that the close does not
        // reset the connection before the client has read the answer.
        let body_unread = head.content_length > 0 && status >= 400;
        if write_response(&mut w, status, ctype, &extra, &body, keep && !body_unread).is_err()
            || !keep
            || body_unread
        {
            if body_unread {
                let _ = w.shutdown(std::net::Shutdown::Write);
                let _ = r.get_ref().set_read_timeout(Some(Duration::from_millis(500)));
                let _ = std::io::copy(
                    &mut std::io::Read::take(&mut r, head.content_length.min(256 << 20)),
                    &mut std::io::sink(),
                );
            }
            return;
        }
    }
}

type Answer = (u16, &'static str, Vec<(&'static str, String)>, Vec<u8>);

fn json_answer(status: u16, v: serde_json::Value) -> Answer {
    (status, "application/json", Vec::new(), serde_json::to_vec_pretty(&v).unwrap_or_default())
}

fn route(
    shared: &Arc<Shared>,
    head: &Head,
    r: &mut BufReader<TcpStream>,
    w: &mut TcpStream,
) -> Answer {
    if !token_ok(head, &shared.cfg.token) {
        shared.metrics.bad_request("unauthorized");
        return (
            401,
            "application/json",
            vec![("WWW-Authenticate", "Bearer".into())],
            err_body("missing or wrong token: send `Authorization: Bearer TOKEN`"),
        );
    }
    let path = head.path.as_str();
    match (head.method.as_str(), path) {
        ("GET", "/healthz") => (200, "text/plain", Vec::new(), b"ok\n".to_vec()),
        ("GET", "/metrics") => {
            (200, "text/plain; version=0.0.4", Vec::new(), shared.metrics.render().into_bytes())
        }
        ("GET", "/v1/status") => json_answer(200, status_json(shared)),
        ("POST", "/v1/pairs") => post_pair(shared, head, r, w),
        ("GET", p) if p.starts_with("/v1/pairs/") => {
            let Ok(id) = p["/v1/pairs/".len()..].parse::<u64>() else {
                shared.metrics.bad_request("bad_id");
                return json_answer(
                    400,
                    serde_json::json!({"error": "a pair id is a whole number: GET /v1/pairs/{id}"}),
                );
            };
            let st = shared.states.lock().unwrap_or_else(|p| p.into_inner()).get(&id).cloned();
            match st {
                None => json_answer(
                    404,
                    serde_json::json!({"id": id, "error": "no pair with this id was accepted"}),
                ),
                Some(PairState::Queued) => {
                    json_answer(200, serde_json::json!({"id": id, "status": "queued"}))
                }
                Some(PairState::Processing) => {
                    json_answer(200, serde_json::json!({"id": id, "status": "processing"}))
                }
                Some(PairState::Done { recording, points, triangles, seconds }) => json_answer(
                    200,
                    serde_json::json!({"id": id, "status": "done", "recording": recording, "points": points, "triangles": triangles, "seconds": seconds}),
                ),
                Some(PairState::Failed { reason }) => json_answer(
                    200,
                    serde_json::json!({"id": id, "status": "failed", "reason": reason}),
                ),
            }
        }
        (_, "/healthz" | "/metrics" | "/v1/status" | "/v1/pairs") => {
            shared.metrics.bad_request("method");
            (
                405,
                "application/json",
                Vec::new(),
                err_body(&format!("{} is not allowed on {path}", head.method)),
            )
        }
        _ => {
            shared.metrics.bad_request("not_found");
            json_answer(
                404,
                serde_json::json!({"error": format!("no such endpoint {path}; see /v1/status, /v1/pairs, /metrics, /healthz")}),
            )
        }
    }
}

fn status_json(shared: &Shared) -> serde_json::Value {
    let m = &shared.metrics;
    let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
    let last = shared.last_error.lock().unwrap_or_else(|p| p.into_inner()).clone();
    serde_json::json!({
        "queue_depth": shared.depth.load(Ordering::Relaxed),
        "queue_capacity": shared.cfg.queue,
        "accepted": g(&m.accepted),
        "processed": g(&m.processed),
        "failed": g(&m.failed),
        "rejected_queue_full": g(&m.rejected_full),
        "rejected_unavailable": g(&m.rejected_unavailable),
        "recovered_from_journal": g(&m.recovered),
        "replayed": g(&m.replayed),
        "pairs_per_second": shared.rate(),
        "recording": shared.recorder.lock().unwrap_or_else(|p| p.into_inner()).current_name(),
        "draining": shared.draining.load(Ordering::Relaxed),
        "uptime_s": shared.started.elapsed().as_secs_f64(),
        "last_error": last.map(|(t, e)| serde_json::json!({"seconds_ago": t.elapsed().as_secs_f64(), "error": e})),
        "matcher": shared.cfg.pipeline.estimator.name(),
    })
}

fn post_pair(
    shared: &Arc<Shared>,
    head: &Head,
    r: &mut BufReader<TcpStream>,
    w: &mut TcpStream,
) -> Answer {
    if shared.draining.load(Ordering::Acquire) {
        return (
            503,
            "application/json",
            vec![("Retry-After", "5".into())],
            err_body("the server is shutting down"),
        );
    }
    // Refuse before reading the body when the queue is full.
    if shared.depth.load(Ordering::Acquire) >= shared.cfg.queue {
        shared.metrics.rejected_full.fetch_add(1, Ordering::Relaxed);
        return (
            429,
            "application/json",
            vec![("Retry-After", shared.retry_after().to_string())],
            err_body(&format!("the queue is full ({} pairs); retry later", shared.cfg.queue)),
        );
    }
    if head.content_length == 0 {
        shared.metrics.bad_request("empty_body");
        return (
            411,
            "application/json",
            Vec::new(),
            err_body("POST /v1/pairs needs a multipart/form-data body with a Content-Length"),
        );
    }
    if head.expects_continue() && w.write_all(b"HTTP/1.1 100 Continue\r\n\r\n").is_err() {
        return (400, "application/json", Vec::new(), Vec::new());
    }
    let body = match read_body(r, head) {
        Ok(b) => b,
        Err(e) => {
            shared.metrics.bad_request(e.label());
            return (e.status(), "application/json", Vec::new(), err_body(&e.to_string()));
        }
    };
    let calib = shared.cfg.rig.calibrations.first();
    let rules = IngestRules {
        http: shared.cfg.http,
        tolerance_ns: shared.cfg.tolerance_ns,
        size: calib.map(|c| (c.left.width, c.left.height)),
        ..Default::default()
    };
    let pair = match parse_pair(head, &body, &rules) {
        Ok(p) => p,
        Err(e) => {
            shared.metrics.bad_request(e.label);
            return (e.status, "application/json", Vec::new(), err_body(&e.message));
        }
    };
    drop(body);
    match shared.admit(Arc::new(pair)) {
        Ok(id) => json_answer(
            202,
            serde_json::json!({"id": id, "status": "queued", "url": format!("/v1/pairs/{id}")}),
        ),
        Err((code, msg)) => (
            code,
            "application/json",
            vec![("Retry-After", shared.retry_after().to_string())],
            err_body(&msg),
        ),
    }
}

/// Takes jobs until the queue is empty and the server stops.
fn worker(shared: &Arc<Shared>) {
    loop {
        let job = {
            let mut q = shared.queue.lock().unwrap_or_else(|p| p.into_inner());
            loop {
                if let Some(j) = q.pop_front() {
                    break Some(j);
                }
                if shared.stop_accepting.load(Ordering::Acquire) {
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
        process_job(shared, job);
        shared.release();
    }
}

fn set_state(shared: &Shared, id: u64, st: PairState) {
    shared.states.lock().unwrap_or_else(|p| p.into_inner()).insert(id, st);
}

fn process_job(shared: &Arc<Shared>, job: Job) {
    set_state(shared, job.id, PairState::Processing);
    let pair = match job.pair.clone() {
        Some(p) => p,
        None => match shared.journal.read(job.id) {
            Ok(p) => Arc::new(p),
            Err(e) => {
                let reason = format!("{e:#}");
                let _ = shared.journal.finish(job.id, "failed", &reason);
                shared.metrics.failed.fetch_add(1, Ordering::Relaxed);
                set_state(shared, job.id, PairState::Failed { reason });
                return;
            }
        },
    };
    let input = StereoInput {
        left: pair.left.clone(),
        right: pair.right.clone(),
        left_mask: pair.left_mask.clone(),
        right_mask: pair.right_mask.clone(),
    };
    let t = Instant::now();
    let recon = match shared.cfg.pipeline.reconstruct(&shared.cfg.rig, &input, &mut |_, _| {}) {
        Ok(r) => r,
        Err(e) => {
            let reason = e.to_string();
            let _ = shared.journal.finish(job.id, "failed", &reason);
            shared.metrics.failed.fetch_add(1, Ordering::Relaxed);
            set_state(shared, job.id, PairState::Failed { reason });
            return;
        }
    };
    let rec =
        uw_capture::process::frame_record(job.id, pair.left_ns, pair.right_ns, &recon, None, &[]);
    let mut metrics = serde_json::to_value(&rec).unwrap_or_default();
    // Seconds from the 202 to the result being written (the load script's latency).
    metrics["latency_s"] = serde_json::json!(job.accepted.elapsed().as_secs_f64());
    let out = uw_capture::FrameOutput {
        index: job.id,
        stamp_ns: pair.left_ns,
        recon: &recon,
        metrics: &metrics,
    };
    // Write and fsync; on failure keep the pair in the journal and retry (the queue stays).
    let mut backoff = Duration::from_millis(200);
    let recording = loop {
        let res = shared.recorder.lock().unwrap_or_else(|p| p.into_inner()).write(&out);
        match res {
            Ok((name, bytes)) => {
                shared.metrics.recorded_bytes.store(bytes, Ordering::Relaxed);
                break Some(name);
            }
            Err(e) => {
                shared.metrics.record_errors.fetch_add(1, Ordering::Relaxed);
                shared.set_error(format!(
                    "recording pair {}: {e:#} (retrying; the pair stays in the journal)",
                    job.id
                ));
                if shared.stop_accepting.load(Ordering::Acquire)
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
    let Some(recording) = recording else {
        set_state(shared, job.id, PairState::Queued);
        return;
    };
    if let Err(e) = shared.journal.finish(job.id, "done", &recording) {
        // The result is in the recording; the journal entry will be processed again next start.
        shared.set_error(format!("{e:#}"));
    }
    if let Some(l) = &shared.live {
        l.publish(&out);
    }
    shared.metrics.processed.fetch_add(1, Ordering::Relaxed);
    shared.metrics.latency(job.accepted.elapsed().as_secs_f64());
    {
        let mut t = shared.done_times.lock().unwrap_or_else(|p| p.into_inner());
        t.push_back(Instant::now());
        if t.len() > 32 {
            t.pop_front();
        }
    }
    set_state(
        shared,
        job.id,
        PairState::Done {
            recording,
            points: rec.points,
            triangles: rec.triangles,
            seconds: t.elapsed().as_secs_f64(),
        },
    );
}

/// `--replay`: pairs of a recording submitted as if live, paced by their stamps / `rate`
/// (`rate` 0: as fast as the queue takes them); waits while the queue is full.
fn replay_loop(shared: &Arc<Shared>, path: &std::path::Path, rate: f64, stop: &AtomicBool) {
    use uw_capture::process::{PairJob, decode_job};
    let opts =
        uw_capture::ProcessOptions { rig: Some(shared.cfg.rig.clone()), ..Default::default() };
    let src = match uw_capture::McapSource::open(path, Default::default()) {
        Ok(s) => s,
        Err(e) => {
            shared.set_error(format!("--replay: {e}"));
            return;
        }
    };
    let (tx, rx) = std::sync::mpsc::sync_channel::<PairJob>(2);
    let pairing = opts.pairing;
    let t0 = Instant::now();
    let mut first: Option<u64> = None;
    std::thread::scope(|scope| {
        // The replay reads through the offline processor's assembler, without scoring or writing.
        scope.spawn(move || {
            let mut pairer = uw_capture::Pairer::new(pairing);
            let mut masks: HashMap<(u8, u64), uw_capture::Frame> = HashMap::new();
            let mut pending: VecDeque<uw_capture::pairing::Paired<uw_capture::Frame>> =
                VecDeque::new();
            let send = |p: uw_capture::pairing::Paired<uw_capture::Frame>,
                        masks: &mut HashMap<(u8, u64), uw_capture::Frame>| {
                let job = PairJob {
                    index: p.index,
                    left_ns: p.left_ns,
                    right_ns: p.right_ns,
                    left_mask: masks.remove(&(0, p.left_ns)),
                    right_mask: masks.remove(&(1, p.right_ns)),
                    left: p.left,
                    right: p.right,
                    truth_disparity: None,
                    truth_mesh: None,
                    rig: None,
                };
                tx.send(job).is_ok()
            };
            for e in src {
                let stamp = match &e {
                    uw_capture::SourceEvent::Frame(f) | uw_capture::SourceEvent::Mask(f) => {
                        f.stamp_ns
                    }
                    _ => continue,
                };
                match e {
                    uw_capture::SourceEvent::Frame(f) => {
                        pending.extend(pairer.push(f.side, f.stamp_ns, f))
                    }
                    uw_capture::SourceEvent::Mask(f) => {
                        masks.insert(
                            (
                                if f.side == uw_core::rectify::Side::Left { 0 } else { 1 },
                                f.stamp_ns,
                            ),
                            f,
                        );
                        if masks.len() > 256 {
                            let k = *masks.keys().min_by_key(|k| k.1).expect("non-empty");
                            masks.remove(&k);
                        }
                    }
                    _ => {}
                }
                while pending
                    .front()
                    .is_some_and(|p| p.left_ns.max(p.right_ns) + 10_000_000 < stamp)
                {
                    if !send(pending.pop_front().expect("front"), &mut masks) {
                        return;
                    }
                }
            }
            let (rest, _) = pairer.finish();
            for p in pending.into_iter().chain(rest) {
                if !send(p, &mut masks) {
                    return;
                }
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
