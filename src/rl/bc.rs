//! Stage 2 (docs/recipe.md): the stereo-vision student, its loss, the behaviour-cloning update and the DAgger
//! rule. The student sees only the two camera views and the hand's pose; it imitates the teacher's
//! actions and, as a training aid, regresses the box's pose from each view.
//!
//! | tensor   | shape           | meaning                                              | unit    |
//! |----------|-----------------|------------------------------------------------------|---------|
//! | images   | (n, 6, H, W)    | left RGB, then right RGB, in [0, 1]                  |         |
//! | hand     | (n, 7)          | the hand's position and quaternion                   | m, wxyz |
//! | action   | (n, 6)          | the student's (or teacher's) action                  |         |
//! | box_pose | (n, 7)          | the box's position and quaternion (pose head target) | m, wxyz |

use super::nets::Mlp;
use super::ppo::{adam, clip_grad_norm};
use crate::config::{BcConfig, Config};
use anyhow::{Context, Result, bail};
use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{AdaptiveAvgPool2d, AdaptiveAvgPool2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, Dropout, DropoutConfig, Linear, LinearConfig, PaddingConfig2d};
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::activation::{relu, softmax};
use burn::tensor::{DType, Device, Int, Tensor, TensorData};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The CNN applied to each view: (n, 3, H, W) -> (n, features) features: each channel of the last
/// convolution average-pooled to pool x pool cells and, with [bc] keypoints, also its keypoint.
#[derive(Module, Debug)]
pub struct Encoder {
    convs: Vec<Conv2d>,
    norms: Vec<BatchNorm>,
    pool: AdaptiveAvgPool2d,
    /// With keypoints: each channel's inverse softmax temperature (c), learned.
    keypoint_gain: Option<Param<Tensor<1>>>,
}

impl Encoder {
    fn new(cfg: &BcConfig, dev: &Device) -> Self {
        let chans: Vec<usize> = std::iter::once(3).chain(cfg.conv_channels.iter().copied()).collect();
        let convs = chans
            .windows(2)
            .enumerate()
            .map(|(i, c)| {
                Conv2dConfig::new([c[0], c[1]], [3, 3])
                    .with_stride(if i == 0 { [1, 1] } else { [2, 2] })
                    .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                    .init(dev)
            })
            .collect();
        let norms = cfg.conv_channels.iter().map(|&c| BatchNormConfig::new(c).init(dev)).collect();
        let keypoint_gain = cfg.keypoints.then(|| Param::from_tensor(Tensor::ones([Self::channels(cfg)], dev)));
        Self { convs, norms, pool: AdaptiveAvgPool2dConfig::new([cfg.pool, cfg.pool]).init(), keypoint_gain }
    }

    fn channels(cfg: &BcConfig) -> usize {
        cfg.conv_channels.last().copied().unwrap_or(3)
    }

    /// Features of one view: channels * pool^2, plus 2 per channel with keypoints.
    fn features(cfg: &BcConfig) -> usize {
        let c = Self::channels(cfg);
        c * cfg.pool * cfg.pool + if cfg.keypoints { 2 * c } else { 0 }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        // On the CPU our convolution kernels (src/rl/conv.rs), elsewhere Burn's: the same layer.
        let flex = super::conv::on_flex(&x.device());
        let conv = |c: &Conv2d, x: Tensor<4>| match (&c.bias, flex) {
            (Some(b), true) => super::conv::conv3x3(x, c.weight.val(), b.val(), c.stride[0]),
            _ => c.forward(x),
        };
        let x = self.convs.iter().zip(&self.norms).fold(x, |x, (c, norm)| norm_relu(norm, conv(c, x)));
        let pooled = self.pool.forward(x.clone()).flatten(1, 3); // (n, channels * pool^2)
        match &self.keypoint_gain {
            Some(gain) => Tensor::cat(vec![pooled, keypoints(x, gain.val())], 1),
            None => pooled,
        }
    }
}

/// A spatial softmax (Levine et al., 2016): for each channel of x (n, c, h, w), the expected
/// (column, row) position, in [-1, 1], under a softmax of gain * x over the map: (n, 2c), all columns
/// first. Average pooling keeps how much of a feature each cell holds, not where in the cell it is;
/// this keeps the position to a fraction of a cell (10 cm of the box's depth is about 2 pixels of a view).
/// On the CPU one fused op (src/rl/keypoints.rs), elsewhere Burn's.
fn keypoints(x: Tensor<4>, gain: Tensor<1>) -> Tensor<2> {
    if super::conv::on_flex(&x.device()) {
        return super::keypoints::keypoints(x, gain);
    }
    spatial_softmax(x, gain)
}

/// The keypoints of Burn's ops.
fn spatial_softmax(x: Tensor<4>, gain: Tensor<1>) -> Tensor<2> {
    let [n, c, h, w] = x.dims();
    let p = softmax(x.reshape([n, c, h * w]) * gain.reshape([1, c, 1]), 2);
    let map = |g: Vec<f32>| Tensor::<3>::from_data(TensorData::new(g, [1, 1, h * w]), &p.device());
    let (u, v) = super::keypoints::grid(h, w);
    let (u, v) = (map(u), map(v));
    let expect = |g: Tensor<3>| (p.clone() * g).sum_dim(2).reshape([n, c]);
    Tensor::cat(vec![expect(u), expect(v)], 1)
}

#[derive(Module, Debug)]
pub struct Student {
    encoder: Encoder,
    fusion: Linear,
    dropout: Dropout,
    action: Mlp,
    pose: Mlp,
    /// [bc] stereo_pose: the pose head reads the fused features, else each view's own.
    #[module(skip)]
    stereo_pose: bool,
}

