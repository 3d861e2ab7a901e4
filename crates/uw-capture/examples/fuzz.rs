//! The fuzzing measurement: at least a million mutated inputs per parser, on the stable
//! toolchain, with no panic, no hang and bounded memory.
//!
//! ```sh
//! cargo run --release -p uw-capture --example fuzz -- mcap 1000000 [SEED]
//! cargo run --release -p uw-capture --example fuzz -- form 1000000
//! cargo run --release -p uw-capture --example fuzz -- png  1000000
//! ```
//!
//! Prints a JSON report (inputs, accepted, refused, panics, findings, slowest input, peak heap
//! growth of one input, inputs per second) and exits non-zero on any finding. Findings' inputs
//! are written to `fuzz-findings/<target>-<index>.bin`.

#![allow(unsafe_code)] // the counting global allocator

#[path = "../../../tests/support/peak_alloc.rs"]
mod alloc;

use uw_capture::fuzz::{FuzzOptions, Target, run};

#[global_allocator]
static ALLOC: alloc::Counting = alloc::Counting;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let Some(target) = args.get(1).and_then(|t| Target::parse(t)) else {
        eprintln!("usage: fuzz mcap|form|png INPUTS [SEED]");
        std::process::exit(2);
    };
    let inputs = args.get(2).and_then(|n| n.parse().ok()).unwrap_or(1_000_000u64);
    let seed = args.get(3).and_then(|n| n.parse().ok()).unwrap_or(1u64);
    let opts = FuzzOptions { inputs, seed, slow_s: 2.0 };
    let t0 = std::time::Instant::now();
    let r = run(
        target,
        &opts,
        &mut |n| {
            if n % 100_000 == 0 {
                eprintln!("{}: {n} inputs, {:.0} s", target.name(), t0.elapsed().as_secs_f64());
            }
        },
        &|f: &mut dyn FnMut() -> bool| alloc::peak_during(f),
    );
    let mut j = r.to_json();
    j["seed"] = serde_json::json!(seed);
    println!("{}", serde_json::to_string_pretty(&j).expect("json"));
    if !r.findings.is_empty() {
        let _ = std::fs::create_dir_all("fuzz-findings");
        for f in &r.findings {
            let _ = std::fs::write(
                format!("fuzz-findings/{}-{}.bin", target.name(), f.index),
                &f.input,
            );
            eprintln!("finding at input {}: {}", f.index, f.what);
        }
        std::process::exit(1);
    }
}
