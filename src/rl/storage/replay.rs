//! Stage 2's experience: the FIFO replay buffer on the networks' device, and its file (buffer.bin,
//! which `--resume` reads back).

use anyhow::{Context, Result, bail};
use burn::tensor::{DType, Device, Int, Tensor, TensorData};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The FIFO experience buffer: the newest `capacity` samples (one per environment and step) on the
/// networks' device; the oldest go first. Images are kept in f16 (f32 on a device without f16): half
/// the bytes of f32 and exact for 8-bit camera colours to 1/2048.
///
/// | tensor   | shape                  | dtype |
/// |----------|------------------------|-------|
/// | images   | (capacity, 6 H W)      | f16   |
/// | hand     | (capacity, 7)          | f32   |
/// | box_pose | (capacity, 7)          | f32   |
/// | teacher  | (capacity, 6)          | f32   |
pub struct Buffer {
    image: [usize; 3],
    capacity: usize,
    len: usize,
    /// Where the next sample goes (the ring's head).
    next: usize,
    /// The images' dtype.
    dtype: DType,
    images: Tensor<2>,
    hand: Tensor<2>,
    box_pose: Tensor<2>,
    teacher: Tensor<2>,
}

const BUFFER_MAGIC: &[u8; 8] = b"GRASPBF1";

/// What a saved buffer was made for, and where its ring stood.
#[derive(Serialize, Deserialize)]
struct BufferHeader {
    capacity: usize,
    image: [usize; 3],
    dtype: String,
    len: usize,
    next: usize,
    iteration: usize,
}

/// A mini-batch drawn from the buffer, in f32: images (b, 6, H, W), hand and box pose (b, 7),
/// teacher action (b, 6).
pub struct Batch {
    pub images: Tensor<4>,
    pub hand: Tensor<2>,
    pub box_pose: Tensor<2>,
    pub teacher: Tensor<2>,
}

impl Buffer {
    /// Room for `capacity` samples of images (channels, height, width).
    pub fn new(capacity: usize, image: [usize; 3], dev: &Device) -> Self {
        let z = |w: usize| Tensor::<2>::zeros([capacity, w], dev);
        let dtype = Self::image_dtype(dev);
        let images = Tensor::<2>::zeros([capacity, image.iter().product()], (dev, dtype));
        Self { image, capacity, len: 0, next: 0, dtype, images, hand: z(7), box_pose: z(7), teacher: z(6) }
    }

    fn image_dtype(dev: &Device) -> DType {
        if dev.supports_dtype(DType::F16) { DType::F16 } else { DType::F32 }
    }

    /// Bytes a buffer of `capacity` samples of `image` would hold on `dev`, and those of its images
    /// tensor alone (one allocation).
    pub fn size(capacity: usize, image: [usize; 3], dev: &Device) -> (u64, u64) {
        Self::size_of(capacity, image, Self::image_dtype(dev))
    }

    fn size_of(capacity: usize, image: [usize; 3], dtype: DType) -> (u64, u64) {
        let images = capacity as u64 * (dtype.size() * image.iter().product::<usize>()) as u64;
        (images + capacity as u64 * 4 * (7 + 7 + 6), images)
    }

    /// Samples held (at most the capacity).
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Bytes the buffer's tensors hold.
    pub fn bytes(&self) -> u64 {
        Self::size_of(self.capacity, self.image, self.dtype).0
    }

    /// Appends one step of every environment (n rows each, n <= capacity), over the oldest samples
    /// once full.
    pub fn push(&mut self, b: Batch) {
        let n = b.hand.dims()[0];
        assert!(n <= self.capacity, "a step of {n} samples does not fit a buffer of {}", self.capacity);
        let flat = b.images.reshape([n, self.image.iter().product::<usize>()]).cast(self.dtype);
        // the ring's head, split where it wraps
        let first = n.min(self.capacity - self.next);
        for (rows, at) in [(0..first, self.next), (first..n, 0)] {
            if rows.is_empty() {
                continue;
            }
            let dst = at..at + rows.len();
            let put = |buf: &mut Tensor<2>, src: &Tensor<2>| {
                let w = src.dims()[1];
                // moved out, not cloned: a tensor held twice is copied whole (491 MB of images) by
                // slice_assign instead of written in place
                let held = std::mem::replace(buf, Tensor::empty([0, w], &src.device()));
                *buf = held.slice_assign([dst.clone(), 0..w], src.clone().slice([rows.clone(), 0..w]));
            };
            put(&mut self.images, &flat);
            put(&mut self.hand, &b.hand);
            put(&mut self.box_pose, &b.box_pose);
            put(&mut self.teacher, &b.teacher);
        }
        self.next = (self.next + n) % self.capacity;
        self.len = (self.len + n).min(self.capacity);
    }

    /// Writes the buffer to `path` (in the layout of checkpoints: a JSON header, then the tensors' raw
    /// bytes, then a checksum), so that a resumed run keeps its experience.
    pub fn save(&self, path: &Path, iteration: usize) -> Result<()> {
        let h = BufferHeader {
            capacity: self.capacity,
            image: self.image,
            dtype: format!("{:?}", self.dtype),
            len: self.len,
            next: self.next,
            iteration,
        };
        let raw = |t: &Tensor<2>| t.clone().into_data().into_bytes();
        let (header, tensors) = (serde_json::to_vec(&h)?, [raw(&self.images), raw(&self.hand), raw(&self.box_pose), raw(&self.teacher)]);
        let blocks: Vec<&[u8]> = std::iter::once(header.as_slice()).chain(tensors.iter().map(|b| &b[..])).collect();
        crate::rl::checkpoint::write_file(path, BUFFER_MAGIC, &blocks)
    }

