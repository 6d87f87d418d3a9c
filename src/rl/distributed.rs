//! Data-parallel training over MPI (cargo feature `mpi`; docs/distributed.md). `mpiexec -n N
//! grasp-gpu train ...` runs N ranks. Each steps its share of the environments (seeded seed + rank)
//! and holds the same networks: rank 0's initial weights are broadcast, every mini-batch's gradients
//! are averaged over the ranks before the grad-norm clip, so that every rank takes the same step,
//! and whatever else an update decides on (PPO's KL, its advantages' normalisation, the student's
//! BatchNorm statistics) is reduced too. The stop flag (Ctrl-C) is agreed on once per iteration, and
//! rank 0 alone writes logs and checkpoints, after checking that every rank's weights are the same.
//!
//! A rank that dies leaves the others waiting in a collective, where MPI itself may wait forever:
//! a watchdog thread ends a rank that has waited longer than its timeout, with one line.
//!
//! Without the feature, or run alone, `Ranks::default()`: one rank, and every operation is a no-op.

use anyhow::{Result, bail};
use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::{Tensor, TensorData};
use std::rc::Rc;

/// The ranks of a run: one (the default) or those mpiexec started.
#[derive(Clone, Default)]
pub struct Ranks {
    inner: Option<Rc<Inner>>,
}

#[cfg(feature = "mpi")]
struct Inner {
    world: mpi::topology::SimpleCommunicator,
    rank: usize,
    size: usize,
    /// Milliseconds since `epoch` when the running collective began; 0 when none runs.
    waiting_since: std::sync::Arc<std::sync::atomic::AtomicU64>,
    epoch: std::time::Instant,
    // last: MPI_Finalize when the last handle goes
    _universe: mpi::environment::Universe,
}

#[cfg(not(feature = "mpi"))]
struct Inner {
    rank: usize,
    size: usize,
}

impl Ranks {
    /// The ranks this process runs among: MPI's world where the build has the `mpi` feature (a lone
    /// process is a world of one), else one. A rank that waits more than `timeout_s` in one
    /// collective exits (code 1). An error where mpiexec started several processes of a build
    /// without MPI: each would train alone into the same folder.
    pub fn init(timeout_s: f64) -> Result<Self> {
        #[cfg(feature = "mpi")]
        {
            use mpi::traits::Communicator;
            let Some(universe) = mpi::initialize() else { bail!("MPI is already initialised") };
            let world = universe.world();
            let (rank, size) = (world.rank() as usize, world.size() as usize);
            if size == 1 {
                return Ok(Self { inner: None });
            }
            let waiting_since = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
            let epoch = std::time::Instant::now();
            watchdog(waiting_since.clone(), epoch, rank, size, timeout_s);
            Ok(Self { inner: Some(Rc::new(Inner { world, rank, size, waiting_since, epoch, _universe: universe })) })
        }
        #[cfg(not(feature = "mpi"))]
        {
            let _ = timeout_s;
            // where MPICH's and Open MPI's launchers give a process its world's size
            const LAUNCHER_SIZE: [&str; 3] = ["PMI_SIZE", "OMPI_COMM_WORLD_SIZE", "PMIX_SIZE"];
            let launched = LAUNCHER_SIZE.iter().filter_map(|v| std::env::var(v).ok()?.parse::<usize>().ok()).max();
            match launched {
                Some(n) if n > 1 => bail!(
                    "started as one of {n} processes (mpiexec), but this build has no MPI: build with `--features mpi` (docs/distributed.md)"
                ),
                _ => Ok(Self::default()),
            }
        }
    }

    pub fn rank(&self) -> usize {
        self.inner.as_ref().map_or(0, |i| i.rank)
    }

    pub fn size(&self) -> usize {
        self.inner.as_ref().map_or(1, |i| i.size)
    }

    /// This rank's place among the ranks on its machine (MPICH's MPI_LOCALRANKID, Open MPI's
    /// OMPI_COMM_WORLD_LOCAL_RANK), else its rank: which of the machine's GPUs it takes.
    pub fn local_rank(&self) -> usize {
        ["MPI_LOCALRANKID", "OMPI_COMM_WORLD_LOCAL_RANK"].iter().find_map(|v| std::env::var(v).ok()?.parse().ok()).unwrap_or(self.rank())
    }

    /// Rank 0: the one that logs and writes checkpoints.
    pub fn is_root(&self) -> bool {
        self.rank() == 0
    }

    /// `v` summed over the ranks, in place, every rank receiving the same sums.
    pub fn sum(&self, v: &mut [f64]) {
        self.all_reduce(v);
    }

    /// `v` averaged over the ranks, in place.
    pub fn mean(&self, v: &mut [f32]) {
        if self.size() > 1 {
            self.all_reduce(v);
            let n = self.size() as f32;
            v.iter_mut().for_each(|x| *x /= n);
        }
    }

    /// True where any rank says true.
    pub fn any(&self, flag: bool) -> bool {
        let mut v = [flag as u8 as f64];
        self.all_reduce(&mut v);
        v[0] > 0.0
    }

