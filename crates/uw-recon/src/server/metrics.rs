//! Counters and gauges of the server, as Prometheus text (`GET /metrics`).
//!
//! Counters are named `uw_<thing>_total`; labelled ones (`uw_bad_requests_total{reason=...}`,
//! `uw_http_responses_total{code=...}`) keep one value per label. Processing time is a summary
//! of the last 1024 pairs (p50, p99, sum, count).

use std::collections::BTreeMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

/// The server's figures.
#[derive(Debug, Default)]
pub struct Metrics {
    /// Pairs acknowledged with 202.
    pub accepted: AtomicU64,
    /// Pairs refused because the queue was full (429).
    pub rejected_full: AtomicU64,
    /// Pairs refused because they could not be journaled (503).
    pub rejected_unavailable: AtomicU64,
    /// Pairs reconstructed and recorded.
    pub processed: AtomicU64,
    /// Pairs whose reconstruction failed (recorded as failed in the journal).
    pub failed: AtomicU64,
    /// Pairs taken back from the journal at start.
    pub recovered: AtomicU64,
    /// Failed attempts to write the recording (retried).
    pub record_errors: AtomicU64,
    /// Pairs submitted by `--replay`.
    pub replayed: AtomicU64,
    /// Pairs waiting or being processed.
    pub queue_depth: AtomicU64,
    /// Capacity of the queue.
    pub queue_capacity: AtomicU64,
    /// Bytes of recordings written by this run.
    pub recorded_bytes: AtomicU64,
    /// Connections refused because too many were open.
    pub connections_refused: AtomicU64,
    /// Uploads refused at once because too many were in flight, or the decode budget stayed
    /// full.
    pub overloaded: AtomicU64,
    labelled: Mutex<Labelled>,
}

#[derive(Debug, Default)]
struct Labelled {
    bad: BTreeMap<String, u64>,
    codes: BTreeMap<u16, u64>,
    seconds: std::collections::VecDeque<f64>,
    seconds_sum: f64,
    seconds_count: u64,
}

impl Metrics {
    /// Counts a bad request by reason.
    pub fn bad_request(&self, reason: &str) {
        let mut l = self.labelled.lock().unwrap_or_else(|e| e.into_inner());
        *l.bad.entry(reason.to_string()).or_default() += 1;
    }

    /// Counts a response by status code.
    pub fn response(&self, code: u16) {
        let mut l = self.labelled.lock().unwrap_or_else(|e| e.into_inner());
        *l.codes.entry(code).or_default() += 1;
    }

    /// Records the seconds from acceptance to recorded result of one pair.
    pub fn latency(&self, s: f64) {
        let mut l = self.labelled.lock().unwrap_or_else(|e| e.into_inner());
        l.seconds.push_back(s);
        if l.seconds.len() > 1024 {
            l.seconds.pop_front();
        }
        l.seconds_sum += s;
        l.seconds_count += 1;
    }

    /// Count of bad requests with `reason` (the tests read it; the server renders them all).
    #[cfg(test)]
    pub fn bad_count(&self, reason: &str) -> u64 {
        self.labelled
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .bad
            .get(reason)
            .copied()
            .unwrap_or(0)
    }

