//! Shared helpers of the integration tests: random structures, the oracle
//! comparison, and the robots of `example-robot-data`.
#![allow(dead_code)]

pub mod mcap_log;

use dpik::nalgebra::{Rotation3, Translation3};
use dpik::oracle;
use dpik::prelude::*;
use std::path::PathBuf;

/// A pose task on each of `links`.
pub fn pose_specs(links: &[&str]) -> Vec<TaskSpec> {
    links
        .iter()
        .map(|l| TaskSpec::new(*l, Task::of(TaskKind::Pose)))
        .collect()
}

/// `‖a − b‖ / max(‖b‖, floor)`.
pub fn rel(a: &[f64], b: &[f64], floor: f64) -> f64 {
    let d: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt();
    let n: f64 = b.iter().map(|y| y * y).sum::<f64>().sqrt();
    d / n.max(floor)
}

/// One velocity tick by the DP and by the oracle at `q`: (relative q̇ error,
/// relative cost error, DP γ, oracle cost).
pub fn compare(s: &Structure, q: &[f64], tasks: &[TaskSpec], mu: &[f64]) -> (f64, f64, f64, f64) {
    let mut exec =
        Sequential::new(s, tasks, &Damping::PerJoint(mu.to_vec())).expect("executor builds");
    exec.set_positions(q).expect("positions");
    let gamma = exec.tick(0.0).expect("tick").gamma;
    let dp = exec.velocities();
    let sol = oracle::solve(s, q, tasks, mu).expect("oracle");
    // Relative, against at least 1e-3 rad/s: where the optimum is to stay still
    // (a task no joint can move), agreement to 1e-12 rad/s absolute.
    let e_q = rel(&dp, sol.qdot.as_slice(), 1e-3);
    let e_c = (gamma - sol.cost).abs() / sol.cost.abs().max(1e-300);
    (e_q, e_c, gamma, sol.cost)
}

/// Where `scripts/test` put the robots of `example-robot-data`.
pub fn robots_dir() -> PathBuf {
    if let Ok(d) = std::env::var("DPIK_ROBOTS") {
        return PathBuf::from(d);
    }
    // The venv that scripts/test makes: .venv/lib/python3.*/site-packages/…
    let lib = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".venv/lib");
    std::fs::read_dir(&lib)
        .into_iter()
        .flatten()
        .flatten()
        .map(|py| {
            py.path()
                .join("site-packages/cmeel.prefix/share/example-robot-data/robots")
        })
        .find(|p| p.exists())
        .unwrap_or_else(|| lib.join("(run scripts/test to install example-robot-data)"))
}

