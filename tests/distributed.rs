//! Data-parallel training over MPI (`--features mpi`, docs/distributed.md), under `mpiexec -n 2`
//! of MPICH or Open MPI: short trainings of both stages, an update shared by two ranks against one
//! rank's on the whole rollout, and a rank killed mid-run. The two-rank update runs this test binary
//! itself under mpiexec (RANKED set): each process is then one rank.

mod common;

use burn::module::Module;
use burn::tensor::{Device, Distribution, Tensor};
use common::{bin, stderr, tmp};
use grasp_gpu::config::PpoConfig;
use grasp_gpu::rl::algorithms::Ppo;
use grasp_gpu::rl::distributed::{Ranks, checksum, flat};
use grasp_gpu::rl::storage::Rollout;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Set in the processes mpiexec starts from this binary.
const RANKED: &str = "GRASP_GPU_TEST_RANKED";

/// `mpiexec -n 2 PROGRAM`, for MPICH's launcher or Open MPI's (which refuses root without a flag).
fn mpiexec(program: &Path) -> Command {
    let version =
        Command::new("mpiexec").arg("--version").output().expect("mpiexec (MPICH or Open MPI) is installed: scripts/test installs MPICH");
    let mut c = Command::new("mpiexec");
    if String::from_utf8_lossy(&version.stdout).contains("Open MPI") {
        c.args(["--allow-run-as-root", "--oversubscribe"]);
    }
    c.args(["-n", "2"]).arg(program);
    c.env_remove("DISPLAY").env_remove("WAYLAND_DISPLAY");
    c
}

fn grasp_gpu() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_grasp-gpu"))
}

fn ok(o: &Output, what: &str) {
    assert!(o.status.success(), "{what}: {}\n{}", String::from_utf8_lossy(&o.stdout), stderr(o));
}

#[test]
fn two_ranks_train_both_stages_and_keep_one_set_of_weights() {
    let logs = tmp("distributed", "stages");
    let cfg = logs.with_extension("toml");
    std::fs::write(&cfg, "[ppo]\nsteps_per_env = 4\nactor_hidden = [16]\ncritic_hidden = [16]\n[bc]\nsteps_per_env = 4\nbuffer_steps = 4\nmini_batches = 2\nepochs = 1\nconv_channels = [4, 4, 4]\nfusion = 32\n").unwrap();
    // every checkpoint is written after the ranks' weights (their checksums) agree; they differ = an error
    for (stage, envs) in [("rl", "64"), ("bc", "8")] {
        let o = mpiexec(grasp_gpu())
            .args(["train", "--stage", stage, "-B", envs, "--max-iterations", "2", "--save-interval", "1", "-c"])
            .arg(&cfg)
            .arg("--logs")
            .arg(&logs)
            .output()
            .unwrap();
        ok(&o, stage);
        let err = stderr(&o);
        assert!(err.contains(&format!("{envs} envs ({} on each of 2 ranks)", envs.parse::<usize>().unwrap() / 2)), "{err}");
        let out = String::from_utf8_lossy(&o.stdout);
        assert_eq!(out.lines().filter(|l| l.starts_with("2/2 |")).count(), 1, "rank 0 alone reports: {out}");
    }
    let names = |d: &str| -> Vec<String> {
        let mut v: Vec<String> =
            std::fs::read_dir(logs.join(d)).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        v.sort();
        v
    };
    let rl = names("grasp_rl");
    assert_eq!(rl.iter().filter(|n| n.ends_with(".ckpt")).count(), 2, "{rl:?}");
    assert_eq!(rl.iter().filter(|n| n.starts_with("events.out")).count(), 1, "one event file, rank 0's: {rl:?}");
    let bc = names("grasp_bc");
    assert!(bc.contains(&"checkpoint_2.ckpt".to_string()) && bc.contains(&"buffer.bin".to_string()), "{bc:?}");
    // the student continues under the ranks (every rank loads the checkpoint)
    let o = mpiexec(grasp_gpu())
        .args(["train", "--stage", "bc", "-B", "8", "--max-iterations", "3", "--resume", "-c"])
        .arg(&cfg)
        .arg("--logs")
        .arg(&logs)
        .output()
        .unwrap();
    ok(&o, "bc --resume");
    assert!(names("grasp_bc").contains(&"checkpoint_3.ckpt".to_string()));
}

