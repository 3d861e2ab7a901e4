//! Pairing left and right frames by timestamp.
//!
//! Two free-running (or loosely triggered) cameras stamp their frames with their own clocks.
//! [`Pairer`] takes each camera's frames in arrival order and pairs a left and a right frame
//! whose stamps differ by at most [`PairingOptions::tolerance_ns`], choosing for each frame the
//! nearest partner. Nothing is dropped silently: a frame that gets no partner is counted with a
//! reason ([`Unpaired`]):
//!
//! - `no-partner`: no frame of the other camera within the tolerance (the other camera dropped
//!   it, or the clocks drifted apart);
//! - `duplicate`: the same stamp as the previous frame of the same camera (a repeated frame);
//! - `out-of-order`: an earlier stamp than the previous frame of the same camera;
//! - `overflow`: the other camera sent nothing for [`PairingOptions::max_pending`] frames, so
//!   the oldest waiting frame was given up (memory stays bounded).
//!
//! A pair's stamp is the left frame's.

use std::collections::{BTreeMap, VecDeque};
use uw_core::rectify::Side;

/// Options of [`Pairer`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PairingOptions {
    /// Largest difference between the stamps of a left and a right frame that are paired, ns.
    /// Keep it below half the frame period.
    pub tolerance_ns: u64,
    /// Frames one camera may have waiting for the other before the oldest is given up.
    pub max_pending: usize,
}

impl Default for PairingOptions {
    /// 10 ms (a third of a frame at 30 fps), 64 frames.
    fn default() -> Self {
        PairingOptions { tolerance_ns: 10_000_000, max_pending: 64 }
    }
}

/// Why a frame was not paired.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Unpaired {
    /// No frame of the other camera within the tolerance.
    NoPartner,
    /// The same stamp as the previous frame of this camera.
    Duplicate,
    /// An earlier stamp than the previous frame of this camera.
    OutOfOrder,
    /// Given up after the other camera sent nothing for `max_pending` frames.
    Overflow,
}

impl Unpaired {
    /// The reason's name in summaries and metrics.
    pub fn name(self) -> &'static str {
        match self {
            Unpaired::NoPartner => "no-partner",
            Unpaired::Duplicate => "duplicate",
            Unpaired::OutOfOrder => "out-of-order",
            Unpaired::Overflow => "overflow",
        }
    }
}

/// A frame that was not paired.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnpairedFrame {
    /// Its camera.
    pub side: Side,
    /// Its stamp, ns.
    pub stamp_ns: u64,
    /// Why.
    pub reason: Unpaired,
}

/// Counts of a pairing run.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PairingStats {
    /// Left frames seen.
    pub left_frames: u64,
    /// Right frames seen.
    pub right_frames: u64,
    /// Pairs made.
    pub pairs: u64,
    /// Unpaired frames by camera and reason.
    pub unpaired: BTreeMap<(&'static str, &'static str), u64>,
    /// The first unpaired frames (at most [`PairingStats::EXAMPLES`]), for reports.
    pub examples: Vec<UnpairedFrame>,
}

impl PairingStats {
    /// How many unpaired frames [`Self::examples`] keeps.
    pub const EXAMPLES: usize = 100;

    /// All unpaired frames.
    pub fn unpaired_total(&self) -> u64 {
        self.unpaired.values().sum()
    }

    fn count(&mut self, f: UnpairedFrame) {
        *self.unpaired.entry((f.side.name(), f.reason.name())).or_default() += 1;
        if self.examples.len() < Self::EXAMPLES {
            self.examples.push(f);
        }
    }

    /// As JSON: `{"left_frames", "right_frames", "pairs", "unpaired", "unpaired_by_reason":
    /// {"left/no-partner": n, ...}, "unpaired_examples": [...]}`.
    pub fn to_json(&self) -> serde_json::Value {
        let by: serde_json::Map<String, serde_json::Value> = self
            .unpaired
            .iter()
            .map(|((s, r), n)| (format!("{s}/{r}"), serde_json::json!(n)))
            .collect();
        let ex: Vec<_> = self.examples.iter().map(|f| serde_json::json!({"camera": f.side.name(), "stamp_ns": f.stamp_ns, "reason": f.reason.name()})).collect();
        serde_json::json!({
            "left_frames": self.left_frames,
            "right_frames": self.right_frames,
            "pairs": self.pairs,
            "unpaired": self.unpaired_total(),
            "unpaired_by_reason": by,
            "unpaired_examples": ex,
        })
    }
}

