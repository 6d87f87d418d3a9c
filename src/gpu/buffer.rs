//! GPU buffers as CubeCL handles, and their two-way identity with Burn tensors.

use super::Gpu;
use anyhow::{Result, anyhow};
use burn::backend::Cube;
use burn::backend::wgpu::CubeTensor;
use burn::tensor::{DType, Shape, Tensor};
use cubecl::server::Handle;

impl Gpu {
    /// A new buffer holding `data`.
    pub fn upload<T: bytemuck::Pod>(&self, data: &[T]) -> Handle {
        self.client.create_from_slice(bytemuck::cast_slice(data))
    }

    /// Overwrites a buffer we own with `data` (same byte length).
    pub fn write<T: bytemuck::Pod>(&self, handle: &Handle, data: &[T]) {
        let bytes = bytemuck::cast_slice::<T, u8>(data).to_vec();
        assert_eq!(bytes.len() as u64, handle.size_in_used(), "write of the wrong size");
        self.client.write(handle, cubecl::bytes::Bytes::from_bytes_vec(bytes));
    }

    /// Copies a buffer to the host (waits for the work that writes it).
    pub fn read<T: bytemuck::Pod>(&self, handle: &Handle) -> Result<Vec<T>> {
        let bytes = self.client.read_one(handle.clone()).map_err(|e| anyhow!("GPU read failed: {e:?}"))?;
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }

    /// The f32 buffer as a Burn tensor of `shape`, sharing its memory (no copy).
    pub fn tensor<const D: usize>(&self, handle: &Handle, shape: [usize; D]) -> Tensor<D> {
        assert_eq!(shape.iter().product::<usize>() * 4, handle.size_in_used() as usize, "shape does not match the buffer");
        let t = CubeTensor::new_contiguous(self.client.clone(), self.cube.clone(), Shape::new(shape), handle.clone(), DType::F32);
        Tensor::from_primitive::<Cube>(t)
    }

    /// The buffer behind a Burn f32 tensor (made contiguous first if it is a strided view). The handle
    /// shares the tensor's memory: our kernels read it in place.
    pub fn handle<const D: usize>(&self, tensor: Tensor<D>) -> Handle {
        let t: CubeTensor =
            tensor.without_autodiff().try_into_primitive::<Cube>().unwrap_or_else(|_| panic!("tensor is not on grasp-gpu's device"));
        assert_eq!(t.dtype, DType::F32, "grasp-gpu kernels read f32 tensors");
        burn::backend::wgpu::into_contiguous(t).handle
    }
}