    /// Rank 0's `v` on every rank.
    pub fn broadcast(&self, v: &mut [f32]) {
        #[cfg(feature = "mpi")]
        if let Some(i) = &self.inner {
            use mpi::traits::{Communicator, Root};
            i.collective(|| i.world.process_at_rank(0).broadcast_into(v));
        }
        #[cfg(not(feature = "mpi"))]
        let _ = v;
    }

    /// Ok where every rank's `checksum()` (of its weights, `checksum`) equals rank 0's; alone, Ok
    /// without computing it.
    pub fn agree(&self, checksum: impl FnOnce() -> u64) -> Result<()> {
        if self.size() == 1 {
            return Ok(());
        }
        let checksum = checksum();
        #[cfg_attr(not(feature = "mpi"), allow(unused_mut))] // without MPI nothing gathers into it
        let mut all = vec![checksum; self.size()];
        #[cfg(feature = "mpi")]
        if let Some(i) = &self.inner {
            use mpi::traits::CommunicatorCollectives;
            i.collective(|| i.world.all_gather_into(&checksum, &mut all[..]));
        }
        match all.iter().position(|&c| c != all[0]) {
            Some(r) => bail!("rank {r}'s weights differ from rank 0's (checksums {:016x} and {:016x})", all[r], all[0]),
            None => Ok(()),
        }
    }

    /// Ends every rank (MPI_Abort) after this one has failed, so that none waits for it.
    pub fn abort(&self, code: i32) {
        #[cfg(feature = "mpi")]
        if let Some(i) = &self.inner {
            use mpi::traits::Communicator;
            i.world.abort(code);
        }
        let _ = code;
    }

    fn all_reduce<T: Reducible>(&self, v: &mut [T]) {
        #[cfg(feature = "mpi")]
        if let Some(i) = &self.inner {
            use mpi::collective::SystemOperation;
            use mpi::traits::CommunicatorCollectives;
            let local = v.to_vec();
            i.collective(|| i.world.all_reduce_into(&local[..], v, SystemOperation::sum()));
        }
        #[cfg(not(feature = "mpi"))]
        let _ = v;
    }
}

/// The element types the ranks reduce.
#[cfg(feature = "mpi")]
pub trait Reducible: mpi::datatype::Equivalence + Copy {}
#[cfg(not(feature = "mpi"))]
pub trait Reducible: Copy {}
impl Reducible for f32 {}
impl Reducible for f64 {}

#[cfg(feature = "mpi")]
impl Inner {
    /// Runs one collective under the watchdog.
    fn collective<T>(&self, f: impl FnOnce() -> T) -> T {
        use std::sync::atomic::Ordering;
        self.waiting_since.store(self.epoch.elapsed().as_millis() as u64 + 1, Ordering::SeqCst);
        let out = f();
        self.waiting_since.store(0, Ordering::SeqCst);
        out
    }
}

/// Exits (code 1, one line) once a collective has waited more than `timeout_s`.
#[cfg(feature = "mpi")]
fn watchdog(since: std::sync::Arc<std::sync::atomic::AtomicU64>, epoch: std::time::Instant, rank: usize, size: usize, timeout_s: f64) {
    std::thread::spawn(move || {
        loop {
            std::thread::sleep(std::time::Duration::from_millis(250));
            let began = since.load(std::sync::atomic::Ordering::SeqCst);
            if began > 0 && (epoch.elapsed().as_millis() as u64).saturating_sub(began - 1) as f64 > timeout_s * 1000.0 {
                eprintln!(
                    "error: rank {rank} of {size}: the other ranks did not answer for {timeout_s} s (a rank died or hangs); stopping"
                );
                std::process::exit(1);
            }
        }
    });
}

/// The float tensors of `m` (parameters and running statistics, in visiting order) that `pick`
/// chooses by whether they require a gradient, flattened into one vector.
fn gather<M: Module>(m: &M, pick: fn(bool) -> bool) -> Vec<f32> {
    struct Gather(Vec<f32>, fn(bool) -> bool);
    impl ModuleVisitor for Gather {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            let t = p.val();
            if (self.1)(t.is_require_grad()) {
                self.0.extend(t.into_data().iter::<f32>());
            }
        }
    }
    let mut g = Gather(Vec::new(), pick);
    m.visit(&mut g);
    g.0
}

/// `m` with the tensors `pick` chooses taken from `values` (ordered as `gather` gives them), each
/// still requiring a gradient where it did.
fn scatter<M: Module>(m: M, values: &[f32], pick: fn(bool) -> bool) -> M {
    struct Scatter<'a>(&'a [f32], fn(bool) -> bool);
    impl ModuleMapper for Scatter<'_> {
        fn map_float<const D: usize>(&mut self, p: Param<Tensor<D>>) -> Param<Tensor<D>> {
            p.map(|t| {
                let (shape, grad) = (t.shape(), t.is_require_grad());
                if !(self.1)(grad) {
                    return t;
                }
                let (mine, rest) = self.0.split_at(shape.num_elements());
                self.0 = rest;
                Tensor::from_data(TensorData::new(mine.to_vec(), shape), &t.device()).set_require_grad(grad)
            })
        }
    }
    m.map(&mut Scatter(values, pick))
}

