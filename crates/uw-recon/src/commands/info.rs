//! `uw-recon info`: version, build and the inference backends this machine offers: the GPU
//! adapter (wgpu/Vulkan) and the ONNX Runtime library (which file, and how it was found).

use uw_gpu::Backend;

/// Arguments of `uw-recon info`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Print as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    // The GPU (wgpu/Vulkan) adapter, or why there is none.
    let gpu = uw_gpu::adapter_info();
    let gpu_json = match &gpu {
        Ok(i) => serde_json::json!({ "available": true, "adapter": i }),
        Err(e) => serde_json::json!({ "available": false, "error": e.to_string() }),
    };
    // The ONNX Runtime library the `ort` backend would load, found at run time.
    let ort = uw_gpu::ort_library();
    let ort_json = match &ort {
        Ok((path, source)) => serde_json::json!({
            "available": true,
            "library": path,
            "found_via": source,
            "found_via_description": source.describe(),
            "compiled": Backend::Ort.compiled(),
        }),
        Err(e) => {
            serde_json::json!({ "available": false, "error": e.to_string(), "compiled": Backend::Ort.compiled() })
        }
    };
    let compiled: Vec<&str> =
        Backend::ALL.into_iter().filter(|b| b.compiled()).map(Backend::name).collect();
    let auto = Backend::Auto.resolve();
    let info = serde_json::json!({
        "name": "uw-recon",
        "version": env!("CARGO_PKG_VERSION"),
        "gpu": gpu_json,
        "onnxruntime": ort_json,
        "backends_compiled": compiled,
        "auto_backend": auto.name(),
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
            Err(e) => println!("gpu: none ({e})"),
        }
        match &ort {
            Ok((path, source)) => {
                println!("onnxruntime: {} (found via {})", path.display(), source.describe())
            }
            Err(e) => println!("onnxruntime: not found ({e})"),
        }
        println!(
            "backends compiled: {}; --backend auto picks {}",
            compiled.join(", "),
            auto.name()
        );
    }
    Ok(())
}