/// A URDF of `example-robot-data` by its path under `robots/`. Panics with a
/// clear message if the test data is missing: the test command installs it.
pub fn robot(rel_path: &str) -> Structure {
    let path = robots_dir().join(rel_path);
    assert!(
        path.exists(),
        "missing {}: run scripts/test, which installs example-robot-data",
        path.display()
    );
    Structure::from_urdf_file(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// A URDF chain of `n` joints with random axes and offsets, from `seed`.
pub fn chain_urdf(n: usize, seed: u64) -> String {
    let mut rng = Lcg(seed);
    let mut s = String::from("<robot name=\"chain\"><link name=\"l0\"/>");
    for i in 0..n {
        s += &format!("<link name=\"l{}\"/>", i + 1);
        s += &joint_xml(
            &mut rng,
            &format!("j{i}"),
            &format!("l{i}"),
            &format!("l{}", i + 1),
            i % 7 == 6,
        );
    }
    s + "</robot>"
}

fn joint_xml(rng: &mut Lcg, name: &str, parent: &str, child: &str, prismatic: bool) -> String {
    let kind = if prismatic {
        "prismatic"
    } else if rng.next() < 0.5 {
        "revolute"
    } else {
        "continuous"
    };
    let axis = [rng.sym(), rng.sym(), rng.sym()];
    let xyz = [rng.sym() * 0.3, rng.sym() * 0.3, rng.next() * 0.3];
    let rpy = [rng.sym(), rng.sym(), rng.sym()];
    format!(
        "<joint name=\"{name}\" type=\"{kind}\"><parent link=\"{parent}\"/><child link=\"{child}\"/>\
         <origin xyz=\"{} {} {}\" rpy=\"{} {} {}\"/><axis xyz=\"{} {} {}\"/>\
         <limit lower=\"-3\" upper=\"3\" velocity=\"2\" effort=\"1\"/></joint>",
        xyz[0], xyz[1], xyz[2], rpy[0], rpy[1], rpy[2], axis[0], axis[1], axis[2] + 0.1
    )
}

/// A random tree of `n` joints (each joint's parent a random earlier link),
/// with a fixed joint here and there; returns the URDF and its link names.
pub fn tree_urdf(n: usize, seed: u64) -> (String, Vec<String>) {
    let mut rng = Lcg(seed);
    let mut links = vec!["l0".to_string()];
    let mut s = String::from("<robot name=\"tree\"><link name=\"l0\"/>");
    for i in 0..n {
        let parent = links[(rng.next() * links.len() as f64) as usize % links.len()].clone();
        let child = format!("l{}", i + 1);
        s += &format!("<link name=\"{child}\"/>");
        if rng.next() < 0.1 {
            s += &format!(
                "<joint name=\"f{i}\" type=\"fixed\"><parent link=\"{parent}\"/><child link=\"{child}\"/>\
                 <origin xyz=\"0.1 0 0.05\" rpy=\"0.2 0 0\"/></joint>"
            );
        } else {
            let prismatic = rng.next() < 0.1;
            s += &joint_xml(&mut rng, &format!("j{i}"), &parent, &child, prismatic);
        }
        links.push(child);
    }
    (s + "</robot>", links)
}

/// A small deterministic generator for the fixtures (tests draw their own
/// randomness through proptest).
pub struct Lcg(pub u64);
impl Lcg {
    pub fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn sym(&mut self) -> f64 {
        2.0 * self.next() - 1.0
    }
}

/// Every file under `dir` (recursively) whose name ends `.ext`, appended.
pub fn files_under(dir: &std::path::Path, ext: &str, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = e.path();
        if p.is_dir() {
            files_under(&p, ext, out);
        } else if p.extension().is_some_and(|x| x == ext) {
            out.push(p);
        }
    }
}

/// The program that runs a worker process in these tests: the `dpik` binary
/// cargo built for them, with its `worker` command.
pub fn worker_program() -> Vec<std::ffi::OsString> {
    // Only the program's tests (crates/dpik-cli) have it: the others never
    // start a worker process.
    let Some(program) = option_env!("CARGO_BIN_EXE_dpik") else {
        panic!("a test that runs worker processes belongs to the program's package");
    };
    vec![program.into(), "worker".into()]
}

/// Pose tasks toward the tasks' poses at another configuration, so that the
/// closed loop moves every joint for many ticks.
pub fn pose_tasks(s: &Structure, links: &[&str], seed: u64) -> (Vec<TaskSpec>, Vec<Reference>) {
    let mut rng = Lcg(seed);
    let goal: Vec<f64> = s.neutral().iter().map(|x| x + 0.4 * rng.sym()).collect();
    let tasks = pose_specs(links);
    let refs = links
        .iter()
        .map(|l| Reference::Pose {
            target: s.link_pose(&goal, l).unwrap(),
            feedforward: Twist::zeros(),
            gains: Gains::uniform(20.0).unwrap(),
        })
        .collect();
    (tasks, refs)
}

/// `ticks` closed-loop ticks on the runtime and on the sequential executor, in
/// lockstep: q̇, q and γ equal to the bit, every tick.
pub fn lockstep(
    s: &Structure,
    tasks: &[TaskSpec],
    refs: &[Reference],
    ticks: u64,
    options: Options,
) {
    let mut rng = Lcg(s.dof() as u64);
    let q0: Vec<f64> = s.neutral().iter().map(|x| x + 0.2 * rng.sym()).collect();
    lockstep_from(s, tasks, refs, &q0, ticks, options);
}

/// [`lockstep`] from `q0`; returns the sequential executor.
pub fn lockstep_from(
    s: &Structure,
    tasks: &[TaskSpec],
    refs: &[Reference],
    q0: &[f64],
    ticks: u64,
    options: Options,
) -> Sequential {
    lockstep_damped(s, tasks, refs, q0, ticks, options, &Damping::Uniform(1e-3))
}

/// [`lockstep_from`] with `damping`.
pub fn lockstep_damped(
    s: &Structure,
    tasks: &[TaskSpec],
    refs: &[Reference],
    q0: &[f64],
    ticks: u64,
    options: Options,
    damping: &Damping,
) -> Sequential {
    let damping = damping.clone();
    let mut seq = Sequential::new(s, tasks, &damping).unwrap();
    let route = format!("{} over {}", options.placement, options.transport);
    let mut rt = Runtime::new(s, tasks, &damping, options).unwrap();
    seq.set_positions(q0).unwrap();
    rt.set_positions(q0).unwrap();
    for (i, r) in refs.iter().enumerate() {
        seq.set_reference(i, *r).unwrap();
        rt.set_reference(i, *r).unwrap();
    }
    let mut moved = 0.0f64;
    for k in 0..ticks {
        let report = seq.tick(1e-3).unwrap();
        let (gamma, gammas) = (report.gamma, report.gammas.clone());
        let near = report.near_singular.clone();
        rt.tick(1e-3).unwrap();
        let (a, b) = (seq.velocities(), rt.velocities());
        let same = a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
        assert!(same, "{route}, {} joints, tick {k}: q̇ differs", s.dof());
        assert_eq!(gamma.to_bits(), rt.gamma().to_bits(), "{route} tick {k}: γ");
        let bits = |g: &[f64]| g.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&gammas), bits(rt.gammas()), "{route} tick {k}: γ_k");
        assert_eq!(near, rt.near_singular(), "{route} tick {k}: near-singular");
        moved = moved.max(a.iter().fold(0.0, |m: f64, x| m.max(x.abs())));
    }
    let q: Vec<u64> = seq.positions().iter().map(|x| x.to_bits()).collect();
    assert_eq!(
        q,
        rt.positions()
            .iter()
            .map(|x| x.to_bits())
            .collect::<Vec<_>>()
    );
    assert!(moved > 1e-3, "the test moved nothing");
    let stats = rt.stats();
    assert_eq!(stats.ticks, ticks);
    // Constant-size traffic: per up pass one up per PCU but the root (on a
    // relative task's coupled path, the coupled one), per down pass one
    // down per port, and on the coupled paths the coupled messages the
    // sequential executor counts; the passes of the last tick, its sweeps'
    // (ALGORITHM.md §12) included.
    let net = rt.network();
    let passes = seq.report().passes;
    let counts = stats.messages_per_pcu.iter().zip(&stats.coupled_per_pcu);
    for (i, (node, (&(up, down), &(cu, cd)))) in net.nodes.iter().zip(counts).enumerate() {
        let ups = (passes.cost + passes.reduce) as usize;
        assert_eq!(
            (up as usize, (down - cd) as usize),
            (
                usize::from(node.parent.is_some()) * ups,
                node.children.len() * (passes.down + passes.decide) as usize
            ),
            "{route}: PCU {}",
            node.name
        );
        let coupled = seq.report().traffic[i].coupled_messages;
        assert_eq!(
            cu + cd,
            coupled,
            "{route}: coupled messages of {}",
            node.name
        );
    }
    rt.close().unwrap();
    seq
}