/// A rollout of `envs` environments over 6 steps, the same on every rank (seeded), and the PPO
/// that collected it.
fn rollout(envs: usize) -> (Ppo, Rollout, Tensor<1>) {
    let nn = Device::flex();
    nn.seed(5);
    let cfg = PpoConfig { actor_hidden: vec![32, 32], critic_hidden: vec![32, 32], epochs: 3, mini_batches: 1, ..PpoConfig::default() };
    let ppo = Ppo::new(&cfg, 14, 6, &nn, 5);
    let (mut r, policy) = (Rollout::default(), ppo.model.valid());
    let random = |shape: [usize; 2]| Tensor::<2>::random(shape, Distribution::Uniform(-1.0, 1.0), &nn);
    for step in 0..6 {
        let obs = random([envs, 14]);
        let act = ppo.act(&policy, obs.clone());
        r.rewards.push(random([envs, 1]).squeeze_dim(1));
        // some episodes end on some steps
        r.dones.push(random([envs, 1]).squeeze_dim::<1>(1).greater_elem(0.6 - 0.1 * step as f32).float());
        r.obs.push(obs);
        r.actions.push(act.actions);
        r.log_probs.push(act.log_prob);
        r.values.push(act.value);
        r.means.push(act.mean);
    }
    let last = policy.value(random([envs, 14]));
    (ppo, r, last)
}

/// Environments `from..from + n` of a rollout.
fn part(r: &Rollout, from: usize, n: usize) -> Rollout {
    let two = |v: &[Tensor<2>]| v.iter().map(|t| t.clone().narrow(0, from, n)).collect();
    let one = |v: &[Tensor<1>]| v.iter().map(|t| t.clone().narrow(0, from, n)).collect();
    Rollout {
        obs: two(&r.obs),
        actions: two(&r.actions),
        log_probs: one(&r.log_probs),
        values: one(&r.values),
        means: two(&r.means),
        rewards: one(&r.rewards),
        dones: one(&r.dones),
    }
}

#[test]
fn a_two_rank_update_on_halves_of_a_rollout_equals_one_rank_on_the_whole() {
    if std::env::var(RANKED).is_err() {
        let me = std::env::current_exe().unwrap();
        let o = mpiexec(&me)
            .args([
                "--exact",
                "a_two_rank_update_on_halves_of_a_rollout_equals_one_rank_on_the_whole",
                "--nocapture",
                "--test-threads",
                "1",
            ])
            .env(RANKED, "1")
            .output()
            .unwrap();
        ok(&o, "the two ranks");
        let out = String::from_utf8_lossy(&o.stdout);
        assert_eq!(out.matches("1 passed").count(), 2, "both ranks ran the check: {out}");
        return;
    }
    // one of the two ranks
    let ranks = Ranks::init(60.0).unwrap();
    assert_eq!(ranks.size(), 2);
    let envs = 64;
    let (mut whole, r, last) = rollout(envs);
    let (mut shared, _, _) = rollout(envs);
    assert_eq!(flat(&whole.model), flat(&shared.model), "both start from the same weights");
    whole.update(&r, last.clone());
    shared.ranks = ranks.clone();
    let (from, n) = (ranks.rank() * envs / 2, envs / 2);
    shared.update(&part(&r, from, n), last.narrow(0, from, n));
    let (a, b) = (flat(&whole.model), flat(&shared.model));
    let diff = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
    assert!(diff < 1e-5, "rank {}: the shared update is {diff} from one rank's on the whole rollout", ranks.rank());
    assert!(a != flat(&rollout(envs).0.model), "the update changed the weights");
    assert!((whole.lr - shared.lr).abs() < 1e-12, "the same learning rate: {} and {}", whole.lr, shared.lr);
    // bit-identical on both ranks, and a rank's checksum that differs is caught on both
    ranks.agree(|| checksum(&shared.model)).unwrap();
    assert!(ranks.agree(|| ranks.rank() as u64).is_err());
}

/// The processes whose parent is `pid`.
fn children(pid: u32) -> Vec<u32> {
    std::fs::read_dir("/proc")
        .unwrap()
        .filter_map(|e| {
            let p: u32 = e.ok()?.file_name().to_str()?.parse().ok()?;
            let stat = std::fs::read_to_string(format!("/proc/{p}/stat")).ok()?;
            // pid (comm) state ppid ...: the command may hold spaces, so after the last ')'
            let ppid: u32 = stat.rsplit_once(')')?.1.split_whitespace().nth(1)?.parse().ok()?;
            (ppid == pid).then_some(p)
        })
        .collect()
}

