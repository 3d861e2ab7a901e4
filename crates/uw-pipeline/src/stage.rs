//! Stage timing and progress.
//!
//! Every stage of the pipeline reports `(stage, 0.0)` to the caller's progress callback when it
//! starts and `(stage, 1.0)` when it ends, and its wall time goes into the reconstruction's
//! [`crate::Reconstruction::timings`]. Callers that add their own stages around the pipeline
//! (loading files, writing outputs) time them with the same [`StageTimer`], so a report lists
//! every stage in one place.

use std::time::Instant;

/// The stages in the order they run (those that run: `segment`, `erase`, `refine`, `outliers`,
/// `mesh`, `poisson` and `texture` depend on the options and the configured stages; `load` and
/// `write` are timed by callers that read files or write outputs).
pub const STAGES: [&str; 13] = [
    "load",
    "rectify",
    "segment",
    "erase",
    "match",
    "refine",
    "triangulate",
    "outliers",
    "normals",
    "mesh",
    "poisson",
    "texture",
    "write",
];

/// A progress callback: `(stage, fraction)` with fraction `0.0` at the start and `1.0` at the end
/// of a stage.
pub type Progress<'a> = dyn FnMut(&str, f64) + 'a;

/// Times stages one after another and reports them to a progress callback.
pub struct StageTimer<'a> {
    progress: &'a mut Progress<'a>,
    timings: Vec<(String, f64)>,
    current: Option<(&'static str, Instant)>,
}

impl std::fmt::Debug for StageTimer<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StageTimer")
            .field("timings", &self.timings)
            .field("current", &self.current.map(|c| c.0))
            .finish()
    }
}

impl<'a> StageTimer<'a> {
    /// A timer reporting to `progress`.
    pub fn new(progress: &'a mut Progress<'a>) -> Self {
        StageTimer { progress, timings: Vec::new(), current: None }
    }

    /// Ends the running stage (if any) and starts `name`.
    pub fn begin(&mut self, name: &'static str) {
        self.end();
        (self.progress)(name, 0.0);
        self.current = Some((name, Instant::now()));
    }

    /// Ends the running stage, recording its time.
    pub fn end(&mut self) {
        if let Some((name, t)) = self.current.take() {
            self.timings.push((name.to_string(), t.elapsed().as_secs_f64()));
            (self.progress)(name, 1.0);
        }
    }

    /// Ends the running stage and returns `(stage, seconds)` of every stage, in order.
    pub fn finish(mut self) -> Vec<(String, f64)> {
        self.end();
        std::mem::take(&mut self.timings)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each stage is reported started then ended, in order, and timed once.
    #[test]
    fn stages_are_reported_in_order_and_timed_once() {
        let mut seen = Vec::new();
        let mut cb = |s: &str, f: f64| seen.push((s.to_string(), f));
        let mut t = StageTimer::new(&mut cb);
        t.begin("load");
        t.begin("rectify");
        t.end();
        t.end();
        let timings = t.finish();
        assert_eq!(
            timings.iter().map(|(s, _)| s.as_str()).collect::<Vec<_>>(),
            ["load", "rectify"]
        );
        assert!(timings.iter().all(|(_, s)| *s >= 0.0));
        let expect: Vec<(String, f64)> =
            [("load", 0.0), ("load", 1.0), ("rectify", 0.0), ("rectify", 1.0)]
                .iter()
                .map(|(s, f)| (s.to_string(), *f))
                .collect();
        assert_eq!(seen, expect);
    }
}
