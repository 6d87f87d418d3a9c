//! The one GPU context: our wgpu adapter/device/queue, with Burn's wgpu backend registered on that same
//! device, so buffers our WGSL kernels write are Burn tensors without a copy, and the reverse.

mod buffer;
pub(crate) mod kernel;
pub mod shaders;

pub use kernel::{Generated, WORKGROUP};

use anyhow::{Context, Result};
use burn::backend::wgpu::{RuntimeOptions, WgpuSetup, try_init_device, wgpu};
use std::sync::OnceLock;

/// No usable GPU adapter: the CLI turns this into exit code 2.
#[derive(Debug)]
pub struct NoAdapter(pub String);

impl std::fmt::Display for NoAdapter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "no GPU adapter found ({}); on a machine without a GPU install Mesa's software Vulkan driver: apt-get install mesa-vulkan-drivers",
            self.0
        )
    }
}

impl std::error::Error for NoAdapter {}

pub struct Gpu {
    /// Burn's device for tensors and modules (use `.autodiff()` for training).
    pub device: burn::tensor::Device,
    /// The same device as CubeCL sees it, and its client: our kernels launch through it, on the same
    /// queue and stream as Burn's work, so the two are ordered without extra synchronisation.
    pub cube: cubecl::Device,
    pub client: cubecl::client::Client,
    pub adapter: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
    /// The wgpu objects themselves (shared with Burn's runtime): the viewer makes its window's
    /// surface on this instance and copies our images into it on this queue.
    pub raw: Raw,
}

#[derive(Clone)]
pub struct Raw {
    pub instance: wgpu::Instance,
    pub adapter: wgpu::Adapter,
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
}

/// A distributed run's local rank (`use_slot`): on a machine with several hardware GPUs, the
/// ranks on it take one each, in turn.
static ADAPTER_SLOT: OnceLock<usize> = OnceLock::new();

/// Makes this process's GPU the `slot`-th hardware adapter (modulo their number) where the machine
/// has several; before the first `Gpu::get`. With one GPU (or only a software one) every slot shares it.
pub fn use_slot(slot: usize) {
    let _ = ADAPTER_SLOT.set(slot);
}

/// The `slot`-th (modulo) of the machine's hardware adapters, where it has more than one.
fn nth_gpu(instance: &wgpu::Instance, slot: usize) -> Option<wgpu::Adapter> {
    let mut gpus: Vec<wgpu::Adapter> = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::PRIMARY))
        .into_iter()
        .filter(|a| matches!(a.get_info().device_type, wgpu::DeviceType::DiscreteGpu | wgpu::DeviceType::IntegratedGpu))
        .collect();
    // one order on every rank: by bus position where the driver tells it, else by name
    gpus.sort_by_key(|a| {
        let i = a.get_info();
        (i.device_pci_bus_id.clone(), i.name.clone())
    });
    (gpus.len() > 1).then(|| gpus.swap_remove(slot % gpus.len()))
}

impl Gpu {
    /// The process-wide context, created on first use. Registering a device with Burn twice would
    /// make a second runtime with its own memory pools, so there is exactly one.
    pub fn get() -> Result<&'static Gpu> {
        // The failure is kept as text (anyhow errors are not Sync), with its kind.
        static GPU: OnceLock<std::result::Result<Gpu, (Option<NoAdapter>, String)>> = OnceLock::new();
        let init = || Gpu::create().map_err(|e| (e.downcast_ref::<NoAdapter>().map(|n| NoAdapter(n.0.clone())), format!("{e:#}")));
        match GPU.get_or_init(init) {
            Ok(g) => Ok(g),
            Err((Some(n), _)) => Err(NoAdapter(n.0.clone()).into()),
            Err((None, e)) => Err(anyhow::anyhow!("{e}")),
        }
    }

    fn create() -> Result<Gpu> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
            // Vulkan, Metal, DX12: every backend with full compute; lavapipe is a Vulkan adapter.
            backends: wgpu::Backends::PRIMARY,
            ..wgpu::InstanceDescriptor::new_without_display_handle()
        });
        let adapter = match ADAPTER_SLOT.get().and_then(|&slot| nth_gpu(&instance, slot)) {
            Some(a) => a,
            None => pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::HighPerformance,
                ..Default::default()
            }))
            .map_err(|e| NoAdapter(e.to_string()))?,
        };
        let info = adapter.get_info();
        let limits = adapter.limits();
        // CubeCL reads dtype support and limits from the adapter, so the device gets all of both.
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("grasp-gpu"),
            required_features: adapter.features().difference(wgpu::Features::MAPPABLE_PRIMARY_BUFFERS),
            required_limits: limits.clone(),
            // As CubeCL requests its own devices: its kernels may use the experimental features.
            experimental_features: unsafe { wgpu::ExperimentalFeatures::enabled() },
            memory_hints: wgpu::MemoryHints::MemoryUsage,
            trace: wgpu::Trace::Off,
        }))
        .with_context(|| format!("cannot open GPU device {} ({:?})", info.name, info.backend))?;
        let raw = Raw { instance: instance.clone(), adapter: adapter.clone(), device: device.clone(), queue: queue.clone() };
        let setup = WgpuSetup { instance, adapter, device, queue, backend: info.backend };
        let options = RuntimeOptions::try_default().map_err(|e| anyhow::anyhow!("{e:?}"))?;
        let wgpu_device = try_init_device(setup, options).map_err(|e| anyhow::anyhow!("Burn cannot use the GPU device: {e:?}"))?;
        let cube = cubecl::Device::Wgpu(wgpu_device.clone());
        Ok(Gpu { device: burn::tensor::Device::from(wgpu_device), client: cube.client(), cube, adapter: info, limits, raw })
    }

    /// The largest buffer a kernel can bind (the smaller of the binding and the buffer limits).
    pub fn max_binding_bytes(&self) -> u64 {
        self.limits.max_storage_buffer_binding_size.min(self.limits.max_buffer_size)
    }

    /// Bytes of device memory reserved by the device's allocator (our buffers and Burn's tensors).
    pub fn memory_reserved(&self) -> u64 {
        self.client.memory_report(cubecl::MemoryScope::Device).usage().bytes_reserved
    }

    /// Waits until all GPU work submitted from this thread (ours and Burn's) has finished.
    pub fn sync(&self) -> Result<()> {
        cubecl::future::block_on(self.client.sync()).map_err(|e| anyhow::anyhow!("GPU error: {e:?}"))
    }
}

/// Where the networks run (train, eval, view, bench).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq)]
pub enum NnDevice {
    Auto,
    Gpu,
    Cpu,
}

impl NnDevice {
    /// The networks' device, and whether it is Burn's CPU backend (auto: when the GPU is a software
    /// one, where Burn's CPU backend runs these small networks faster).
    pub fn pick(self, gpu: &Gpu) -> (burn::tensor::Device, bool) {
        let on_cpu = match self {
            NnDevice::Auto => gpu.adapter.device_type == burn::backend::wgpu::wgpu::DeviceType::Cpu,
            NnDevice::Gpu => false,
            NnDevice::Cpu => true,
        };
        (if on_cpu { burn::tensor::Device::flex() } else { gpu.device.clone() }, on_cpu)
    }
}
