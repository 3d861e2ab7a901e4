//! Property test of the ONNX loader on hostile input (stable toolchain, proptest; 3 x 1000
//! cases, about a second): random byte mutations, insertions and truncations of the committed
//! fixtures (`tests/data/*.onnx`), fixtures with hostile values in valid protobuf, and random
//! bytes, must give `Ok` or `Err` from `Network::from_onnx_bytes`, never a panic, and
//! never an allocation above [`CAP`] (the fixtures are < 0.5 MB; the loader refuses tensors
//! above `onnx::limits::MAX_TENSOR_ELEMENTS` before allocating, and a tensor must carry the
//! values its dims describe, so nothing it allocates can be much larger than its input).
//!
//! A counting global allocator records the largest single request of this test binary (only
//! these tests run in it).
#![allow(unsafe_code)] // a global allocator is an `unsafe impl GlobalAlloc`; it only forwards to `System`

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};

use proptest::prelude::*;
use uw_gpu::Network;
use uw_gpu::onnx::{AttrValue, OnnxModel, TensorData};

/// The largest single allocation any case may make: 64 MiB (128x the largest fixture).
const CAP: usize = 64 << 20;

static LARGEST: AtomicUsize = AtomicUsize::new(0);

struct Counting;

// SAFETY: every method forwards to `System` with the caller's arguments unchanged; the only
// addition is an atomic maximum of the requested size.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        // SAFETY: forwarded as received.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        // SAFETY: forwarded as received.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded as received.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LARGEST.fetch_max(new_size, Ordering::Relaxed);
        // SAFETY: forwarded as received.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

fn fixtures() -> &'static [Vec<u8>] {
    static F: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    F.get_or_init(|| {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
        let mut names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|e| e == "onnx"))
            .collect();
        names.sort();
        assert!(names.len() >= 4, "expected the committed fixtures in {}", dir.display());
        names.iter().map(|p| std::fs::read(p).unwrap()).collect()
    })
}

/// Loads `bytes`; the property is that this returns at all (no panic, no abort) and stays under
/// the allocation cap.
fn load(bytes: Vec<u8>) {
    let r = Network::from_onnx_bytes(bytes);
    if let Ok(net) = &r {
        // What loads is internally consistent.
        net.validate().expect("a loaded network validates");
    }
    let largest = LARGEST.load(Ordering::Relaxed);
    assert!(largest <= CAP, "an allocation of {largest} bytes (cap {CAP})");
}

/// Integers that break naive code: signs, zero, powers of two near the limits, and anything.
fn hostile_int() -> impl Strategy<Value = i64> {
    prop_oneof![
        Just(-1i64),
        Just(0),
        Just(1 << 20),
        Just(1 << 31),
        Just(1 << 40),
        Just(i64::MAX),
        Just(i64::MIN),
        -300i64..300,
        any::<i64>(),
    ]
}

/// One edit of a byte string.
#[derive(Clone, Debug)]
enum Edit {
    /// Overwrite the byte at `pos % len`.
    Set(usize, u8),
    /// Insert bytes at `pos % (len + 1)`.
    Insert(usize, Vec<u8>),
    /// Remove `n` bytes at `pos % len`.
    Remove(usize, usize),
    /// Keep the first `pos % (len + 1)` bytes.
    Truncate(usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        4 => (any::<usize>(), any::<u8>()).prop_map(|(p, b)| Edit::Set(p, b)),
        // Varint-looking runs (0x80..0xff continuation bytes) hit length and dims fields.
        2 => (any::<usize>(), prop::collection::vec(prop_oneof![any::<u8>(), 0x80u8..=0xff], 1..12)).prop_map(|(p, b)| Edit::Insert(p, b)),
        1 => (any::<usize>(), 1usize..64).prop_map(|(p, n)| Edit::Remove(p, n)),
        1 => any::<usize>().prop_map(Edit::Truncate),
    ]
}

fn apply(bytes: &mut Vec<u8>, e: &Edit) {
    let len = bytes.len();
    match e {
        Edit::Set(p, b) if len > 0 => bytes[p % len] = *b,
        Edit::Insert(p, b) => {
            let at = p % (len + 1);
            bytes.splice(at..at, b.iter().copied());
        }
        Edit::Remove(p, n) if len > 0 => {
            let at = p % len;
            bytes.drain(at..(at + n).min(len));
        }
        Edit::Truncate(p) => bytes.truncate(p % (len + 1)),
        _ => {}
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1000, ..ProptestConfig::default() })]

    /// Mutated fixtures (1..8 edits of one of the committed models): Ok or Err, no panic,
    /// allocations under the cap.
    #[test]
    fn mutated_fixtures_never_panic(which in 0usize..64, edits in prop::collection::vec(edit(), 1..8)) {
        let f = fixtures();
        let mut bytes = f[which % f.len()].clone();
        for e in &edits {
            apply(&mut bytes, e);
        }
        load(bytes);
    }

    /// Structurally valid models with hostile values: a fixture decoded, then random dims of
    /// its tensors, integers of its attributes and floats of its tensors set to extreme or
    /// random values (negative, zero, 2^40, NaN, ...), encoded again: Ok or Err, no panic,
    /// under the cap. This reaches the network import (limits on kernels, pads, strides,
    /// scales, channels) rather than the wire format.
    #[test]
    fn hostile_values_never_panic(which in 0usize..64, edits in prop::collection::vec((0u8..3, any::<usize>(), any::<usize>(), hostile_int(), any::<f32>()), 1..6)) {
        let f = fixtures();
        let mut m = OnnxModel::parse(&f[which % f.len()]).unwrap();
        for (kind, i, j, v, x) in edits {
            let g = &mut m.graph;
            match kind {
                0 if !g.initializers.is_empty() => {
                    let k = i % g.initializers.len();
                    let t = &mut g.initializers[k];
                    if !t.dims.is_empty() {
                        let n = t.dims.len();
                        t.dims[j % n] = v;
                    }
                }
                1 if !g.nodes.is_empty() => {
                    let k = i % g.nodes.len();
                    for (_, a) in g.nodes[k].attributes.iter_mut() {
                        if let AttrValue::Ints(vs) = a && !vs.is_empty() {
                            let n = vs.len();
                            vs[j % n] = v;
                        }
                    }
                }
                _ if !g.initializers.is_empty() => {
                    let k = i % g.initializers.len();
                    if let TensorData::F32(vs) = &mut g.initializers[k].data && !vs.is_empty() {
                        let n = vs.len();
                        vs[j % n] = x;
                    }
                }
                _ => {}
            }
        }
        load(m.encode());
    }

    /// Random bytes, bare or behind a ModelProto `graph` key (field 7, length-delimited) so
    /// that the graph, node and tensor parsers see them: Ok or Err, no panic, under the cap.
    #[test]
    fn random_bytes_never_panic(body in prop::collection::vec(any::<u8>(), 0..2048), framed in any::<bool>()) {
        let bytes = if framed {
            let mut b = vec![0x3a];
            let mut n = body.len();
            while n >= 0x80 {
                b.push((n as u8) | 0x80);
                n >>= 7;
            }
            b.push(n as u8);
            b.extend_from_slice(&body);
            b
        } else {
            body
        };
        load(bytes);
    }
}

/// The unmutated fixtures load (so the mutations start from real models), under the cap.
#[test]
fn fixtures_load_under_the_cap() {
    for f in fixtures() {
        load(f.clone());
        assert!(Network::from_onnx_bytes(f.clone()).is_ok());
    }
}
