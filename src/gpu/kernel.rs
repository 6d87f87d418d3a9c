//! Launching our WGSL stages through CubeCL on Burn's client, so they queue in order with Burn's ops.

use super::Gpu;
use burn::backend::wgpu::{KernelSource, SourceKernel, SourceTemplate};
use cubecl::CubeDim;
use cubecl::prelude::KernelId;
use cubecl::server::{CubeCount, Handle, KernelArguments};
use std::hash::{Hash, Hasher};
use std::sync::Arc;

/// Threads per workgroup of every stage shader (`@workgroup_size(64)`: CubeCL injects nothing into
/// WGSL sources, so the shaders declare it and the dispatchers divide by it).
pub const WORKGROUP: u32 = 64;

/// A stage shader as CubeCL sees it; the stage name keys CubeCL's pipeline cache.
struct Stage(&'static str);

/// A stage shader completed at run time (an entry point written for one model, as dynamics.wgsl's):
/// its text, and a hash of it that joins the name in the pipeline cache's key, so that two models'
/// sources in one process never share a pipeline.
#[derive(Clone)]
pub struct Generated {
    name: &'static str,
    text: Arc<str>,
    hash: u64,
}

impl Generated {
    pub fn new(name: &'static str, text: String) -> Self {
        let mut h = std::collections::hash_map::DefaultHasher::new();
        text.hash(&mut h);
        Self { name, text: text.into(), hash: h.finish() }
    }
}

impl KernelSource for Generated {
    fn source(&self) -> SourceTemplate {
        SourceTemplate::new(self.text.to_string())
    }

    fn id(&self) -> KernelId {
        KernelId::new::<Self>().info((self.name, self.hash))
    }

    fn lang(&self) -> &'static str {
        "wgsl"
    }
}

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
        self.dispatch(Stage(stage), groups, buffers);
    }

    /// `launch` for a shader completed at run time.
    pub fn launch_generated(&self, shader: &Generated, threads: u32, buffers: &[&Handle]) {
        self.dispatch(shader.clone(), threads.div_ceil(WORKGROUP), buffers);
    }

    fn dispatch<K: KernelSource + 'static>(&self, kernel: K, groups: u32, buffers: &[&Handle]) {
        if groups == 0 {
            return;
        }
        let bindings = buffers.iter().map(|h| (*h).clone().binding()).collect();
        self.client.launch(
            Box::new(SourceKernel::new(kernel, CubeDim::new_1d(WORKGROUP))),
            CubeCount::Static(groups, 1, 1),
            KernelArguments::new().with_buffers(bindings),
        );
    }
}