/// A left and a right frame paired by time.
#[derive(Debug, Clone, PartialEq)]
pub struct Paired<T> {
    /// Index of the pair in pairing order (0, 1, ...).
    pub index: u64,
    /// Left stamp, ns.
    pub left_ns: u64,
    /// Right stamp, ns.
    pub right_ns: u64,
    /// The left frame.
    pub left: T,
    /// The right frame.
    pub right: T,
}

/// Pairs two cameras' frames by timestamp (see the module documentation).
#[derive(Debug)]
pub struct Pairer<T> {
    options: PairingOptions,
    left: VecDeque<(u64, T)>,
    right: VecDeque<(u64, T)>,
    last: [Option<u64>; 2],
    stats: PairingStats,
}

impl<T> Pairer<T> {
    /// An empty pairer.
    pub fn new(options: PairingOptions) -> Self {
        Pairer {
            options,
            left: VecDeque::new(),
            right: VecDeque::new(),
            last: [None, None],
            stats: PairingStats::default(),
        }
    }

    /// The counts so far.
    pub fn stats(&self) -> &PairingStats {
        &self.stats
    }

    /// Adds a frame of camera `side` stamped `stamp_ns`; returns the pairs (and, through
    /// [`Self::stats`], the unpaired frames) that this settles.
    pub fn push(&mut self, side: Side, stamp_ns: u64, frame: T) -> Vec<Paired<T>> {
        let k = if side == Side::Left { 0 } else { 1 };
        match side {
            Side::Left => self.stats.left_frames += 1,
            Side::Right => self.stats.right_frames += 1,
        }
        if let Some(last) = self.last[k] {
            let reason = if stamp_ns == last {
                Some(Unpaired::Duplicate)
            } else if stamp_ns < last {
                Some(Unpaired::OutOfOrder)
            } else {
                None
            };
            if let Some(reason) = reason {
                self.stats.count(UnpairedFrame { side, stamp_ns, reason });
                return Vec::new();
            }
        }
        self.last[k] = Some(stamp_ns);
        let q = if side == Side::Left { &mut self.left } else { &mut self.right };
        q.push_back((stamp_ns, frame));
        if q.len() > self.options.max_pending {
            let (s, _) = q.pop_front().expect("non-empty");
            self.stats.count(UnpairedFrame { side, stamp_ns: s, reason: Unpaired::Overflow });
        }
        self.settle(false)
    }

    /// No more frames: pairs what can still be paired and counts the rest as unpaired.
    pub fn finish(mut self) -> (Vec<Paired<T>>, PairingStats) {
        let pairs = self.settle(true);
        for (side, q) in [
            (Side::Left, std::mem::take(&mut self.left)),
            (Side::Right, std::mem::take(&mut self.right)),
        ] {
            for (s, _) in q {
                self.stats.count(UnpairedFrame { side, stamp_ns: s, reason: Unpaired::NoPartner });
            }
        }
        (pairs, self.stats)
    }

    fn settle(&mut self, at_end: bool) -> Vec<Paired<T>> {
        let tol = self.options.tolerance_ns;
        let mut out = Vec::new();
        while let (Some(&(l, _)), Some(&(r, _))) = (self.left.front(), self.right.front()) {
            if l.saturating_add(tol) < r {
                self.drop_front(Side::Left);
                continue;
            }
            if r.saturating_add(tol) < l {
                self.drop_front(Side::Right);
                continue;
            }
            // Within the tolerance. The next frame of either camera could be nearer; wait for it
            // unless the next one (if any) is already farther.
            let d = l.abs_diff(r);
            let next_l = self.left.get(1).map(|f| f.0);
            let next_r = self.right.get(1).map(|f| f.0);
            if next_l.is_some_and(|n| n.abs_diff(r) < d) {
                self.drop_front(Side::Left);
                continue;
            }
            if next_r.is_some_and(|n| n.abs_diff(l) < d) {
                self.drop_front(Side::Right);
                continue;
            }
            // A later frame can only be nearer if it is stamped before `partner + d`; the next
            // frame of a camera comes after its current last stamp.
            let may_improve = |last: Option<u64>, next: Option<u64>, partner: u64| {
                next.is_none() && !at_end && last.is_none_or(|x| x < partner + d)
            };
            if may_improve(self.last[0], next_l, r) || may_improve(self.last[1], next_r, l) {
                break;
            }
            let (l, lf) = self.left.pop_front().expect("front");
            let (r, rf) = self.right.pop_front().expect("front");
            out.push(Paired {
                index: self.stats.pairs,
                left_ns: l,
                right_ns: r,
                left: lf,
                right: rf,
            });
            self.stats.pairs += 1;
        }
        out
    }

