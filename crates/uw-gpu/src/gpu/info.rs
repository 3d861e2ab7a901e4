//! Adapter description (always compiled, so that reports can name it without the `wgpu` feature).

/// What the adapter is and the limits the kernels depend on; serialisable for
/// `uw-recon info --json`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DeviceInfo {
    /// Adapter name (e.g. `llvmpipe (LLVM 15.0.6, 256 bits)` for lavapipe).
    pub name: String,
    /// `Cpu` (software, e.g. lavapipe), `DiscreteGpu`, `IntegratedGpu`, `VirtualGpu`, `Other`.
    pub device_type: String,
    /// Driver name.
    pub driver: String,
    /// Driver version / details.
    pub driver_info: String,
    /// Graphics API backend (`Vulkan`).
    pub backend: String,
    /// PCI vendor id.
    pub vendor: u32,
    /// PCI device id.
    pub device: u32,
    /// Largest storage-buffer binding, bytes (tiles are sized to fit it).
    pub max_storage_buffer_binding_size: u64,
    /// Largest buffer, bytes (a whole tensor must fit).
    pub max_buffer_size: u64,
    /// Largest uniform-buffer binding, bytes (conv weights of one channel block go there).
    pub max_uniform_buffer_binding_size: u64,
    /// Storage buffers per shader stage.
    pub max_storage_buffers_per_shader_stage: u32,
    /// Workgroups per dispatch dimension.
    pub max_compute_workgroups_per_dimension: u32,
    /// Invocations per workgroup.
    pub max_compute_invocations_per_workgroup: u32,
    /// Workgroup shared memory, bytes.
    pub max_compute_workgroup_storage_size: u32,
    /// The binding limit the tiling actually uses (smaller when forced by [`GpuOptions`]).
    pub tile_binding_limit: u64,
}
