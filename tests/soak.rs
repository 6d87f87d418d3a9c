//! `grasp-gpu soak`: random and huge actions, the box fixed and free; no non-finite value reaches an
//! observation or a reward.

mod common;

use common::{bin, rejected, stderr};

fn soak(extra: &[&str]) -> serde_json::Value {
    let o = bin().args(["soak", "--envs", "64", "--steps", "60", "--json"]).args(extra).output().unwrap();
    assert!(o.status.success(), "{extra:?}: {}", stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn huge_random_actions_leak_nothing_non_finite() {
    for extra in [&[][..], &["--action-scale", "100"], &["--action-scale", "100", "--free-box"]] {
        let r = soak(extra);
        assert_eq!((r["env_steps"].as_u64(), r["nonfinite_values"].as_i64()), (Some(64 * 60), Some(0)), "{extra:?}: {r}");
        assert!(
            r["nonfinite_resets"].is_u64() && r["rss_end_mib"].as_f64().unwrap() > 0.0 && r["gpu_end_mib"].as_f64().unwrap() > 0.0,
            "{r}"
        );
        assert_eq!(r["box_free"].as_bool(), Some(extra.contains(&"--free-box")));
    }
}

#[test]
fn bad_soak_arguments_exit_2() {
    for (args, says) in
        [(&["--envs", "0"][..], "--envs"), (&["--action-scale", "nan"], "--action-scale"), (&["--action-scale=-1"], "--action-scale")]
    {
        let o = bin().arg("soak").args(args).output().unwrap();
        rejected(&o, &format!("{args:?}"), says);
    }
}
