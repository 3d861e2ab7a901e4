//! Fuzz-style property test of the Middlebury `calib.txt` parser on the stable toolchain
//! (proptest): random mutations of a valid file (byte flips and overwrites, truncation,
//! insertion and removal, numbers replaced by hostile ones) never panic, and every refusal names
//! the file. 3000 cases with a fixed seed (`PROPTEST_CASES` / `PROPTEST_RNG_SEED` override).

use proptest::prelude::*;
use proptest::test_runner::{RngSeed, TestRunner};
use std::path::Path;
use uw_eval::MiddleburyCalib;

/// A calib.txt as Middlebury 2014 writes it (the Adirondack scene's values).
const VALID: &str = "cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]\n\
cam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]\n\
doffs=131.111\nbaseline=193.001\nwidth=2964\nheight=1988\nndisp=280\nisint=0\nvmin=31\nvmax=257\ndyavg=0.918\ndymax=1.516\n";

const HOSTILE: [&str; 8] =
    ["18446744073709551615", "-1", "nan", "inf", "1e400", "0", "-0", "4294967296"];

#[derive(Debug, Clone)]
enum Mutation {
    Flip(usize, u8),
    Truncate(usize),
    Insert(usize, u8),
    Remove(usize),
    Number(usize, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::Flip(i, b)),
        any::<usize>().prop_map(Mutation::Truncate),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::Insert(i, b)),
        any::<usize>().prop_map(Mutation::Remove),
        (any::<usize>(), 0..HOSTILE.len()).prop_map(|(i, k)| Mutation::Number(i, k)),
    ]
}

/// Applies the mutations; `Number` replaces the i-th run of digits by a hostile number.
fn apply(text: &str, muts: &[Mutation]) -> Vec<u8> {
    let mut b = text.as_bytes().to_vec();
    for m in muts {
        let n = b.len().max(1);
        match *m {
            Mutation::Flip(i, x) if !b.is_empty() => b[i % n] ^= x | 1,
            Mutation::Truncate(i) => b.truncate(i % (b.len() + 1)),
            Mutation::Insert(i, x) => b.insert(i % (b.len() + 1), x),
            Mutation::Remove(i) if !b.is_empty() => {
                b.remove(i % n);
            }
            Mutation::Number(i, k) => {
                let runs: Vec<(usize, usize)> = {
                    let mut v = Vec::new();
                    let mut start = None;
                    for (j, c) in b.iter().enumerate().chain(std::iter::once((b.len(), &b' '))) {
                        match (c.is_ascii_digit() || *c == b'.', start) {
                            (true, None) => start = Some(j),
                            (false, Some(s)) => {
                                v.push((s, j));
                                start = None;
                            }
                            _ => {}
                        }
                    }
                    v
                };
                if !runs.is_empty() {
                    let (s, e) = runs[i % runs.len()];
                    b.splice(s..e, HOSTILE[k].bytes());
                }
            }
            _ => {}
        }
    }
    b
}

/// Property: mutated calib.txt files parse or are refused with a message that names the file;
/// nothing panics; the unmutated file parses.
#[test]
fn calib_txt_mutations_are_handled() {
    let cases = if std::env::var_os("PROPTEST_CASES").is_some() {
        ProptestConfig::default().cases
    } else {
        3000
    };
    let seed = if std::env::var_os("PROPTEST_RNG_SEED").is_some() {
        ProptestConfig::default().rng_seed
    } else {
        RngSeed::Fixed(0x5eed_0101)
    };
    let mut runner = TestRunner::new(ProptestConfig {
        cases,
        rng_seed: seed,
        failure_persistence: None,
        ..ProptestConfig::default()
    });
    let path = Path::new("fuzz/calib.txt");
    runner
        .run(&prop::collection::vec(mutation(), 0..4), |muts| {
            let bytes = apply(VALID, &muts);
            match MiddleburyCalib::parse(&String::from_utf8_lossy(&bytes), path) {
                Ok(c) => prop_assert!(
                    c.width >= 1 && c.ndisp >= 1 && c.ndisp <= 65_536 && c.baseline_mm > 0.0
                ),
                Err(e) => {
                    let msg = e.to_string();
                    prop_assert!(!muts.is_empty(), "the valid file was refused: {msg}");
                    prop_assert!(
                        msg.contains("fuzz/calib.txt") && msg.len() > 30,
                        "undescriptive error {msg:?}"
                    );
                }
            }
            Ok(())
        })
        .unwrap();
}
