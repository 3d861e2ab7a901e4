//! `uw-recon info`: version and build information.

/// Arguments of `uw-recon info`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Print as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    // The GPU (wgpu/Vulkan) adapter, or why there is none (then uw runs on the CPU backend).
    let gpu = uw_gpu::adapter_info();
    let gpu_json = match &gpu {
        Ok(i) => serde_json::json!({ "available": true, "adapter": i }),
        Err(e) => serde_json::json!({ "available": false, "error": e.to_string(), "fallback": "cpu" }),
    };
    let info = serde_json::json!({
        "name": "uw-recon",
        "version": env!("CARGO_PKG_VERSION"),
        "gpu": gpu_json,
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&info)?);
    } else {
        println!("uw-recon {}", env!("CARGO_PKG_VERSION"));
        match &gpu {
            Ok(i) => println!(
                "gpu: {} ({}, {} {}, {}), max storage binding {} MiB, max buffer {} MiB",
                i.name,
                i.device_type,
                i.driver,
                i.driver_info,
                i.backend,
                i.max_storage_buffer_binding_size >> 20,
                i.max_buffer_size >> 20
            ),
            Err(e) => println!("gpu: none, using the CPU backend ({e})"),
        }
    }
    Ok(())
}