/// What the student says about a batch.
pub struct StudentOut {
    /// (n, 6)
    pub action: Tensor<2>,
    /// The box pose (n, 7): one estimate from the fused features ([bc] stereo_pose), else one from
    /// the left and one from the right view.
    pub pose: Vec<Tensor<2>>,
}

impl StudentOut {
    /// The box pose (n, 7) the estimates agree on: their positions averaged; their quaternions
    /// normalised, each turned to the first's sign (the pose loss ignores the sign), summed and
    /// normalised, then put in the hemisphere of (0, 1, 0, 0), where every reset's box lies (a
    /// face-down box turned by at most pi/4 has x = cos(yaw / 2) > 0) and the teacher saw it.
    pub fn box_estimate(&self) -> Tensor<2> {
        // q, or -q where `dot` (n, 1) is negative
        let signed = |q: Tensor<2>, dot: Tensor<2>| q * (dot.greater_equal_elem(0.0).float() * 2.0 - 1.0);
        let quat = |p: &Tensor<2>| unit_rows(p.clone().narrow(1, 3, 4));
        let first = quat(&self.pose[0]);
        let (mut pos, mut q) = (self.pose[0].clone().narrow(1, 0, 3), first.clone());
        for p in &self.pose[1..] {
            let qi = quat(p);
            pos = pos + p.clone().narrow(1, 0, 3);
            q = q + signed(qi.clone(), (qi * first.clone()).sum_dim(1));
        }
        let q = unit_rows(q);
        let q = signed(q.clone(), q.narrow(1, 1, 1));
        Tensor::cat(vec![pos / self.pose.len() as f32, q], 1)
    }
}

impl Student {
    pub fn new(cfg: &BcConfig, dev: &Device) -> Self {
        let features = Encoder::features(cfg);
        Self {
            encoder: Encoder::new(cfg, dev),
            fusion: LinearConfig::new(2 * features, cfg.fusion).init(dev),
            dropout: DropoutConfig::new(cfg.dropout).init(),
            action: Mlp::new(cfg.fusion + 7, &cfg.action_hidden, 6, dev),
            pose: Mlp::new(if cfg.stereo_pose { cfg.fusion } else { features }, &cfg.pose_hidden, 7, dev),
            stereo_pose: cfg.stereo_pose,
        }
    }

    /// images (n, 6, H, W), hand (n, 7).
    pub fn forward(&self, images: Tensor<4>, hand: Tensor<2>) -> StudentOut {
        let [n, _, h, w] = images.dims();
        // both views through the shared CNN in one batch: rows 2i (left) and 2i + 1 (right)
        let f = self.encoder.forward(images.reshape([2 * n, 3, h, w]));
        let per_view = f.dims()[1];
        let both = f.reshape([n, 2 * per_view]); // (n, left features | right features)
        let fused = self.dropout.forward(super::linear::dense(&self.fusion, both.clone(), true));
        // The stereo head's loss trains the fused features the action head reads: they must say
        // where the box is, depth included.
        let pose = match self.stereo_pose {
            true => vec![self.pose.forward(fused.clone())],
            false => (0..2).map(|k| self.pose.forward(both.clone().narrow(1, k * per_view, per_view))).collect(),
        };
        StudentOut { action: self.action.forward(Tensor::cat(vec![fused, hand], 1)), pose }
    }
}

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
        super::checkpoint::write_file(path, BUFFER_MAGIC, &blocks)
    }

    /// Restores what `save` wrote, if it was made for this buffer's capacity, image shape and dtype;
    /// returns (samples, the iteration it was saved at).
    pub fn load(&mut self, path: &Path) -> Result<(usize, usize)> {
        let file = path.display();
        let mut b = super::checkpoint::read_file(path, BUFFER_MAGIC, 5..=5)?;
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

/// `norm.forward(x)`, whose training path computes the batch statistics as means over the
/// contiguous pixels, then over the batch: Burn's op swaps the batch and channel axes first, which
/// copies the whole activation (twice forward, twice backward). Without the copies a 1000-sample
/// update took 5.25 s instead of 5.69 s on 2 cores (bench bc, alternated twice).
fn batch_norm(norm: &BatchNorm, x: Tensor<4>) -> Tensor<4> {
    if !trains(norm, &x) {
        return norm.forward(x);
    }
    let [n, c, h, w] = x.dims();
    let flat = x.reshape([n, c, h * w]);
    let mean = flat.clone().mean_dim(2).mean_dim(0); // (1, c, 1)
    let centred = flat - mean.clone();
    let var = centred.clone().square().mean_dim(2).mean_dim(0); // biased, as Burn's
    let scale = (var.clone() + norm.epsilon).sqrt().recip() * norm.gamma.val().reshape([1, c, 1]);
    let out = centred * scale + norm.beta.val().reshape([1, c, 1]);
    update_running(norm, mean.reshape([c]), var.reshape([c]));
    out.reshape([n, c, h, w])
}

/// A layer's BatchNorm, then ReLU. Training on the CPU backend, one fused op (src/rl/norm.rs);
/// elsewhere Burn's ops (`batch_norm`, `relu`).
fn norm_relu(norm: &BatchNorm, x: Tensor<4>) -> Tensor<4> {
    if trains(norm, &x) && super::conv::on_flex(&x.device()) {
        let (y, mean, var) = super::norm::bn_relu(x, norm.gamma.val(), norm.beta.val(), norm.epsilon as f32);
        update_running(norm, mean, var);
        return y;
    }
    relu(batch_norm(norm, x))
}

/// Whether `norm` takes the batch's statistics for `x` (training, with a graph), not its running ones.
fn trains(norm: &BatchNorm, x: &Tensor<4>) -> bool {
    x.device().is_autodiff() && norm.training.is_enabled()
}

/// BatchNorm's running averages after a training batch with these statistics (c).
fn update_running(norm: &BatchNorm, mean: Tensor<1>, var: Tensor<1>) {
    let m = norm.momentum;
    let running = |state: &burn::module::RunningState<Tensor<1>>, batch: Tensor<1>| {
        let old = state.value_sync().to_device(&batch.device());
        state.update((old.mul_scalar(1.0 - m) + batch.detach().mul_scalar(m)).detach());
    };
    running(&norm.running_mean, mean);
    running(&norm.running_var, var);
}

/// Each row of `q` (n, k) scaled to unit length (a quaternion per row, whatever its norm).
pub(crate) fn unit_rows(q: Tensor<2>) -> Tensor<2> {
    q.clone() / (q.square().sum_dim(1).sqrt() + 1e-8)
}

/// The units of the pose loss's terms: each position axis's error is divided by `pos` (m), the
/// orientation term 1 - |<q_pred, q>| by `rot`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseScale {
    pub pos: [f32; 3],
    pub rot: f32,
}