    /// Restores what `save` wrote, if it was made for this buffer's capacity, image shape and dtype;
    /// returns (samples, the iteration it was saved at).
    pub fn load(&mut self, path: &Path) -> Result<(usize, usize)> {
        let file = path.display();
        let mut b = crate::rl::checkpoint::read_file(path, BUFFER_MAGIC, 5..=5)?;
        let h: BufferHeader = serde_json::from_slice(&b[0]).with_context(|| format!("{file}: bad header"))?;
        let want = (self.capacity, self.image, format!("{:?}", self.dtype));
        if (h.capacity, h.image, h.dtype.clone()) != want || h.len > h.capacity || h.next >= h.capacity {
            bail!(
                "{file} holds {} of {} samples of {:?} {} images (next {}); this run's buffer is {} samples of {:?} {}",
                h.len,
                h.capacity,
                h.image,
                h.dtype,
                h.next,
                want.0,
                want.1,
                want.2
            );
        }
        let dev = self.hand.device();
        let mut tensor = |w: usize, dtype: DType| -> Result<Tensor<2>> {
            let bytes = b.pop().expect("five blocks");
            if bytes.len() != self.capacity * w * dtype.size() {
                bail!("{file} is corrupt (a block of {} bytes where {} belong)", bytes.len(), self.capacity * w * dtype.size());
            }
            Ok(Tensor::from_data(TensorData::from_bytes_vec(bytes, [self.capacity, w], dtype), (&dev, dtype)))
        };
        let (teacher, box_pose, hand) = (tensor(6, DType::F32)?, tensor(7, DType::F32)?, tensor(7, DType::F32)?);
        let images = tensor(self.image.iter().product(), self.dtype)?;
        (self.images, self.hand, self.box_pose, self.teacher, self.len, self.next) = (images, hand, box_pose, teacher, h.len, h.next);
        Ok((h.len, h.iteration))
    }

    /// The samples at `idx` (each < len), as f32.
    pub fn batch(&self, idx: Tensor<1, Int>) -> Batch {
        let b = idx.dims()[0];
        let [c, h, w] = self.image;
        let pick = |t: &Tensor<2>| t.clone().select(0, idx.clone());
        Batch {
            images: pick(&self.images).cast(DType::F32).reshape([b, c, h, w]),
            hand: pick(&self.hand),
            box_pose: pick(&self.box_pose),
            teacher: pick(&self.teacher),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::testing::vals;
    use burn::tensor::TensorData;

    /// A step of `n` environments whose every number is `v`.
    fn step(n: usize, v: f32) -> Batch {
        let dev = Device::flex();
        Batch {
            images: Tensor::full([n, 6, 4, 4], v, &dev),
            hand: Tensor::full([n, 7], v, &dev),
            box_pose: Tensor::full([n, 7], v, &dev),
            teacher: Tensor::full([n, 6], v, &dev),
        }
    }

    #[test]
    fn a_saved_buffer_loads_back_and_refuses_another_shape() {
        let dev = Device::flex();
        let mut buf = Buffer::new(6, [6, 4, 4], &dev);
        for k in 1..=4 {
            buf.push(step(2, k as f32 / 8.0));
        }
        let path = std::env::temp_dir().join(format!("grasp-gpu-buffer-{}.bin", std::process::id()));
        buf.save(&path, 7).unwrap();
        let mut back = Buffer::new(6, [6, 4, 4], &dev);
        assert_eq!(back.load(&path).unwrap(), (6, 7));
        assert_eq!((back.len, back.next), (buf.len, buf.next));
        let idx = || Tensor::from_data(TensorData::new((0..6i64).collect::<Vec<_>>(), [6]), &dev);
        let (a, b) = (buf.batch(idx()), back.batch(idx()));
        for (x, y) in
            [(a.images.reshape([6, 96]), b.images.reshape([6, 96])), (a.hand, b.hand), (a.box_pose, b.box_pose), (a.teacher, b.teacher)]
        {
            assert_eq!(x.into_data().try_to_vec::<f32>().unwrap(), y.into_data().try_to_vec::<f32>().unwrap());
        }
        let err = format!("{:#}", Buffer::new(8, [6, 4, 4], &dev).load(&path).unwrap_err());
        assert!(err.contains("this run's buffer is 8 samples"), "{err}");
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn the_buffer_drops_its_oldest_step_when_full() {
        let dev = Device::flex();
        // 3 steps of 2 environments
        let mut buf = Buffer::new(6, [6, 4, 4], &dev);
        // images kept compact from the start (not f32 then cast: twice the memory for a moment)
        assert_eq!((buf.images.dtype(), buf.dtype), (DType::F16, DType::F16));
        for k in 1..=4 {
            buf.push(step(2, k as f32 / 8.0));
            assert_eq!(buf.len(), (2 * k).min(6));
        }
        let all = buf.batch(Tensor::from_data(TensorData::new((0..6i64).collect::<Vec<_>>(), [6]), &dev));
        let mut held: Vec<f32> = vals(all.hand).chunks(7).map(|r| r[0]).collect();
        held.sort_by(f32::total_cmp);
        assert_eq!(held, vec![0.25, 0.25, 0.375, 0.375, 0.5, 0.5], "steps 2, 3, 4 remain");
        // every field of a sample travels together, the images through f16 exactly (k / 8)
        let img = vals(all.images);
        for (i, &h) in vals(all.teacher).iter().step_by(6).enumerate() {
            assert!(img[i * 96..(i + 1) * 96].iter().all(|&x| x == h), "sample {i}");
        }
        assert_eq!(buf.bytes(), 6 * (2 * 96 + 4 * 20));
    }
}
