//! The state every thread of the server shares: the queue and its admission rule, what became
//! of each pair (in memory for the queued and the recently finished, on disk for the rest),
//! the recording, the figures.

use super::Config;
use super::journal::{Finished, Journal};
use super::live::Live;
use super::metrics::Metrics;
use super::recorder::Recorder;
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Instant;
use uw_capture::ingest::PushedPair;

/// Finished pairs whose state stays in memory; older ones are looked up in the journal.
pub const FINISHED_IN_MEMORY: usize = 4096;

/// The state of an accepted pair.
#[derive(Debug, Clone, PartialEq)]
pub enum PairState {
    /// Waiting for a worker.
    Queued,
    /// Being reconstructed.
    Processing,
    /// Done or failed.
    Finished(Finished),
}

impl PairState {
    /// The answer to `GET /v1/pairs/{id}`.
    pub fn to_json(&self, id: u64) -> serde_json::Value {
        match self {
            PairState::Queued => serde_json::json!({"id": id, "status": "queued"}),
            PairState::Processing => serde_json::json!({"id": id, "status": "processing"}),
            PairState::Finished(Finished::Done { recording, points, triangles, seconds }) => {
                serde_json::json!({"id": id, "status": "done", "recording": recording, "points": points, "triangles": triangles, "seconds": seconds})
            }
            PairState::Finished(Finished::Failed { reason }) => {
                serde_json::json!({"id": id, "status": "failed", "reason": reason})
            }
        }
    }
}

/// A map that keeps its `cap` most recently used entries.
#[derive(Debug)]
pub struct Lru<V> {
    map: HashMap<u64, (V, u64)>,
    order: BTreeMap<u64, u64>,
    tick: u64,
    cap: usize,
}

impl<V: Clone> Lru<V> {
    /// An empty map of at most `cap` entries.
    pub fn new(cap: usize) -> Self {
        Lru { map: HashMap::new(), order: BTreeMap::new(), tick: 0, cap: cap.max(1) }
    }

    /// Entries held.
    fn len(&self) -> usize {
        self.map.len()
    }

    /// The value of `k`, now the most recently used.
    pub fn get(&mut self, k: u64) -> Option<V> {
        self.tick += 1;
        let tick = self.tick;
        let (v, t) = self.map.get_mut(&k)?;
        self.order.remove(t);
        *t = tick;
        self.order.insert(tick, k);
        Some(v.clone())
    }

    /// Inserts or replaces `k`; the least recently used entry goes when full.
    pub fn insert(&mut self, k: u64, v: V) {
        self.tick += 1;
        if let Some((_, t)) = self.map.remove(&k) {
            self.order.remove(&t);
        }
        if self.map.len() >= self.cap
            && let Some((_, old)) = self.order.pop_first()
        {
            self.map.remove(&old);
        }
        self.map.insert(k, (v, self.tick));
        self.order.insert(self.tick, k);
    }
}

/// Pairs not finished (bounded by the queue) and the recently finished ones.
#[derive(Debug)]
pub struct PairStates {
    live: HashMap<u64, PairState>,
    finished: Lru<Finished>,
}

impl Default for PairStates {
    fn default() -> Self {
        PairStates { live: HashMap::new(), finished: Lru::new(FINISHED_IN_MEMORY) }
    }
}

impl PairStates {
    /// Sets a pair queued or processing.
    pub fn set(&mut self, id: u64, st: PairState) {
        match st {
            PairState::Finished(f) => self.finish(id, f),
            s => {
                self.live.insert(id, s);
            }
        }
    }

    /// A pair finished: it leaves the live map for the recent ones.
    pub fn finish(&mut self, id: u64, f: Finished) {
        self.live.remove(&id);
        self.finished.insert(id, f);
    }

    /// What is known in memory about `id`.
    pub fn get(&mut self, id: u64) -> Option<PairState> {
        self.live.get(&id).cloned().or_else(|| self.finished.get(id).map(PairState::Finished))
    }

    /// `(live, finished)` entries held.
    pub fn sizes(&self) -> (usize, usize) {
        (self.live.len(), self.finished.len())
    }
}

/// A pair waiting for a worker (`pair` `None`: read it back from the journal).
#[derive(Debug)]
pub struct Job {
    /// Its id.
    pub id: u64,
    /// The decoded pair, if still in memory.
    pub pair: Option<Arc<PushedPair>>,
    /// When it was acknowledged.
    pub accepted: Instant,
}

