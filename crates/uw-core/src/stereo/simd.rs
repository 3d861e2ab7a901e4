//! Which vector instruction sets the matchers' hot loops may use.
//!
//! Every function with `#[target_feature]` variants dispatches through a [`SimdLevel`] cap: it
//! runs the widest variant that the cap allows and the CPU has. The public entry points pass
//! [`SimdLevel::default`] (no cap: whatever the CPU has); the parity tests pass each level the
//! CPU supports in turn and compare with [`SimdLevel::Portable`], so every vector path is tested,
//! not only the one the dispatcher would pick.

/// A cap on the vector code the matchers run, ordered from narrowest to widest.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
// Outside the tests every caller passes the default, so `Portable` is only named by them.
#[cfg_attr(not(test), allow(dead_code))]
pub(crate) enum SimdLevel {
    /// No `#[target_feature]` variant: the baseline build only.
    Portable,
    /// AVX2 and hardware popcount (also the popcount-only variants).
    Avx2,
    /// AVX-512 F/VL/BW with `vpopcntq` (VPOPCNTDQ) on top of [`SimdLevel::Avx2`].
    Avx512,
}

impl Default for SimdLevel {
    /// The widest level: every dispatcher takes the best variant the CPU has.
    fn default() -> Self {
        SimdLevel::Avx512
    }
}

impl SimdLevel {
    /// Every level, narrowest first.
    #[cfg(test)]
    pub(crate) const ALL: [SimdLevel; 3] =
        [SimdLevel::Portable, SimdLevel::Avx2, SimdLevel::Avx512];

    /// The CPU features a level's variants are compiled for (`is_x86_feature_detected!` names).
    pub(crate) fn features(self) -> &'static [&'static str] {
        match self {
            SimdLevel::Portable => &[],
            SimdLevel::Avx2 => &["avx2", "popcnt"],
            SimdLevel::Avx512 => {
                &["avx2", "popcnt", "avx512f", "avx512vl", "avx512bw", "avx512vpopcntdq"]
            }
        }
    }

    /// Whether this CPU has every feature of the level.
    pub(crate) fn supported(self) -> bool {
        self.features().iter().all(|f| has_feature(f))
    }

    /// The level's features this CPU lacks (all of them off x86-64).
    #[cfg(test)]
    pub(crate) fn missing_features(self) -> Vec<&'static str> {
        self.features().iter().copied().filter(|f| !has_feature(f)).collect()
    }

    /// Whether a dispatcher under this cap may run the variant of level `want`: the cap allows it
    /// and the CPU has its features.
    #[inline]
    pub(crate) fn allows(self, want: SimdLevel) -> bool {
        self >= want && want.supported()
    }
}

/// Runtime detection of one feature by name (cached by the standard library).
fn has_feature(name: &str) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        match name {
            "avx2" => std::arch::is_x86_feature_detected!("avx2"),
            "popcnt" => std::arch::is_x86_feature_detected!("popcnt"),
            "avx512f" => std::arch::is_x86_feature_detected!("avx512f"),
            "avx512vl" => std::arch::is_x86_feature_detected!("avx512vl"),
            "avx512bw" => std::arch::is_x86_feature_detected!("avx512bw"),
            "avx512vpopcntdq" => std::arch::is_x86_feature_detected!("avx512vpopcntdq"),
            _ => false,
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = name;
        false
    }
}

/// The vector levels a parity test can run on this CPU (all but [`SimdLevel::Portable`], which
/// is the reference), reported on stderr. A level the CPU lacks is skipped; under `CI=true` the
/// skip is written past the test harness's output capture, so the CI log says which vector paths
/// went untested (missing hardware does not fail the run).
#[cfg(test)]
pub(crate) fn levels_to_test(test: &str) -> Vec<SimdLevel> {
    use std::io::Write;
    let (run, skip): (Vec<SimdLevel>, Vec<SimdLevel>) =
        SimdLevel::ALL[1..].iter().partition(|l| l.supported());
    eprintln!("{test}: comparing {run:?} with Portable bit for bit");
    for l in &skip {
        let line = format!(
            "{test}: SIMD level {l:?} NOT COVERED: this CPU lacks {}\n",
            l.missing_features().join(", ")
        );
        if std::env::var("CI").is_ok_and(|v| v == "true") {
            let _ = std::io::stderr().write_all(line.as_bytes());
        } else {
            eprint!("{line}");
        }
    }
    run
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_are_ordered_and_nest() {
        // Property: a wider level needs every feature of a narrower one, so a cap that allows a
        // level allows the narrower ones wherever the CPU runs it.
        for w in SimdLevel::ALL.windows(2) {
            assert!(w[0] < w[1]);
            assert!(w[0].features().iter().all(|f| w[1].features().contains(f)), "{w:?}");
            assert!(!w[1].supported() || w[0].supported(), "{w:?}");
        }
        assert_eq!(SimdLevel::default(), SimdLevel::Avx512);
        assert!(
            SimdLevel::Portable.allows(SimdLevel::Portable)
                && !SimdLevel::Portable.allows(SimdLevel::Avx2)
        );
        assert_eq!(SimdLevel::Avx512.allows(SimdLevel::Avx2), SimdLevel::Avx2.supported());
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn detection_matches_the_standard_library() {
        assert_eq!(
            SimdLevel::Avx2.supported(),
            std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("popcnt")
        );
        assert_eq!(
            SimdLevel::Avx512.supported(),
            SimdLevel::Avx2.supported()
                && std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512vl")
                && std::arch::is_x86_feature_detected!("avx512bw")
                && std::arch::is_x86_feature_detected!("avx512vpopcntdq")
        );
    }
}
