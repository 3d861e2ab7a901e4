//! Lab: time one WGSL compute kernel from a file (no Rust rebuild per experiment).
//! Args: FILE GX GY GZ then bindings in order: `p:w0,w1,..` (uniform u32 words), `u:N` (uniform
//! N floats), `s:N` (storage read N floats), `o:N` (storage read_write N floats), `t:W,H,L` (an
//! r32float 2-D array texture for `textureLoad`, contents left undefined).
//! Env SUBGROUP=1 asks for the subgroup feature; REPS=N sets the timed runs (default 3).
//! Run: `XDG_RUNTIME_DIR=/tmp cargo run -p uw-gpu --example wgsl_lab -- crates/uw-gpu/examples/lab/a_ssbo.wgsl 1024 1 1 p:2048,0 s:1048576 o:65536`
use std::time::Instant;
use wgpu::util::DeviceExt;

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: wgsl_lab FILE.wgsl GX GY GZ [p:w0,w1,..|u:N|s:N|o:N|t:W,H,L]... (see the file's doc)";
    let Some(g) = a
        .get(1..4)
        .and_then(|g| g.iter().map(|s| s.parse::<u32>().ok()).collect::<Option<Vec<u32>>>())
    else {
        eprintln!("{usage}");
        std::process::exit(2);
    };
    let src = std::fs::read_to_string(&a[0]).unwrap_or_else(|e| {
        eprintln!("cannot read {}: {e}", a[0]);
        std::process::exit(2);
    });
    let mut idesc = wgpu::InstanceDescriptor::new_without_display_handle();
    idesc.backends = wgpu::Backends::VULKAN;
    let instance = wgpu::Instance::new(idesc);
    let adapter =
        pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))
            .unwrap();
    let feats = if std::env::var("SUBGROUP").is_ok() {
        wgpu::Features::SUBGROUP
    } else {
        wgpu::Features::empty()
    };
    let info = adapter.get_info();
    eprintln!("adapter: {} ({}, {})", info.name, info.driver, info.driver_info);
    eprintln!(
        "adapter features subgroup: {}",
        adapter.features().contains(wgpu::Features::SUBGROUP)
    );
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: None,
        required_features: feats,
        required_limits: adapter.limits(),
        experimental_features: wgpu::ExperimentalFeatures::disabled(),
        memory_hints: wgpu::MemoryHints::Performance,
        trace: wgpu::Trace::Off,
    }))
    .unwrap();
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: None,
        source: wgpu::ShaderSource::Wgsl(src.into()),
    });
    let pipe = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: None,
        layout: None,
        module: &module,
        entry_point: Some("main"),
        compilation_options: Default::default(),
        cache: None,
    });
    let mut bufs = Vec::new();
    let mut views = Vec::new();
    for spec in &a[4..] {
        let (k, v) = spec.split_once(':').unwrap();
        if k == "t" {
            // t:W,H,L: an r32float 2-D array texture (sampled; textureLoad), W x H x L texels.
            let d: Vec<u32> = v.split(',').map(|s| s.parse().unwrap()).collect();
            let tex = device.create_texture(&wgpu::TextureDescriptor {
                label: None,
                size: wgpu::Extent3d { width: d[0], height: d[1], depth_or_array_layers: d[2] },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: wgpu::TextureFormat::R32Float,
                usage: wgpu::TextureUsages::TEXTURE_BINDING,
                view_formats: &[],
            });
            views.push((
                bufs.len() + views.len(),
                tex.create_view(&wgpu::TextureViewDescriptor {
                    dimension: Some(wgpu::TextureViewDimension::D2Array),
                    ..Default::default()
                }),
            ));
            continue;
        }
        let b = match k {
            "p" => {
                let w: Vec<u32> = v.split(',').map(|s| s.parse().unwrap()).collect();
                device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: None,
                    contents: bytemuck::cast_slice(&w),
                    usage: wgpu::BufferUsages::UNIFORM,
                })
            }
            _ => {
                let n: usize = v.parse().unwrap();
                let d: Vec<f32> = (0..n).map(|i| ((i * 7) % 13) as f32 / 13.0 - 0.5).collect();
                let usage = if k == "u" {
                    wgpu::BufferUsages::UNIFORM
                } else {
                    wgpu::BufferUsages::STORAGE
                };
                device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: None,
                    contents: bytemuck::cast_slice(&d),
                    usage,
                })
            }
        };
        bufs.push(b);
    }
    let layout = pipe.get_bind_group_layout(0);
    let n = bufs.len() + views.len();
    let mut entries: Vec<wgpu::BindGroupEntry> = Vec::new();
    let (mut bi, mut vi) = (bufs.iter(), views.iter().peekable());
    for i in 0..n {
        let resource = match vi.peek() {
            Some((j, _)) if *j == i => wgpu::BindingResource::TextureView(&vi.next().unwrap().1),
            _ => bi.next().unwrap().as_entire_binding(),
        };
        entries.push(wgpu::BindGroupEntry { binding: i as u32, resource });
    }
    let bg = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout: &layout,
        entries: &entries,
    });
    let reps: usize = std::env::var("REPS").ok().and_then(|s| s.parse().ok()).unwrap_or(3);
    for r in 0..reps + 1 {
        let t = Instant::now();
        let mut enc = device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&pipe);
            pass.set_bind_group(0, &bg, &[]);
            pass.dispatch_workgroups(g[0], g[1], g[2]);
        }
        queue.submit([enc.finish()]);
        device.poll(wgpu::PollType::wait_indefinitely()).unwrap();
        if r > 0 {
            println!("{:.4} s", t.elapsed().as_secs_f64());
        }
    }
}
