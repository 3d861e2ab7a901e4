//! ONNX Runtime's threads come from the one CPU pool's budget: every session runs on one
//! process-wide pool as large as `uw_core::par::threads()`, so more networks (a server's
//! U-Net, restorer and matcher, times its workers) add no threads. Its own test binary: the
//! thread count of a process that runs other tests at the same time means nothing.

#![cfg(feature = "ort")]

mod common;

use common::{image, ort_present};
use uw_gpu::ort::OrtSession;
use uw_gpu::{Matcher, StereoNet};

fn threads() -> usize {
    std::fs::read_dir("/proc/self/task").map(|d| d.count()).unwrap_or(0)
}

/// Four sessions, each run twice, start no thread after the first session: with one pool per
/// session (ONNX Runtime's default) each would start `cores - 1` more. The threads ONNX Runtime
/// started are at most the pool's size.
#[test]
fn sessions_share_one_pool_sized_like_the_cpu_pool() {
    if !cfg!(target_os = "linux") || !ort_present() {
        return;
    }
    let bytes = StereoNet::random(Matcher::McCnnFast, 3).features.to_onnx().encode();
    let x = image(48, 32, 1);
    let pool = uw_core::par::threads(); // starts the CPU pool before counting
    let before_ort = threads();
    let mut first = OrtSession::from_bytes(&bytes, 1, 0).unwrap();
    first.run(&x).unwrap();
    let after_first = threads();
    let mut more: Vec<OrtSession> =
        (0..3).map(|_| OrtSession::from_bytes(&bytes, 1, 0).unwrap()).collect();
    for _ in 0..2 {
        for s in &mut more {
            s.run(&x).unwrap();
        }
    }
    let after_all = threads();
    assert_eq!(after_all, after_first, "sessions started their own threads");
    assert!(
        after_first - before_ort <= pool,
        "ONNX Runtime started {} threads for a pool of {pool}",
        after_first - before_ort
    );
}
