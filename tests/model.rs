//! Loading the robot: the shipped URDF's structure, and a clear error for every kind of bad input.

mod common;

use grasp_gpu::config::Config;
use grasp_gpu::layout::model::{JNT_FIXED, JNT_HINGE, JNT_SLIDE};
use grasp_gpu::model::Model;

#[test]
fn shipped_urdf_is_the_panda_tree() {
    let m = common::model();
    let names: Vec<&str> = m.desc.bodies.iter().map(|b| b.name.as_str()).collect();
    assert_eq!(names, ["link0", "link1", "link2", "link3", "link4", "link5", "link6", "link7", "hand", "left_finger", "right_finger"]);
    assert_eq!((m.nq, m.nv), (9, 9));
    let types: Vec<u32> = m.bodies.iter().map(|b| b.jnt_type).collect();
    assert_eq!(
        types,
        [JNT_FIXED, JNT_HINGE, JNT_HINGE, JNT_HINGE, JNT_HINGE, JNT_HINGE, JNT_HINGE, JNT_HINGE, JNT_FIXED, JNT_SLIDE, JNT_SLIDE]
    );
    for (i, b) in m.bodies.iter().enumerate().skip(1) {
        assert!((b.parent as usize) < i, "parent after child at {i}");
    }
    assert_eq!((m.hand, m.left_finger, m.right_finger), (8, 9, 10));
    // published numbers: link1 mass, joint4 range, finger travel, armature/damping from the config
    assert!((m.bodies[1].com_mass[3] - 4.970684).abs() < 1e-6);
    assert_eq!(m.dofs[3].range, [-3.0718, -0.0698]);
    assert_eq!(m.dofs[7].range, [0.0, 0.04]);
    assert!(m.dofs.iter().all(|d| d.armature == 0.1 && d.damping == 1.0));
    assert_eq!((m.dofs[0].kp, m.dofs[4].kv, m.dofs[8].force_limit), (4500.0, 200.0, 100.0));
    assert!(m.geoms.iter().any(|g| g.body == m.left_finger as u32), "finger pads");
}

fn load_text(name: &str, urdf: &str) -> String {
    let path = std::env::temp_dir().join(format!("grasp-gpu-model-{}-{name}.urdf", std::process::id()));
    std::fs::write(&path, urdf).unwrap();
    let mut cfg = Config::default();
    cfg.robot.urdf = Some(path);
    format!("{:#}", Model::load(&cfg).unwrap_err())
}

fn shipped() -> String {
    grasp_gpu::config::BUILT_IN_URDF.to_string()
}

#[test]
fn missing_file_names_the_path() {
    let mut cfg = Config::default();
    cfg.robot.urdf = Some("/nonexistent/robot.urdf".into());
    let e = format!("{:#}", Model::load(&cfg).unwrap_err());
    assert!(e.contains("/nonexistent/robot.urdf"), "{e}");
}

#[test]
fn malformed_urdf_names_the_file() {
    let e = load_text("malformed", "<robot name=\"x\"><link name=\"a\">");
    assert!(e.contains("malformed URDF") && e.contains("malformed.urdf"), "{e}");
}

#[test]
fn unsupported_joint_type_names_the_joint() {
    let e = load_text("floating", &shipped().replacen("name=\"joint3\" type=\"revolute\"", "name=\"joint3\" type=\"floating\"", 1));
    assert!(e.contains("joint3") && e.contains("Floating") && e.contains("floating.urdf"), "{e}");
}

#[test]
fn missing_task_link_names_the_link() {
    let e = load_text("nohand", &shipped().replace("\"hand\"", "\"palm\""));
    assert!(e.contains("link 'hand'") && e.contains("robot.hand"), "{e}");
}

#[test]
fn mesh_geometry_names_the_link() {
    let e = load_text("mesh", &shipped().replacen("<box size=\"0.05 0.2 0.06\"/>", "<mesh filename=\"hand.stl\"/>", 1));
    assert!(e.contains("link 'hand'") && e.contains("hand.stl"), "{e}");
}