/// One test of a binary at a time: each starts many threads or processes,
/// and a fault test on 2 cores cannot tell a dead neighbour from one starved
/// by another test's runtime.
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// A random tree of exactly `pcus` PCUs (the first of the seeds that makes
/// one), and its links.
pub fn tree_of(pcus: usize) -> (Structure, Vec<String>) {
    (0..100u64)
        .flat_map(|seed| (pcus / 2..pcus).map(move |n| (n, seed)))
        .map(|(n, seed)| {
            let (xml, links) = tree_urdf(n, seed);
            (Structure::from_urdf_str(&xml).unwrap(), links)
        })
        .find(|(s, _)| s.network().nodes.len() == pcus)
        .unwrap_or_else(|| panic!("a tree of {pcus} PCUs"))
}

/// Worker `worker` of `rt`, lost by `signal` to process `pid` after 20 closed-loop
/// ticks toward `refs`: the next tick fails within about twice the deadline
/// (`slack` more) with the lost worker named — where it ran contains
/// `at`, what happened contains `state`, its first silent PCU is one of the
/// network's — and every joint commands zero velocity.
#[allow(clippy::too_many_arguments)]
pub fn lose_worker(
    rt: &mut Runtime,
    refs: &[Reference],
    worker: usize,
    pid: i32,
    signal: i32,
    (at, state): (&str, &str),
    deadline: std::time::Duration,
    slack: std::time::Duration,
) {
    for (i, r) in refs.iter().enumerate() {
        rt.set_reference(i, *r).unwrap();
    }
    rt.run(20, 1e-3).unwrap();
    assert!(rt.velocities().iter().any(|&v| v != 0.0));
    // SAFETY: kill with a pid the test spawned.
    unsafe { libc::kill(pid, signal) };
    let t0 = std::time::Instant::now();
    let e = rt.tick(1e-3).unwrap_err();
    let took = t0.elapsed();
    match &e {
        dpik::Error::WorkerLost {
            worker: lost,
            at: where_,
            state: what,
            pcu,
            ..
        } => {
            assert_eq!(*lost, worker, "{e}");
            assert!(where_.contains(at), "{e}");
            assert!(what.contains(state), "{e}");
            assert!(rt.network().nodes.iter().any(|n| &n.name == pcu), "{e}");
        }
        other => panic!("expected the lost worker, got {other}"),
    }
    assert!(took < 2 * deadline + slack, "took {took:?}");
    assert!(rt.velocities().iter().all(|&v| v == 0.0));
    assert!(matches!(rt.tick(1e-3), Err(dpik::Error::Faulted { .. })));
}