/// State shared by every thread.
#[derive(Debug)]
pub struct Shared {
    /// The configuration.
    pub cfg: Config,
    /// What the rig's central approximation check tells the user (`warning: ...` / `note:
    /// ...`, [`uw_pipeline::ApproximationNotice::message`]), printed at start and in
    /// `/v1/status` (`approximation_message`).
    pub approximation: Option<String>,
    /// Counters.
    pub metrics: Metrics,
    /// The journal.
    pub journal: Journal,
    /// Pair states in memory.
    pub states: Mutex<PairStates>,
    /// Pairs waiting for a worker.
    pub queue: Mutex<VecDeque<Job>>,
    /// Wakes a worker.
    pub wake: Condvar,
    /// Pairs waiting or being processed.
    pub depth: AtomicUsize,
    /// The next id.
    pub next_id: AtomicU64,
    /// SIGTERM came: refuse new pairs, finish the queue.
    pub draining: AtomicBool,
    /// The queue is empty after a drain: workers stop.
    pub stop_workers: AtomicBool,
    /// Open connections.
    pub connections: AtomicUsize,
    /// `POST /v1/pairs` requests being read, decoded or journaled.
    pub posts_in_flight: AtomicUsize,
    /// The recording.
    pub recorder: Mutex<Recorder>,
    /// The live view.
    pub live: Option<Live>,
    /// The last error, for `/v1/status`.
    pub last_error: Mutex<Option<(Instant, String)>>,
    /// Recent completion times, for the processing rate (`Retry-After`).
    pub done_times: Mutex<VecDeque<Instant>>,
    /// When the server started.
    pub started: Instant,
    /// Memory for decoding images, KiB: a request takes what its headers say before it decodes.
    pub decode_budget: tokio::sync::Semaphore,
}

impl Shared {
    /// Logs an error and keeps it for `/v1/status`.
    pub fn set_error(&self, e: String) {
        eprintln!("serve: {e}");
        *self.last_error.lock().unwrap_or_else(|p| p.into_inner()) = Some((Instant::now(), e));
    }

    /// Pairs per second over the last completions (0 when unknown).
    pub fn rate(&self) -> f64 {
        let t = self.done_times.lock().unwrap_or_else(|p| p.into_inner());
        if t.len() < 2 {
            return 0.0;
        }
        let span = t.back().expect("len").duration_since(*t.front().expect("len")).as_secs_f64();
        if span > 0.0 { (t.len() - 1) as f64 / span } else { 0.0 }
    }

    /// Seconds a refused client should wait: the queue's drain time at the recent rate.
    pub fn retry_after(&self) -> u64 {
        let r = self.rate();
        let depth = self.depth.load(Ordering::Relaxed) as f64;
        if r > 0.0 { ((depth / r).ceil() as u64).clamp(1, 60) } else { 2 }
    }

    /// Whether the queue is full.
    pub fn queue_full(&self) -> bool {
        self.depth.load(Ordering::Acquire) >= self.cfg.queue
    }

    fn reserve(&self) -> bool {
        let cap = self.cfg.queue;
        self.depth
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |d| (d < cap).then_some(d + 1))
            .is_ok()
    }

    /// A queue slot is free again.
    pub fn release(&self) {
        self.depth.fetch_sub(1, Ordering::AcqRel);
        self.metrics
            .queue_depth
            .store(self.depth.load(Ordering::Relaxed) as u64, Ordering::Relaxed);
    }

    /// Queues a job whose slot is reserved.
    pub fn push(&self, job: Job) {
        self.states.lock().unwrap_or_else(|p| p.into_inner()).set(job.id, PairState::Queued);
        self.queue.lock().unwrap_or_else(|p| p.into_inner()).push_back(job);
        self.metrics
            .queue_depth
            .store(self.depth.load(Ordering::Relaxed) as u64, Ordering::Relaxed);
        self.wake.notify_one();
    }

    /// Journals and enqueues a checked pair (blocking: it fsyncs): `Ok(id)`, or the status and
    /// message to answer.
    pub fn admit(&self, pair: Arc<PushedPair>) -> std::result::Result<u64, (u16, String)> {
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

    /// What became of `id`: memory first, then the journal (blocking: it may read the disk).
    pub fn pair_state(&self, id: u64) -> anyhow::Result<Option<PairState>> {
        if let Some(s) = self.states.lock().unwrap_or_else(|p| p.into_inner()).get(id) {
            return Ok(Some(s));
        }
        if id >= self.next_id.load(Ordering::Acquire) {
            return Ok(None);
        }
        let found = self.journal.lookup(id)?;
        if let Some(f) = &found {
            self.states.lock().unwrap_or_else(|p| p.into_inner()).finish(id, f.clone());
        }
        Ok(found.map(PairState::Finished))
    }

    /// Counts a completion (for the rate).
    pub fn completed(&self) {
        let mut t = self.done_times.lock().unwrap_or_else(|p| p.into_inner());
        t.push_back(Instant::now());
        if t.len() > 32 {
            t.pop_front();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The map keeps the most recently used entries: a read refreshes an entry, and the least
    /// recently used one goes when a new one comes; its size never exceeds the capacity.
    #[test]
    fn lru_keeps_the_most_recently_used() {
        let mut l = Lru::new(3);
        for k in 1..=3 {
            l.insert(k, k * 10);
        }
        assert_eq!(l.get(1), Some(10));
        l.insert(4, 40); // 2 is the least recently used
        assert_eq!((l.get(2), l.get(1), l.get(3), l.get(4)), (None, Some(10), Some(30), Some(40)));
        for k in 5..1000 {
            l.insert(k, k);
            assert!(l.len() <= 3);
        }
        assert_eq!(l.order.len(), l.map.len());
        let mut s = PairStates::default();
        s.set(9, PairState::Queued);
        s.finish(9, Finished::Failed { reason: "x".into() });
        assert_eq!(s.sizes(), (0, 1));
    }
}
