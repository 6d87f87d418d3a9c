//! `grasp-gpu info`: which device the engine runs on, and the limits that bound its batch sizes.

use crate::gpu::Gpu;
use anyhow::Result;

pub fn run() -> Result<()> {
    let gpu = Gpu::get()?;
    let (a, l) = (&gpu.adapter, &gpu.limits);
    println!("adapter: {} ({:?})", a.name, a.device_type);
    println!("backend: {:?}", a.backend);
    println!("driver: {} {}", a.driver, a.driver_info);
    println!("vendor/device id: {:#06x}/{:#06x}", a.vendor, a.device);
    println!(
        "max workgroup size: {} x {} x {}, {} invocations",
        l.max_compute_workgroup_size_x,
        l.max_compute_workgroup_size_y,
        l.max_compute_workgroup_size_z,
        l.max_compute_invocations_per_workgroup
    );
    println!("max workgroups per dimension: {}", l.max_compute_workgroups_per_dimension);
    println!("max workgroup storage: {} bytes", l.max_compute_workgroup_storage_size);
    println!("max storage buffer binding: {} bytes", l.max_storage_buffer_binding_size);
    println!("max buffer size: {} bytes", l.max_buffer_size);
    println!("max storage buffers per stage: {}", l.max_storage_buffers_per_shader_stage);
    Ok(())
}