impl PoseScale {
    /// Metres and the raw orientation term: the reference's loss.
    pub const METRES: Self = Self { pos: [1.0; 3], rot: 1.0 };
    /// The smallest spread a position axis is scaled by (m), and a yaw (rad): the reset's z is fixed.
    pub const MIN_POS: f32 = 0.01;
    pub const MIN_YAW: f32 = 0.01;

    /// [bc] pose_scaled: the spread (standard deviation) of the reset's box placement along each
    /// axis, (hi - lo) / sqrt(12) of a uniform range, at least `MIN_POS`; and the orientation term
    /// at a yaw error of one spread of the reset's yaw, 1 - cos(sigma / 2). An error of one spread
    /// costs 1 on every term, so the loss weighs centimetres where the box lies (the default's x:
    /// 11.5 cm, 1 cm costing 75 times its square in metres). Otherwise `METRES`.
    pub fn new(cfg: &Config) -> Self {
        if !cfg.bc.pose_scaled {
            return Self::METRES;
        }
        let t = &cfg.task;
        let spread = |[lo, hi]: [f32; 2], min: f32| ((hi - lo).abs() / 12f32.sqrt()).max(min);
        let yaw = spread(t.box_yaw, Self::MIN_YAW);
        Self { pos: [spread(t.box_x, Self::MIN_POS), spread(t.box_y, Self::MIN_POS), Self::MIN_POS], rot: 1.0 - (yaw / 2.0).cos() }
    }
}

/// The pose head's loss: the mean squared position error per axis, in units of `scale.pos`, plus
/// mean(1 - |<q_pred, q>|) of the normalised quaternions (the sign of a quaternion does not
/// matter) in units of `scale.rot`.
pub fn pose_loss(pred: Tensor<2>, target: Tensor<2>, scale: PoseScale) -> Tensor<1> {
    let unit = Tensor::<2>::from_data(TensorData::new(scale.pos.map(|s| 1.0 / s).to_vec(), [1, 3]), &pred.device());
    let pos = ((pred.clone().narrow(1, 0, 3) - target.clone().narrow(1, 0, 3)) * unit).square().mean();
    let q = unit_rows(pred.narrow(1, 3, 4));
    let dot = (q * target.narrow(1, 3, 4)).sum_dim(1).abs();
    pos + (dot.neg() + 1.0).mean() / scale.rot
}

/// The DAgger fallback: per environment, the student's action where it is within `threshold` of the
/// teacher's, else the teacher's. Returns the executed actions (n, 6), 1.0 where the student's ran,
/// and the squared distance between the two actions (n).
pub fn dagger(student: Tensor<2>, teacher: Tensor<2>, threshold: f32) -> (Tensor<2>, Tensor<1>, Tensor<1>) {
    let sq = (student.clone() - teacher.clone()).square().sum_dim(1); // (n, 1)
    let near = sq.clone().sqrt().lower_elem(threshold);
    let used = near.clone().float().squeeze_dim::<1>(1);
    (teacher.mask_where(near.expand(student.dims()), student), used, sq.squeeze_dim::<1>(1))
}

/// How close the hand's origin must be to the box's centre (m) for a step to count as the last reach:
/// at a grasp they are about 0.1 m apart (the hand's origin to its fingertips, 0.1034 m).
pub const NEAR_BOX: f32 = 0.2;

/// (n): 1 where the hand (n, 7) is within `NEAR_BOX` of the box (n, 7), else 0 (positions first).
pub fn hand_near_box(hand: Tensor<2>, box_pose: Tensor<2>) -> Tensor<1> {
    let d = (hand.narrow(1, 0, 3) - box_pose.narrow(1, 0, 3)).square().sum_dim(1);
    d.lower_elem(NEAR_BOX * NEAR_BOX).float().squeeze_dim::<1>(1)
}

/// Losses of one update (means over the batch), and with `Bc::profile` the seconds its forward
/// pass and losses took (the rest is the backward pass, the clip and Adam).
#[derive(Debug, Clone, Copy)]
pub struct BcStats {
    pub action_loss: f32,
    pub pose_loss: f32,
    pub forward_s: Option<f64>,
}

/// An exponential moving average of a student's float tensors, its weights and its BatchNorm running
/// statistics, off the autodiff graph. After update k (from 0) avg = d avg + (1 - d) trained, with
/// d = min(decay, (1 + k) / (10 + k)), so that the first updates do not average in the random start.
/// The two students are matched tensor by tensor in visiting order (one architecture), not by
/// parameter id, which a checkpoint loaded into a fresh student need not keep.
pub struct Ema {
    pub decay: f64,
    pub updates: usize,
    /// On the networks' device, without autodiff.
    pub model: Student,
}

impl Ema {
    /// Starts at `trained`'s tensors.
    pub fn new(trained: &Student, decay: f64) -> Self {
        Self { decay, updates: 0, model: trained.valid() }
    }