/// The rank (PMI_RANK, or Open MPI's OMPI_COMM_WORLD_RANK) of process `pid`, if it is one.
fn rank_of(pid: u32) -> Option<usize> {
    let env = std::fs::read(format!("/proc/{pid}/environ")).ok()?;
    env.split(|&b| b == 0).find_map(|kv| {
        let kv = String::from_utf8_lossy(kv);
        let (k, v) = kv.split_once('=')?;
        (k == "PMI_RANK" || k == "OMPI_COMM_WORLD_RANK").then(|| v.parse().ok())?
    })
}

/// A teacher's training under two ranks, `--rank-timeout 60` (the first iteration, which compiles the shaders, may keep one rank waiting for the other), once it has written two checkpoints:
/// the job, rank 1's process id, the log folder.
fn running_job(name: &str) -> (std::process::Child, u32, std::path::PathBuf) {
    let logs = tmp("distributed", name);
    let cfg = logs.with_extension("toml");
    std::fs::write(&cfg, "[ppo]\nsteps_per_env = 4\nactor_hidden = [16]\ncritic_hidden = [16]\n").unwrap();
    let mut job = mpiexec(grasp_gpu())
        .args(["train", "--stage", "rl", "-B", "64", "--max-iterations", "100000", "--save-interval", "1", "--rank-timeout", "60", "-c"])
        .arg(&cfg)
        .arg("--logs")
        .arg(&logs)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let dir = logs.join("grasp_rl");
    let t0 = Instant::now();
    while grasp_gpu::rl::checkpoint::list(&dir, grasp_gpu::rl::checkpoint::TEACHER).len() < 2 {
        assert!(t0.elapsed() < Duration::from_secs(600), "no checkpoint after 10 minutes");
        assert!(job.try_wait().unwrap().is_none(), "the job ended before anything was done to it");
        std::thread::sleep(Duration::from_millis(200));
    }
    // the ranks: mpiexec's grandchildren (through MPICH's proxy) or children (Open MPI's)
    let procs: Vec<u32> = children(job.id()).into_iter().flat_map(|p| [vec![p], children(p)].concat()).collect();
    let rank1 = procs.iter().copied().find(|&p| rank_of(p) == Some(1)).expect("rank 1's process");
    (job, rank1, dir)
}

/// Waits for the job: its status, how long it took, its stderr.
fn ended(mut job: std::process::Child) -> (std::process::ExitStatus, Duration, String) {
    let t0 = Instant::now();
    let status = job.wait().unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(job.stderr.as_mut().unwrap(), &mut err).unwrap();
    (status, t0.elapsed(), err)
}

/// The newest checkpoint in `dir` is whole: it loads (export reads it).
fn newest_loads(dir: &Path) {
    let (_, newest) = grasp_gpu::rl::checkpoint::list(dir, grasp_gpu::rl::checkpoint::TEACHER).pop().unwrap();
    let onnx = dir.join("teacher.onnx");
    let o = bin().args(["export", "--stage", "rl", "--checkpoint"]).arg(&newest).arg("--output").arg(&onnx).output().unwrap();
    ok(&o, "export of the newest checkpoint");
}

#[test]
fn a_killed_or_hung_rank_ends_the_run_in_bounded_time_ctrl_c_stops_it_and_the_last_checkpoint_loads() {
    // killed: the launcher sees the process die and ends the others
    let (job, rank1, dir) = running_job("killed");
    Command::new("kill").args(["-9", &rank1.to_string()]).status().unwrap();
    let (status, waited, err) = ended(job);
    assert!(!status.success() && waited < Duration::from_secs(60), "after {waited:?} ({status}): {err}");
    newest_loads(&dir);
    // hung (stopped): no launcher can tell; rank 0 gives up after --rank-timeout, with one line
    let (job, rank1, dir) = running_job("hung");
    Command::new("kill").args(["-STOP", &rank1.to_string()]).status().unwrap();
    let (status, waited, err) = ended(job);
    let _ = Command::new("kill").args(["-9", &rank1.to_string()]).stderr(Stdio::null()).status(); // where the launcher has not
    assert!(!status.success() && waited < Duration::from_secs(150), "after {waited:?} ({status}): {err}");
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert!(lines.len() == 1 && lines[0].contains("rank 0 of 2") && lines[0].contains("did not answer for 60 s"), "{err}");
    newest_loads(&dir);
    // Ctrl-C (mpiexec passes it on to every rank): they stop at one iteration, saved, exit 0
    let (job, _, dir) = running_job("interrupted");
    Command::new("kill").args(["-INT", &job.id().to_string()]).status().unwrap();
    let (status, _, err) = ended(job);
    assert!(status.success() && err.contains("interrupt"), "{status}: {err}");
    newest_loads(&dir);
}