/// A random task of a random kind on `link` (relative to `other` if given):
/// pose, position, orientation or a random `H` (sometimes rank-deficient),
/// a random tool, weights and velocity target.
pub fn random_task(link: &str, other: Option<&str>, rng: &mut Lcg) -> TaskSpec {
    let selection = match (rng.next() * 4.0) as usize {
        0 => Selection::of(TaskKind::Pose),
        1 => Selection::of(TaskKind::Position),
        2 => Selection::of(TaskKind::Orientation),
        _ => {
            let m = 1 + (rng.next() * 6.0) as usize % 6;
            let mut rows: Vec<[f64; 6]> =
                (0..m).map(|_| std::array::from_fn(|_| rng.sym())).collect();
            if m >= 2 && rng.next() < 0.5 {
                rows[m - 1] = rows[0].map(|x| 2.0 * x);
            }
            Selection::new(&rows).unwrap()
        }
    };
    let tool = Pose::from_parts(
        Translation3::new(rng.sym() * 0.2, rng.sym() * 0.2, rng.sym() * 0.2),
        Rotation3::from_euler_angles(rng.sym(), rng.sym(), rng.sym()),
    );
    let m = selection.rows();
    let weights: Vec<f64> = (0..m).map(|_| 0.1 + 3.0 * rng.next()).collect();
    let mut task = Task::new(selection, tool)
        .unwrap()
        .with_weights(&weights)
        .unwrap();
    let theta: Vec<f64> = (0..m).map(|_| rng.sym()).collect();
    task.set_velocity(&theta).unwrap();
    match other {
        Some(b) => TaskSpec::relative(link, b, task),
        None => TaskSpec::new(link, task),
    }
}