    pub fn update(&mut self, trained: &Student) {
        struct Flat(Vec<Tensor<1>>);
        impl ModuleVisitor for Flat {
            fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
                let n = p.shape().num_elements();
                self.0.push(p.val().reshape([n]));
            }
        }
        struct Blend {
            trained: std::vec::IntoIter<Tensor<1>>,
            d: f32,
        }
        impl ModuleMapper for Blend {
            fn map_float<const D: usize>(&mut self, p: Param<Tensor<D>>) -> Param<Tensor<D>> {
                let new = self.trained.next().expect("the averaged and the trained student have one architecture");
                p.map(|avg| {
                    let shape = avg.shape();
                    (avg.mul_scalar(self.d) + new.reshape(shape).mul_scalar(1.0 - self.d)).detach()
                })
            }
        }
        // valid() first: it folds the last BatchNorm update into the running statistics
        let mut flat = Flat(Vec::new());
        trained.valid().visit(&mut flat);
        let k = self.updates as f64;
        let d = self.decay.min((1.0 + k) / (10.0 + k)) as f32;
        self.model = self.model.clone().map(&mut Blend { trained: flat.0.into_iter(), d });
        self.updates += 1;
    }
}

/// The student, its optimizer and, with [bc] ema_decay > 0, the moving average of its weights.
pub struct Bc {
    pub cfg: BcConfig,
    pub pose_scale: PoseScale,
    /// On the autodiff variant of `device`: the weights Adam trains.
    pub model: Student,
    pub opt: ModuleOptimizer,
    pub ema: Option<Ema>,
    pub device: Device,
    /// Wait for the device after the forward pass and time it (`bench bc`; costs a sync).
    pub profile: bool,
}

impl Bc {
    /// The student of `cfg.bc`, its pose loss scaled for `cfg.task`'s placements (`PoseScale::new`).
    pub fn new(cfg: &Config, device: &Device) -> Self {
        let b = &cfg.bc;
        let model = Student::new(b, &device.clone().autodiff());
        let ema = (b.ema_decay > 0.0).then(|| Ema::new(&model, b.ema_decay));
        Self { cfg: b.clone(), pose_scale: PoseScale::new(cfg), model, opt: adam().init(), ema, device: device.clone(), profile: false }
    }

    /// The student that acts and is saved for evaluation (inference mode, on `device`): the moving
    /// average where there is one, else the trained weights.
    pub fn policy(&self) -> Student {
        match &self.ema {
            Some(ema) => ema.model.clone(),
            None => self.model.valid(),
        }
    }

    /// One Adam step on a mini-batch (tensors on `device`): loss = MSE(action, teacher's) + pose_weight
    /// x the pose loss of each estimate, the gradients clipped to `max_grad_norm` before the step.
    pub fn update(&mut self, images: Tensor<4>, hand: Tensor<2>, box_pose: Tensor<2>, teacher: Tensor<2>) -> anyhow::Result<BcStats> {
        let t0 = std::time::Instant::now();
        let (action_loss, pose) = self.losses(images, hand, box_pose, teacher);
        let loss = action_loss.clone() + pose.clone() * self.cfg.pose_weight;
        let forward_s = match self.profile {
            true => {
                self.device.sync().map_err(|e| anyhow::anyhow!("the networks' device failed: {e:?}"))?;
                Some(t0.elapsed().as_secs_f64())
            }
            false => None,
        };
        let grads = clip_grad_norm(&self.model, GradientsParams::from_grads(loss.backward(), &self.model), self.cfg.max_grad_norm);
        self.model = self.opt.step(self.cfg.learning_rate, self.model.clone(), grads);
        if let Some(ema) = &mut self.ema {
            ema.update(&self.model);
        }
        // a device that fails (lavapipe runs out of buffer room on large mini-batches) is an error, not a panic
        let read = |t: Tensor<1>| {
            t.detach()
                .without_autodiff()
                .try_into_scalar::<f32>()
                .map_err(|e| anyhow::anyhow!("the networks' device failed during the student's update: {e:?}"))
        };
        Ok(BcStats { action_loss: read(action_loss)?, pose_loss: read(pose)?, forward_s })
    }

    /// The action and the pose loss of a mini-batch (on `device`), with their autodiff graph.
    pub fn losses(&self, images: Tensor<4>, hand: Tensor<2>, box_pose: Tensor<2>, teacher: Tensor<2>) -> (Tensor<1>, Tensor<1>) {
        let ad = |t: Tensor<2>| t.autodiff();
        let out = self.model.forward(images.autodiff(), ad(hand));
        let action_loss = (out.action - ad(teacher)).square().mean();
        let target = ad(box_pose);
        let pose = out
            .pose
            .into_iter()
            .map(|p| pose_loss(p, target.clone(), self.pose_scale))
            .reduce(|a, b| a + b)
            .expect("one estimate at least");
        (action_loss, pose)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Distribution, TensorData};