    fn drop_front(&mut self, side: Side) {
        let q = if side == Side::Left { &mut self.left } else { &mut self.right };
        if let Some((s, _)) = q.pop_front() {
            self.stats.count(UnpairedFrame { side, stamp_ns: s, reason: Unpaired::NoPartner });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn run(frames: &[(Side, u64)], tol: u64) -> (Vec<(u64, u64)>, PairingStats) {
        let mut p = Pairer::new(PairingOptions { tolerance_ns: tol, max_pending: 64 });
        let mut pairs = Vec::new();
        for &(s, t) in frames {
            pairs.extend(p.push(s, t, t).into_iter().map(|q| (q.left_ns, q.right_ns)));
        }
        let (rest, stats) = p.finish();
        pairs.extend(rest.into_iter().map(|q| (q.left_ns, q.right_ns)));
        (pairs, stats)
    }

    /// Jittered 30 fps streams with drops on either side: every frame is either paired with the
    /// partner of its own frame period or counted unpaired as `no-partner`; duplicates and
    /// out-of-order frames are counted as such; counts add up.
    #[test]
    fn pairs_jittered_streams_and_counts_the_rest() {
        use Side::{Left as L, Right as R};
        let ms = 1_000_000;
        let frames = [
            (L, 0),
            (R, 2 * ms),
            (L, 33 * ms),
            (L, 66 * ms),
            (R, 65 * ms),
            (R, 99 * ms),
            (R, 99 * ms),
            (L, 100 * ms),
            (L, 90 * ms),
            (R, 140 * ms),
        ];
        let (pairs, st) = run(&frames, 10 * ms);
        assert_eq!(pairs, vec![(0, 2 * ms), (66 * ms, 65 * ms), (100 * ms, 99 * ms)]);
        assert_eq!(st.pairs, 3);
        assert_eq!(st.unpaired.get(&("left", "no-partner")), Some(&1)); // 33 ms: right dropped it
        assert_eq!(st.unpaired.get(&("right", "duplicate")), Some(&1));
        assert_eq!(st.unpaired.get(&("left", "out-of-order")), Some(&1));
        assert_eq!(st.unpaired.get(&("right", "no-partner")), Some(&1)); // 140 ms: the end
        assert_eq!(st.left_frames + st.right_frames, 2 * st.pairs + st.unpaired_total());
    }

    /// One camera silent: frames wait up to `max_pending`, then are counted `overflow`; memory
    /// stays bounded.
    #[test]
    fn a_silent_camera_overflows_instead_of_growing() {
        let mut p = Pairer::new(PairingOptions { tolerance_ns: 10, max_pending: 8 });
        for i in 0..100u64 {
            assert!(p.push(Side::Left, i * 100, ()).is_empty());
        }
        assert_eq!(p.stats().unpaired.get(&("left", "overflow")), Some(&92));
        let (_, st) = p.finish();
        assert_eq!(st.unpaired_total(), 100);
    }

    proptest! {
        /// For random jitter (below a quarter period) and random drops, pairs are exactly the
        /// frame periods in which both cameras delivered, whatever the arrival interleaving.
        #[test]
        fn pairs_are_the_periods_both_cameras_delivered(
            seq in prop::collection::vec((0u64..8_000_000, 0u64..8_000_000, 0u8..10, any::<bool>()), 1..60)
        ) {
            let period = 33_000_000u64;
            let mut frames = Vec::new();
            let mut expect = Vec::new();
            for (i, &(jl, jr, drop, left_first)) in seq.iter().enumerate() {
                let t = 10 * period + i as u64 * period;
                let (l, r) = (t + jl, t + jr);
                let (has_l, has_r) = (drop != 0, drop != 1);
                let mut fs = Vec::new();
                if has_l { fs.push((Side::Left, l)); }
                if has_r { fs.push((Side::Right, r)); }
                if !left_first { fs.reverse(); }
                frames.extend(fs);
                if has_l && has_r { expect.push((l, r)); }
            }
            let (pairs, st) = run(&frames, 10_000_000);
            prop_assert_eq!(&pairs, &expect);
            prop_assert_eq!(st.left_frames + st.right_frames, 2 * st.pairs + st.unpaired_total());
        }
    }
}
