//! The short version of the fuzzing measurement (`examples/fuzz.rs` runs a million inputs per
//! target): 3000 mutated inputs per parser, no panic, no slow input, bounded memory per input.

#![allow(unsafe_code)] // the counting global allocator

#[path = "../../../tests/support/peak_alloc.rs"]
mod peak_alloc;

use peak_alloc::{Counting, peak_during};
use uw_capture::fuzz::{FuzzOptions, Target, run};

#[global_allocator]
static ALLOC: Counting = Counting;

fn check(target: Target, cap_bytes: usize) {
    let r = run(
        target,
        &FuzzOptions { inputs: 3000, seed: 7, slow_s: 2.0 },
        &mut |_| {},
        &|f: &mut dyn FnMut() -> bool| peak_during(f),
    );
    assert_eq!(r.panics, 0, "{:?}", r.findings.iter().map(|f| &f.what).collect::<Vec<_>>());
    assert!(r.findings.is_empty(), "{:?}", r.findings.iter().map(|f| &f.what).collect::<Vec<_>>());
    assert!(
        r.accepted > 0 && r.refused > 0,
        "the seeds pass and mutations are refused: {:?}",
        r.to_json()
    );
    assert!(
        r.peak_bytes < cap_bytes,
        "{}: peak heap growth {} bytes per input",
        target.name(),
        r.peak_bytes
    );
}

/// The MCAP reader with message and image decoding: no panic, at most 32 MiB per input (the
/// record limit is 8 MiB; measured peak 2-3 MiB).
#[test]
fn mcap_reader_survives_mutations() {
    check(Target::Mcap, 32 << 20);
}

/// The pushed-pair form (multipart body to decoded pair, chunked anyhow): at most 16 MiB per
/// input.
#[test]
fn pair_form_survives_mutations() {
    check(Target::Form, 16 << 20);
}

/// PNG decoding: at most 64 MiB per input (the limit is 2^22 pixels).
#[test]
fn png_decoding_survives_mutations() {
    check(Target::Png, 64 << 20);
}