    /// Runs `ours` and `reference` on one input of `shape` through two equal BatchNorms (gamma and
    /// beta off their defaults when `custom`, so that a ReLU cuts some outputs and not others) and
    /// checks the outputs, the input, gamma and beta gradients and both running statistics agree
    /// within `tol` (|a - b| < tol (1 + |b|)); returns the reference's output.
    fn compare_norms(
        shape: [usize; 4],
        custom: bool,
        tol: f32,
        ours: impl Fn(&BatchNorm, Tensor<4>) -> Tensor<4>,
        reference: impl Fn(&BatchNorm, Tensor<4>) -> Tensor<4>,
    ) -> Vec<f32> {
        let dev = Device::flex().autodiff();
        let c = shape[1];
        let init = || {
            let mut b = BatchNormConfig::new(c).init(&dev);
            if custom {
                let param = |f: fn(f32) -> f32| {
                    Tensor::<1>::from_data(TensorData::new((0..c).map(|i| f(i as f32)).collect::<Vec<_>>(), [c]), &dev).require_grad()
                };
                b.gamma = b.gamma.map(|_| param(|i| 0.5 + i * 0.3));
                b.beta = b.beta.map(|_| param(|i| i * 0.2 - 0.3));
            }
            b
        };
        let (a_norm, b_norm) = (init(), init());
        let x = Tensor::<4>::random(shape, Distribution::Normal(0.7, 2.0), &dev).require_grad();
        let weight = Tensor::<4>::random(shape, Distribution::Uniform(-1.0, 1.0), &dev);
        let grads = |out: Tensor<4>| (out * weight.clone()).sum().backward();
        let (a, b) = (ours(&a_norm, x.clone()), reference(&b_norm, x.clone()));
        let close = |a: Vec<f32>, b: Vec<f32>, what: &str| {
            let worst = a.iter().zip(&b).map(|(p, q)| (p - q).abs() / (1.0 + q.abs())).fold(0f32, f32::max);
            assert!(worst < tol, "{what} ({shape:?}): off by {worst}");
        };
        let out = vals(b.clone().without_autodiff());
        close(vals(a.clone().without_autodiff()), out.clone(), "output");
        let (ga, gb) = (grads(a), grads(b));
        close(vals(x.grad(&ga).unwrap()), vals(x.grad(&gb).unwrap()), "input gradient");
        close(vals(a_norm.gamma.val().grad(&ga).unwrap()), vals(b_norm.gamma.val().grad(&gb).unwrap()), "gamma gradient");
        close(vals(a_norm.beta.val().grad(&ga).unwrap()), vals(b_norm.beta.val().grad(&gb).unwrap()), "beta gradient");
        // value_sync: `value()` gives what the state held before this thread's updates.
        close(
            vals(a_norm.running_mean.value_sync().without_autodiff()),
            vals(b_norm.running_mean.value_sync().without_autodiff()),
            "running mean",
        );
        close(
            vals(a_norm.running_var.value_sync().without_autodiff()),
            vals(b_norm.running_var.value_sync().without_autodiff()),
            "running variance",
        );
        out
    }

    #[test]
    fn batch_norm_matches_burns_forward_gradients_and_running_statistics() {
        compare_norms([5, 3, 4, 6], false, 1e-4, batch_norm, |b, x| b.forward(x));
    }

    #[test]
    fn the_fused_norm_and_relu_match_burns_batch_norm_then_relu() {
        for shape in [[5, 3, 4, 6], [4, 8, 16, 16]] {
            let out = compare_norms(shape, true, 2e-4, norm_relu, |b, x| relu(b.forward(x)));
            assert!(out.contains(&0.0), "ReLU cuts some");
        }
    }

    fn t2(v: &[f32], shape: [usize; 2]) -> Tensor<2> {
        Tensor::from_data(TensorData::new(v.to_vec(), shape), &Device::flex())
    }

    fn vals<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    /// configs/reference_recipe.toml's [bc]: SPEC's student.
    fn reference() -> BcConfig {
        Config::from_toml(include_str!("../../configs/reference_recipe.toml")).unwrap().bc
    }

    /// A `Bc` of the default configuration but for its [bc].
    fn bc_of(b: &BcConfig, dev: &Device) -> Bc {
        Bc::new(&Config { bc: b.clone(), ..Config::default() }, dev)
    }

    #[test]
    fn the_reference_student_has_specs_shapes() {
        let dev = Device::flex();
        let s = Student::new(&reference(), &dev);
        let out = s.forward(Tensor::random([3, 6, 64, 64], Distribution::Uniform(0.0, 1.0), &dev), Tensor::zeros([3, 7], &dev));
        let dims: Vec<_> = out.pose.iter().map(|p| p.dims()).collect();
        assert_eq!((out.action.dims(), dims), ([3, 6], vec![[3, 7], [3, 7]]), "an estimate a view");
        // 64 -> 64 -> 32 -> 16 pixels, 32 channels pooled to 4 x 4: 512 features per view, fused from 1024
        assert_eq!(s.fusion.weight.dims(), [1024, 512]);
        assert_eq!(s.pose.hidden(), vec![64, 64]);
        assert_eq!(s.pose.forward(Tensor::zeros([1, 512], &dev)).dims(), [1, 7], "the pose head reads one view's 512");
        assert_eq!(s.action.hidden(), vec![128, 128, 64]);
    }

    #[test]
    fn the_stereo_pose_head_reads_the_fused_features_and_gives_one_estimate() {
        let dev = Device::flex();
        let cfg = BcConfig { stereo_pose: true, pose_scaled: true, ..BcConfig::default() };
        assert!(cfg.keypoints);
        let s = Student::new(&cfg, &dev);
        let out = s.forward(Tensor::random([3, 6, 64, 64], Distribution::Uniform(0.0, 1.0), &dev), Tensor::zeros([3, 7], &dev));
        let dims: Vec<_> = out.pose.iter().map(|p| p.dims()).collect();
        assert_eq!((out.action.dims(), dims), ([3, 6], vec![[3, 7]]));
        // both views' 576 features fused to 512, which the action head (with the hand's 7) and the pose head read
        assert_eq!(s.fusion.weight.dims(), [2 * 576, 512]);
        assert_eq!(s.pose.forward(Tensor::zeros([1, 512], &dev)).dims(), [1, 7]);
        assert_eq!(s.action.forward(Tensor::zeros([1, 512 + 7], &dev)).dims(), [1, 6]);
        // one view's estimate is its own box_estimate, its quaternion normalised into x >= 0
        let est = vals(out.box_estimate());
        let p = vals(out.pose[0].clone());
        assert!((0..3).all(|i| (est[i] - p[i]).abs() < 1e-6));
        assert!(est.chunks(7).all(|r| (r[3..].iter().map(|x| x * x).sum::<f32>() - 1.0).abs() < 1e-5 && r[4] >= 0.0));
    }

