//! `uw-gpu`: CNN feature extraction and cost volumes as WGSL compute shaders on `wgpu`, with a
//! CPU reference for every kernel and an ONNX Runtime backend.
//!
//! The learned matchers (network specs, ONNX loading, backends) are in [`nn`].

pub mod nn;