/// Every float tensor of `m` (its parameters and running statistics, in visiting order), flattened.
pub fn flat<M: Module>(m: &M) -> Vec<f32> {
    gather(m, |_| true)
}

/// `m` with its float tensors taken from `values` (ordered as `flat` gives them).
pub fn with_flat<M: Module>(m: M, values: &[f32]) -> M {
    scatter(m, values, |_| true)
}

/// A checksum of `m`'s float tensors' bits (FNV-1a): equal on two ranks where their weights are.
pub fn checksum<M: Module>(m: &M) -> u64 {
    flat(m).iter().fold(0xcbf2_9ce4_8422_2325, |h, x| (h ^ x.to_bits() as u64).wrapping_mul(0x0100_0000_01b3))
}

impl Ranks {
    /// `m` with rank 0's weights on every rank.
    pub fn broadcast_module<M: Module>(&self, m: M) -> M {
        if self.size() == 1 {
            return m;
        }
        let mut v = flat(&m);
        self.broadcast(&mut v);
        with_flat(m, &v)
    }

    /// `grads` (of `m`'s parameters) averaged over the ranks: one reduction of one flat buffer.
    pub fn mean_gradients<M: Module>(&self, m: &M, mut grads: GradientsParams) -> GradientsParams {
        if self.size() == 1 {
            return grads;
        }
        struct Gather<'a>(&'a GradientsParams, Vec<f32>);
        impl ModuleVisitor for Gather<'_> {
            fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
                if let Some(g) = self.0.get::<D>(p.id) {
                    self.1.extend(g.into_data().iter::<f32>());
                }
            }
        }
        struct Scatter<'a>(&'a mut GradientsParams, &'a [f32]);
        impl ModuleVisitor for Scatter<'_> {
            fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
                if let Some(g) = self.0.remove::<D>(p.id) {
                    let shape = g.shape();
                    let (mine, rest) = self.1.split_at(shape.num_elements());
                    self.1 = rest;
                    self.0.register::<D>(p.id, Tensor::from_data(TensorData::new(mine.to_vec(), shape), &g.device()));
                }
            }
        }
        let mut g = Gather(&grads, Vec::new());
        m.visit(&mut g);
        let mut flat = g.1;
        self.mean(&mut flat);
        m.visit(&mut Scatter(&mut grads, &flat));
        grads
    }

    /// `m`'s running statistics (the float tensors that require no gradient: BatchNorm's) averaged
    /// over the ranks, so that a student's ranks, which normalise different batches, stay the same.
    pub fn mean_running_stats<M: Module>(&self, m: M) -> M {
        if self.size() == 1 {
            return m;
        }
        let running = |grad: bool| !grad;
        let mut v = gather(&m, running);
        self.mean(&mut v);
        scatter(m, &v, running)
    }
}

/// Splits `total` environments among the ranks: each its equal share, else an error.
pub fn share(total: usize, ranks: &Ranks) -> Result<usize> {
    let n = ranks.size();
    if !total.is_multiple_of(n) || total < n {
        bail!("{total} environments do not divide among {n} ranks: pass -B as a multiple of {n}");
    }
    Ok(total / n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::networks::ActorCritic;
    use burn::tensor::Device;

    #[test]
    fn flat_weights_go_back_where_they_came_from_and_keep_their_gradients() {
        let dev = Device::flex().autodiff();
        let (a, b) = (ActorCritic::new(3, 2, &[4], &[5], 1.0, &dev), ActorCritic::new(3, 2, &[4], &[5], 1.0, &dev));
        assert_ne!(checksum(&a), checksum(&b), "two random networks");
        let b = with_flat(b, &flat(&a));
        assert_eq!((flat(&b), checksum(&b)), (flat(&a), checksum(&a)));
        // the copy still trains: every parameter receives a gradient
        let x = Tensor::<2>::ones([2, 3], &dev);
        let (mean, std) = b.policy(x.clone());
        let grads = GradientsParams::from_grads((b.value(x).sum() + mean.sum() + std.sum()).backward(), &b);
        assert_eq!(grads.len(), flat_count(&b), "a gradient for every parameter tensor");
    }

    fn flat_count<M: Module>(m: &M) -> usize {
        struct Count(usize);
        impl ModuleVisitor for Count {
            fn visit_float<const D: usize>(&mut self, _: &Param<Tensor<D>>) {
                self.0 += 1;
            }
        }
        let mut c = Count(0);
        m.visit(&mut c);
        c.0
    }

    #[test]
    fn one_rank_changes_nothing_and_shares_out_every_environment() {
        let r = Ranks::default();
        assert_eq!((r.rank(), r.size(), r.is_root()), (0, 1, true));
        let mut v = [1.5f32, -2.0];
        r.mean(&mut v);
        assert_eq!(v, [1.5, -2.0]);
        assert!(r.any(true) && !r.any(false));
        assert!(r.agree(|| unreachable!("one rank has none to compare with")).is_ok());
        assert_eq!(share(2048, &r).unwrap(), 2048);
    }
}