    #[test]
    fn keypoints_are_where_each_channel_peaks_and_widen_every_views_features() {
        let dev = Device::flex();
        // channel 0 peaks at row 1, column 3 of a 4 x 5 map; channel 1 is flat
        let mut x = vec![0.0f32; 2 * 20];
        x[5 + 3] = 30.0;
        let k = vals(keypoints(Tensor::from_data(TensorData::new(x, [1, 2, 4, 5]), &dev), Tensor::ones([2], &dev)));
        // columns then rows, in [-1, 1]: column 3 of 5 is 0.5, row 1 of 4 is -1/3; the flat map's mean is the centre
        for (got, want) in k.iter().zip([0.5, 0.0, -1.0 / 3.0, 0.0]) {
            assert!((got - want).abs() < 1e-5, "{k:?}");
        }
        let cfg = BcConfig { keypoints: true, ..reference() };
        let s = Student::new(&cfg, &dev);
        // 512 pooled features and 2 x 32 keypoint coordinates per view (the pose head reads one view's)
        assert_eq!(s.fusion.weight.dims(), [2 * 576, 512]);
        assert_eq!(s.pose.forward(Tensor::zeros([1, 576], &dev)).dims(), [1, 7]);
        let out = s.forward(Tensor::random([2, 6, 64, 64], Distribution::Uniform(0.0, 1.0), &dev), Tensor::zeros([2, 7], &dev));
        assert_eq!(out.action.dims(), [2, 6]);
        // the gains learn: one update moves them off 1
        let small = BcConfig {
            keypoints: true,
            conv_channels: vec![4, 4],
            fusion: 16,
            action_hidden: vec![16],
            pose_hidden: vec![8],
            ..BcConfig::default()
        };
        let mut bc = bc_of(&small, &dev);
        let r = |shape: [usize; 2]| Tensor::<2>::random(shape, Distribution::Uniform(-1.0, 1.0), &dev);
        bc.update(Tensor::random([4, 6, 64, 64], Distribution::Uniform(0.0, 1.0), &dev), r([4, 7]), r([4, 7]), r([4, 6])).unwrap();
        let gain = vals(bc.model.valid().encoder.keypoint_gain.expect("keypoints").val());
        assert!(gain.iter().all(|g| (g - 1.0).abs() > 1e-6), "{gain:?}");
    }

    /// A small student without dropout or keypoints: 4 channels pooled to 4 x 4, so 64 features a
    /// view, fused to 16.
    fn small_student(pose_weight: f32, stereo_pose: bool) -> BcConfig {
        BcConfig {
            pose_weight,
            stereo_pose,
            keypoints: false,
            conv_channels: vec![4, 4],
            fusion: 16,
            action_hidden: vec![16],
            pose_hidden: vec![8],
            dropout: 0.0,
            ..BcConfig::default()
        }
    }

