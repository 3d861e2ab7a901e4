//! `uw-gpu`: CNN feature extraction and cost volumes as WGSL compute shaders on `wgpu`, with a
//! CPU reference for every kernel and an ONNX Runtime backend.
