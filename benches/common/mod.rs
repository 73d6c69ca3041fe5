//! Fixtures shared by the benches: a regular chain, and the robots of
//! `example-robot-data`.

use dpik::prelude::*;

/// A chain of `n` revolute joints, axes z, y, x in turn, 10 cm apart.
pub fn chain(n: usize) -> Structure {
    Structure::from_urdf_str(&chain_urdf(n)).expect("the chain loads")
}

/// The URDF of [`chain`].
#[allow(dead_code)] // not every bench writes it out
pub fn chain_urdf(n: usize) -> String {
    let mut s = String::from("<robot name=\"chain\"><link name=\"l0\"/>");
    for i in 0..n {
        let axis = ["0 0 1", "0 1 0", "1 0 0"][i % 3];
        s += &format!(
            "<link name=\"l{}\"/><joint name=\"j{i}\" type=\"revolute\"><parent link=\"l{i}\"/><child link=\"l{}\"/>\
             <origin xyz=\"0 0 0.1\" rpy=\"0.1 0 0.2\"/><axis xyz=\"{axis}\"/><limit lower=\"-3\" upper=\"3\" velocity=\"2\" effort=\"1\"/></joint>",
            i + 1,
            i + 1
        );
    }
    s + "</robot>"
}

/// A robot of `example-robot-data` by its path under `robots/`.
pub fn robot(path: &str) -> Structure {
    Structure::from_urdf_file(robot_path(path)).unwrap_or_else(|e| panic!("{e}"))
}

/// The file of a robot of `example-robot-data` by its path under `robots/`.
pub fn robot_path(path: &str) -> std::path::PathBuf {
    let dir: std::path::PathBuf = std::env::var("DPIK_ROBOTS")
        .expect("set DPIK_ROBOTS (scripts/bench does)")
        .into();
    dir.join(path)
}

/// Pose tasks on `links`.
pub fn pose(links: &[&str]) -> Vec<TaskSpec> {
    links
        .iter()
        .map(|l| TaskSpec::new(*l, Task::of(TaskKind::Pose)))
        .collect()
}
