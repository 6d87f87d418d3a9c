//! Launching our WGSL stages through CubeCL on Burn's client, so they queue in order with Burn's ops.

use super::Gpu;
use burn::backend::wgpu::{KernelSource, SourceKernel, SourceTemplate};
use cubecl::CubeDim;
use cubecl::prelude::KernelId;
use cubecl::server::{CubeCount, Handle, KernelArguments};

/// Threads per workgroup of every stage shader (`@workgroup_size(64)`: CubeCL injects nothing into
/// WGSL sources, so the shaders declare it and the dispatchers divide by it).
pub const WORKGROUP: u32 = 64;

/// A stage shader as CubeCL sees it; the stage name keys CubeCL's pipeline cache.
struct Stage(&'static str);

impl KernelSource for Stage {
    fn source(&self) -> SourceTemplate {
        SourceTemplate::new(super::shaders::source(self.0))
    }

    fn id(&self) -> KernelId {
        KernelId::new::<Self>().info(self.0)
    }

    fn lang(&self) -> &'static str {
        "wgsl"
    }
}

impl Gpu {
    /// Dispatches `stage` over `threads` invocations (one per environment, rounded up to whole
    /// workgroups) with `buffers` bound to @binding(0..) in order. Every binding must be used by the
    /// shader, and the shader must guard `gid.x` against its own count.
    pub fn launch(&self, stage: &'static str, threads: u32, buffers: &[&Handle]) {
        self.launch_groups(stage, threads.div_ceil(WORKGROUP), buffers);
    }

    /// Dispatches `groups` workgroups of `stage` (each of WORKGROUP threads): for shaders that give a
    /// whole workgroup one item, as the rasterizer does with a tile.
    pub fn launch_groups(&self, stage: &'static str, groups: u32, buffers: &[&Handle]) {
        if groups == 0 {
            return;
        }
        let bindings = buffers.iter().map(|h| (*h).clone().binding()).collect();
        self.client.launch(
            Box::new(SourceKernel::new(Stage(stage), CubeDim::new_1d(WORKGROUP))),
            CubeCount::Static(groups, 1, 1),
            KernelArguments::new().with_buffers(bindings),
        );
    }
}