    /// How far (max |change|) one update on random data moves the pose head's outputs on a probe.
    fn pose_head_moved(cfg: &BcConfig) -> f32 {
        let dev = Device::flex().autodiff();
        let r = |shape: [usize; 2]| Tensor::<2>::random(shape, Distribution::Uniform(-1.0, 1.0), &dev);
        let mut bc = bc_of(cfg, &dev);
        let width = if cfg.stereo_pose { cfg.fusion } else { 64 };
        let probe = Tensor::<2>::random([3, width], Distribution::Normal(0.0, 1.0), &Device::flex());
        let before = vals(bc.model.valid().pose.forward(probe.clone()));
        bc.update(Tensor::random([4, 6, 64, 64], Distribution::Uniform(0.0, 1.0), &dev), r([4, 7]), r([4, 7]), r([4, 6])).unwrap();
        let after = vals(bc.model.valid().pose.forward(probe));
        before.iter().zip(&after).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max)
    }

    #[test]
    fn pose_weight_scales_the_pose_loss_and_zero_leaves_the_pose_head_untrained() {
        // the action loss alone has no path to the pose head: Adam leaves it where it was
        for stereo in [false, true] {
            assert_eq!(pose_head_moved(&small_student(0.0, stereo)), 0.0);
            assert!(pose_head_moved(&small_student(1.0, stereo)) > 1e-4);
        }
    }

    #[test]
    fn the_stereo_pose_loss_trains_the_fused_features_the_action_head_reads() {
        // the pose loss's gradient at the fusion layer's weights: there with the stereo head, none
        // with a pose head a view, which reads the features before the fusion
        let fusion_grad = |stereo: bool| {
            let dev = Device::flex().autodiff();
            let bc = bc_of(&small_student(1.0, stereo), &dev);
            let r = |shape: [usize; 2]| Tensor::<2>::random(shape, Distribution::Uniform(-1.0, 1.0), &dev);
            let (_, pose) =
                bc.losses(Tensor::random([4, 6, 64, 64], Distribution::Uniform(0.0, 1.0), &dev), r([4, 7]), r([4, 7]), r([4, 6]));
            let grads = pose.backward();
            bc.model.fusion.weight.grad(&grads).map_or(0.0, |g| vals(g.abs().max()).into_iter().fold(0f32, f32::max))
        };
        assert!(fusion_grad(true) > 1e-6, "the stereo pose loss reaches the fusion layer");
        assert_eq!(fusion_grad(false), 0.0, "a pose head a view does not");
    }

    #[test]
    fn fused_keypoints_match_burns_ops_and_their_gradients() {
        let dev = Device::flex().autodiff();
        // A non-square map, gains of both signs and one far from 1, a channel with a sharp peak.
        let (n, c, h, w) = (3, 4, 5, 7);
        let mut x = Tensor::<4>::random([n, c, h, w], Distribution::Normal(0.5, 1.5), &dev).into_data().try_to_vec::<f32>().unwrap();
        x[2 * h * w + 9] = 12.0;
        let x = Tensor::<4>::from_data(TensorData::new(x, [n, c, h, w]), &dev).require_grad();
        let gain = Tensor::<1>::from_data(TensorData::new(vec![1.0f32, 0.3, 2.5, -0.8], [c]), &dev).require_grad();
        let (ours, burns) = (super::super::keypoints::keypoints(x.clone(), gain.clone()), spatial_softmax(x.clone(), gain.clone()));
        let close = |a: Vec<f32>, b: Vec<f32>, what: &str| {
            let worst = a.iter().zip(&b).map(|(p, q)| (p - q).abs() / (1e-3 + q.abs())).fold(0f32, f32::max);
            assert!(a.len() == b.len() && worst < 1e-4, "{what}: off by {worst}");
        };
        close(vals(ours.clone().without_autodiff()), vals(burns.clone().without_autodiff()), "keypoints");
        // A random weighting of the coordinates, so that every one's gradient differs.
        let probe = Tensor::<2>::random([n, 2 * c], Distribution::Uniform(-1.0, 1.0), &dev);
        let (g_ours, g_burn) = ((ours * probe.clone()).sum().backward(), (burns * probe).sum().backward());
        close(vals(x.grad(&g_ours).unwrap()), vals(x.grad(&g_burn).unwrap()), "the maps' gradient");
        close(vals(gain.grad(&g_ours).unwrap()), vals(gain.grad(&g_burn).unwrap()), "the gains' gradient");
    }

    #[test]
    fn the_box_estimate_averages_the_views_and_agrees_on_one_quaternion_sign() {
        let close = |a: Vec<f32>, b: &[f32]| assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6), "{a:?} != {b:?}");
        let est = |l: &[f32], r: &[f32]| {
            vals(StudentOut { action: t2(&[0.0; 6], [1, 6]), pose: vec![t2(l, [1, 7]), t2(r, [1, 7])] }.box_estimate())
        };
        // the same rotation from both views, of other signs and norms: the positions' mean, that
        // rotation as a unit quaternion with x >= 0
        let (c, s) = (0.3f32.cos(), 0.3f32.sin());
        let want = [0.41, 0.09, 0.04, 0.0, c, s, 0.0];
        close(est(&[0.4, 0.1, 0.03, 0.0, 2.0 * c, 2.0 * s, 0.0], &[0.42, 0.08, 0.05, 0.0, -0.5 * c, -0.5 * s, 0.0]), &want);
        close(est(&[0.4, 0.1, 0.03, 0.0, -c, -s, 0.0], &[0.42, 0.08, 0.05, 0.0, -3.0 * c, -3.0 * s, 0.0]), &want);
        // two rotations about z, 0.6 rad apart, of opposite signs: the one halfway
        close(
            est(&[0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0], &[0.0, 0.0, 0.0, 0.0, -(0.6f32.cos()), -(0.6f32.sin()), 0.0]),
            &[0.0, 0.0, 0.0, 0.0, c, s, 0.0],
        );
    }

    #[test]
    fn pose_loss_is_zero_at_the_target_whatever_the_quaternions_sign_or_norm() {
        let target = t2(&[0.4, 0.1, 0.03, 0.0, 1.0, 0.0, 0.0], [1, 7]);
        let flipped = t2(&[0.4, 0.1, 0.03, 0.0, -2.0, 0.0, 0.0], [1, 7]);
        assert!(vals(pose_loss(flipped, target.clone(), PoseScale::METRES))[0].abs() < 1e-6);
        // 0.1 m off in x and a quarter turn about z: 0.01 / 3 + 1 - cos(pi / 4)
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let off = t2(&[0.5, 0.1, 0.03, 0.0, h, h, 0.0], [1, 7]);
        let want = 0.01 / 3.0 + 1.0 - std::f32::consts::FRAC_1_SQRT_2;
        assert!((vals(pose_loss(off, target, PoseScale::METRES))[0] - want).abs() < 1e-5);
    }

    #[test]
    fn the_pose_scale_is_the_placements_spread_per_axis() {
        // the default placements: x in [0.2, 0.6], y in [-0.25, 0.25], z fixed, yaw in [-pi/4, pi/4]
        let mut scaled = Config::default();
        scaled.bc.pose_scaled = true;
        let s = PoseScale::new(&scaled);
        let want_pos = [0.4 / 12f32.sqrt(), 0.5 / 12f32.sqrt(), 0.01]; // 0.11547, 0.14434, the floor
        let yaw = std::f32::consts::FRAC_PI_2 / 12f32.sqrt(); // 0.45345 rad
        let want_rot = 1.0 - (yaw / 2.0).cos(); // 0.0255922
        assert!(s.pos.iter().zip(want_pos).all(|(a, b)| (a - b).abs() < 1e-6) && (s.rot - want_rot).abs() < 1e-6, "{s:?}");
        assert!((s.pos[0] - 0.115470).abs() < 1e-6 && (s.rot - 0.0255922).abs() < 1e-6);
        assert_eq!(PoseScale::new(&Config::default()), PoseScale::METRES, "the default, as the reference, in metres");
        // 2 cm off in x and 1 cm in y, turned by one spread of yaw: (0.02 / 0.11547)^2 / 3 +
        // (0.01 / 0.14434)^2 / 3 + 1 = 0.01000 + 0.00160 + 1
        let target = t2(&[0.4, 0.1, 0.025, 0.0, 1.0, 0.0, 0.0], [1, 7]);
        let (c, sn) = ((yaw / 2.0).cos(), (yaw / 2.0).sin());
        // (0, 1, 0, 0) turned about world z by yaw: (0, c, s, 0)
        let off = t2(&[0.42, 0.11, 0.025, 0.0, c, sn, 0.0], [1, 7]);
        let got = vals(pose_loss(off, target, s))[0];
        assert!((got - 1.0116).abs() < 1e-4, "{got}");
    }

    #[test]
    fn dagger_executes_the_students_action_only_near_the_teachers() {
        let teacher = t2(&[0.0; 12], [2, 6]);
        // env 0 is 0.5 from the teacher, env 1 is 1.5 away
        let student = t2(&[0.3, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.9, 1.2, 0.0, 0.0], [2, 6]);
        let (act, used, sq) = dagger(student, teacher, 1.0);
        assert_eq!(vals(used), vec![1.0, 0.0]);
        assert!(vals(sq).iter().zip([0.25, 2.25]).all(|(a, b)| (a - b).abs() < 1e-6));
        assert_eq!(vals(act), vec![0.3, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    }

    #[test]
    fn near_box_counts_the_hands_within_near_box_of_the_box() {
        // the box at (0.5, 0, 0.03); hands 0.15 m above it, 0.25 m to its side, and 0.19 m off in 3d
        let box_pose = t2(&[0.5, 0.0, 0.03, 1.0, 0.0, 0.0, 0.0].repeat(3), [3, 7]);
        let hand =
            t2(&[0.5, 0.0, 0.18, 0.0, 1.0, 0.0, 0.0, 0.75, 0.0, 0.03, 0.0, 1.0, 0.0, 0.0, 0.61, 0.11, 0.13, 0.0, 1.0, 0.0, 0.0], [3, 7]);
        // the third: (0.11, 0.11, 0.10) is 0.185 m
        assert_eq!(vals(hand_near_box(hand, box_pose)), vec![1.0, 0.0, 1.0]);
    }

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

    /// A small student's fusion weights and first running mean, as numbers.
    fn watched(s: &Student) -> Vec<f32> {
        let mut v = vals(s.fusion.weight.val());
        v.extend(vals(s.encoder.norms[0].running_mean.value()));
        v
    }

    #[test]
    fn the_moving_average_follows_the_trained_weights_and_batch_statistics() {
        let dev = Device::flex();
        dev.seed(5);
        let cfg = BcConfig {
            conv_channels: vec![4, 4],
            fusion: 16,
            action_hidden: vec![16],
            pose_hidden: vec![8],
            ema_decay: 0.5,
            ..BcConfig::default()
        };
        let mut bc = bc_of(&cfg, &dev);
        let r = |shape: [usize; 2]| Tensor::<2>::random(shape, Distribution::Uniform(-1.0, 1.0), &dev);
        let mut avg = watched(&bc.model.valid());
        for k in 0..3 {
            bc.update(Tensor::random([4, 6, 64, 64], Distribution::Uniform(0.0, 1.0), &dev), r([4, 7]), r([4, 7]), r([4, 6])).unwrap();
            // d = min(0.5, (1 + k) / (10 + k)): 0.1, 0.18, 0.25
            let d = (0.5f32).min((1.0 + k as f32) / (10.0 + k as f32));
            let trained = watched(&bc.model.valid());
            avg = avg.iter().zip(&trained).map(|(a, t)| d * a + (1.0 - d) * t).collect();
            let got = watched(&bc.policy());
            assert!(trained.iter().zip(&got).any(|(t, g)| (t - g).abs() > 1e-4), "update {k}: the average is not just the trained weights");
            for (i, (g, w)) in got.iter().zip(&avg).enumerate() {
                assert!((g - w).abs() < 1e-5 * (1.0 + w.abs()), "update {k}, value {i}: {g} vs {w}");
            }
        }
        assert_eq!(bc.ema.as_ref().unwrap().updates, 3);
    }

    #[test]
    fn the_student_learns_a_handful_of_buffered_steps() {
        // The stereo head with the scaled pose loss (7 at the start, against an action loss of 0.3)
        // holds the shared features on the pose first: its action loss falls after ~30 updates.
        let stereo = BcConfig { stereo_pose: true, pose_scaled: true, ..BcConfig::default() };
        for (name, b) in [("the reference", reference()), ("the default", BcConfig::default()), ("the stereo head", stereo)] {
            learns(name, &b);
        }
    }

    fn learns(name: &str, b: &BcConfig) {
        let dev = Device::flex();
        dev.seed(3);
        let mut bc = bc_of(b, &dev);
        // two steps of 4 environments, buffered, then learned from; the boxes where resets put them
        // (the scaled pose loss weighs a metre outside them ten thousand times)
        let mut buf = Buffer::new(100, [6, 64, 64], &dev);
        let row = |v: [f32; 7]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [1, 7]), &dev);
        let (lo, span) = (row([0.2, -0.25, 0.025, -1.0, -1.0, -1.0, -1.0]), row([0.4, 0.5, 0.0, 2.0, 2.0, 2.0, 2.0]));
        for _ in 0..2 {
            let r = |shape: [usize; 2], lo: f32| Tensor::<2>::random(shape, Distribution::Uniform(lo as f64, 1.0), &dev);
            let box_pose = r([4, 7], 0.0) * span.clone() + lo.clone();
            buf.push(Batch {
                images: Tensor::random([4, 6, 64, 64], Distribution::Uniform(0.0, 1.0), &dev),
                hand: r([4, 7], -1.0),
                box_pose,
                teacher: r([4, 6], -1.0),
            });
        }
        let all = Tensor::from_data(TensorData::new((0..8i64).collect::<Vec<_>>(), [8]), &dev);
        let losses: Vec<f32> = (0..100)
            .map(|_| {
                let b = buf.batch(all.clone());
                bc.update(b.images, b.hand, b.box_pose, b.teacher).unwrap().action_loss
            })
            .collect();
        println!("{name}: action loss over 100 updates: {losses:.3?}");
        assert!(losses[99] < 0.2 * losses[0], "{name}: the action loss went from {} to {}", losses[0], losses[99]);
    }
}