    /// The Prometheus text exposition, with `gauges` (name, help, value) of the caller.
    pub fn render(&self, gauges: &[(&str, &str, f64)]) -> String {
        let mut s = String::new();
        let mut counter = |name: &str, help: &str, v: u64| {
            s.push_str(&format!("# HELP {name} {help}\n# TYPE {name} counter\n{name} {v}\n"));
        };
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        counter(
            "uw_pairs_accepted_total",
            "Pairs acknowledged (202) after being journaled.",
            g(&self.accepted),
        );
        counter(
            "uw_pairs_rejected_total",
            "Pairs refused because the queue was full (429).",
            g(&self.rejected_full),
        );
        counter(
            "uw_pairs_unavailable_total",
            "Pairs refused because they could not be journaled (503).",
            g(&self.rejected_unavailable),
        );
        counter(
            "uw_pairs_processed_total",
            "Pairs reconstructed and recorded.",
            g(&self.processed),
        );
        counter("uw_pairs_failed_total", "Pairs whose reconstruction failed.", g(&self.failed));
        counter(
            "uw_pairs_recovered_total",
            "Pairs taken back from the journal at start.",
            g(&self.recovered),
        );
        counter("uw_pairs_replayed_total", "Pairs submitted by --replay.", g(&self.replayed));
        counter(
            "uw_record_errors_total",
            "Failed attempts to write the recording (retried).",
            g(&self.record_errors),
        );
        counter(
            "uw_recorded_bytes_total",
            "Bytes of MCAP recordings written by this run.",
            g(&self.recorded_bytes),
        );
        counter(
            "uw_connections_refused_total",
            "Connections answered 503 because --max-connections were open.",
            g(&self.connections_refused),
        );
        counter(
            "uw_overloaded_total",
            "Uploads answered 503 at once: --max-inflight-posts in flight, or the decode budget full.",
            g(&self.overloaded),
        );
        let l = self.labelled.lock().unwrap_or_else(|e| e.into_inner());
        s.push_str("# HELP uw_bad_requests_total Requests refused with a 4xx, by reason.\n# TYPE uw_bad_requests_total counter\n");
        for (k, v) in &l.bad {
            s.push_str(&format!("uw_bad_requests_total{{reason=\"{k}\"}} {v}\n"));
        }
        s.push_str("# HELP uw_http_responses_total Responses by status code.\n# TYPE uw_http_responses_total counter\n");
        for (k, v) in &l.codes {
            s.push_str(&format!("uw_http_responses_total{{code=\"{k}\"}} {v}\n"));
        }
        s.push_str(&format!(
            "# HELP uw_queue_depth Pairs waiting or being processed.\n# TYPE uw_queue_depth gauge\nuw_queue_depth {}\n# HELP uw_queue_capacity Capacity of the queue.\n# TYPE uw_queue_capacity gauge\nuw_queue_capacity {}\n",
            g(&self.queue_depth),
            g(&self.queue_capacity)
        ));
        for (name, help, v) in gauges {
            s.push_str(&format!("# HELP {name} {help}\n# TYPE {name} gauge\n{name} {v}\n"));
        }
        let mut v: Vec<f64> = l.seconds.iter().copied().collect();
        v.sort_by(f64::total_cmp);
        let q = |p: f64| {
            if v.is_empty() { f64::NAN } else { v[((v.len() - 1) as f64 * p).round() as usize] }
        };
        s.push_str("# HELP uw_pair_seconds Seconds from acceptance to recorded result (last 1024 pairs).\n# TYPE uw_pair_seconds summary\n");
        s.push_str(&format!(
            "uw_pair_seconds{{quantile=\"0.5\"}} {}\nuw_pair_seconds{{quantile=\"0.99\"}} {}\n",
            q(0.5),
            q(0.99)
        ));
        s.push_str(&format!(
            "uw_pair_seconds_sum {}\nuw_pair_seconds_count {}\n",
            l.seconds_sum, l.seconds_count
        ));
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Counters, labels and quantiles appear in the text format with their values.
    #[test]
    fn renders_prometheus_text() {
        let m = Metrics::default();
        m.accepted.fetch_add(3, Ordering::Relaxed);
        m.bad_request("not_png");
        m.bad_request("not_png");
        m.response(202);
        for i in 1..=100 {
            m.latency(i as f64 / 100.0);
        }
        let t = m.render(&[("uw_connections_open", "Open connections.", 2.0)]);
        assert!(t.contains("uw_pairs_accepted_total 3\n"), "{t}");
        assert!(t.contains("uw_bad_requests_total{reason=\"not_png\"} 2\n"));
        assert!(t.contains("uw_http_responses_total{code=\"202\"} 1\n"));
        assert!(
            t.contains("uw_pair_seconds{quantile=\"0.5\"} 0.5")
                || t.contains("uw_pair_seconds{quantile=\"0.5\"} 0.51"),
            "{t}"
        );
        assert!(t.contains("uw_pair_seconds_count 100\n"));
        assert!(t.contains("# TYPE uw_connections_open gauge\nuw_connections_open 2\n"), "{t}");
        assert_eq!(m.bad_count("not_png"), 2);
    }
}
