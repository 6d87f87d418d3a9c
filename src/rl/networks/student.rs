//! The stereo-vision student (docs/recipe.md, stage 2): one CNN per view, the views' features
//! fused, an action head that also reads the hand's pose, and a pose head that regresses the box's
//! pose, from each view or (stereo_pose) from the fused features, as a training aid.
//!
//! | tensor   | shape           | meaning                                              | unit    |
//! |----------|-----------------|------------------------------------------------------|---------|
//! | images   | (n, 6, H, W)    | left RGB, then right RGB, in [0, 1]                  |         |
//! | hand     | (n, 7)          | the hand's position and quaternion                   | m, wxyz |
//! | action   | (n, 6)          | the student's (or teacher's) action                  |         |
//! | box_pose | (n, 7)          | the box's position and quaternion (pose head target) | m, wxyz |

use super::actor_critic::Mlp;
use crate::config::BcConfig;
use crate::ops::conv::conv;
use crate::ops::keypoints::keypoints;
use crate::ops::linear::dense;
use crate::ops::norm::norm_relu;
use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{AdaptiveAvgPool2d, AdaptiveAvgPool2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, Dropout, DropoutConfig, Linear, LinearConfig, PaddingConfig2d};
use burn::tensor::{Device, Tensor};

/// The CNN applied to each view: (n, 3, H, W) -> (n, features) features: each channel of the last
/// convolution average-pooled to pool x pool cells and, with [bc] keypoints, also its keypoint.
#[derive(Module, Debug)]
pub struct Encoder {
    pub(crate) convs: Vec<Conv2d>,
    pub(crate) norms: Vec<BatchNorm>,
    pub(crate) pool: AdaptiveAvgPool2d,
    /// With keypoints: each channel's inverse softmax temperature (c), learned.
    pub(crate) keypoint_gain: Option<Param<Tensor<1>>>,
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

    /// Channels of the last convolution.
    pub(crate) fn channels(cfg: &BcConfig) -> usize {
        cfg.conv_channels.last().copied().unwrap_or(3)
    }

    /// Features of one view: channels * pool^2, plus 2 per channel with keypoints.
    fn features(cfg: &BcConfig) -> usize {
        let c = Self::channels(cfg);
        c * cfg.pool * cfg.pool + if cfg.keypoints { 2 * c } else { 0 }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        let x = self.convs.iter().zip(&self.norms).fold(x, |x, (c, norm)| norm_relu(norm, conv(c, x)));
        let pooled = self.pool.forward(x.clone()).flatten(1, 3); // (n, channels * pool^2)
        match &self.keypoint_gain {
            Some(gain) => Tensor::cat(vec![pooled, keypoints(x, gain.val())], 1),
            None => pooled,
        }
    }
}

#[derive(Module, Debug)]
pub struct Student {
    pub(crate) encoder: Encoder,
    pub(crate) fusion: Linear,
    pub(crate) dropout: Dropout,
    pub(crate) action: Mlp,
    pub(crate) pose: Mlp,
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
        let fused = self.dropout.forward(dense(&self.fusion, both.clone(), true));
        // The stereo head's loss trains the fused features the action head reads: they must say
        // where the box is, depth included.
        let pose = match self.stereo_pose {
            true => vec![self.pose.forward(fused.clone())],
            false => (0..2).map(|k| self.pose.forward(both.clone().narrow(1, k * per_view, per_view))).collect(),
        };
        StudentOut { action: self.action.forward(Tensor::cat(vec![fused, hand], 1)), pose }
    }
}

/// Each row of `q` (n, k) scaled to unit length (a quaternion per row, whatever its norm).
pub fn unit_rows(q: Tensor<2>) -> Tensor<2> {
    q.clone() / (q.square().sum_dim(1).sqrt() + 1e-8)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::BcConfig;
    use crate::rl::testing::{bc_of, reference, t2, vals};
    use burn::tensor::{Distribution, TensorData};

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
}
