//! The distributed tick equals the centralized closed form (ALGORITHM.md §7):
//! property tests on random chains and trees with random tasks.

mod common;
use common::*;
use dpik::nalgebra::{DMatrix, DVector, Rotation3, Translation3, Vector3, Vector6};
use dpik::prelude::*;
use dpik::Form;
use proptest::prelude::*;

/// Random tasks on random links: pose, position, orientation, or a random
/// selection of 1–6 rows (sometimes with a repeated row: rank-deficient H),
/// random tool offsets, per-row weights and targets.
fn random_tasks(links: &[String], count: usize, rng: &mut Lcg) -> Vec<TaskSpec> {
    (0..count)
        .map(|_| {
            let link = links[(rng.next() * links.len() as f64) as usize % links.len()].clone();
            random_task(&link, None, rng)
        })
        .collect()
}

fn random_q(s: &Structure, rng: &mut Lcg) -> Vec<f64> {
    (0..s.dof()).map(|_| 2.5 * rng.sym()).collect()
}

/// μ_i log-uniform in [1e-6, 1].
fn random_mu(n: usize, rng: &mut Lcg) -> Vec<f64> {
    (0..n).map(|_| 10f64.powf(-6.0 * rng.next())).collect()
}

/// The cost of not moving at all, ‖W^½ θ̄‖²: the scale of every cost.
fn still_cost(tasks: &[TaskSpec]) -> f64 {
    tasks
        .iter()
        .map(|t| {
            let theta = t.task.desired(&Pose::identity());
            t.task
                .weights()
                .iter()
                .zip(theta.iter())
                .map(|(w, x)| w * x * x)
                .sum::<f64>()
        })
        .sum()
}

fn check_damped(
    s: &Structure,
    links: &[String],
    tasks: usize,
    rng: &mut Lcg,
) -> Result<(), TestCaseError> {
    let tasks = random_tasks(links, tasks, rng);
    let q = random_q(s, rng);
    let mu = random_mu(s.dof(), rng);
    let (e_q, e_c, gamma, cost) = compare(s, &q, &tasks, &mu);
    // 1e-9 relative, or the floor that the problem's own conditioning puts
    // under any double-precision solver where that is higher: with a
    // rank-deficient H and μ_min = 1e-6 the normal matrix's condition number
    // κ = σ_max²/μ_min reaches 1e10, and backward-stable solvers agree to κ·ε.
    let kappa = normal_condition(s, &q, &tasks, &mu);
    let tol = 1e-9f64.max(10.0 * kappa * f64::EPSILON);
    prop_assert!(e_q < tol, "q̇ differs from the oracle by {e_q:e} relative, tolerance {tol:e} (κ = {kappa:e}, {} joints)", s.dof());
    // γ is formed by subtraction from θ̄ᵀWθ̄ (ALGORITHM.md §3): 1e-9 relative,
    // plus the rounding of that starting value where the optimum is tiny.
    let tol_c = 1e-9 * cost + 1e-12 * still_cost(&tasks);
    prop_assert!(
        (gamma - cost).abs() <= tol_c,
        "γ = {gamma} but the oracle's cost is {cost} ({e_c:e} relative, tolerance {tol_c:e})"
    );
    Ok(())
}

/// Condition number of the damped normal matrix `JᵀWJ + diag μ`.
fn normal_condition(s: &Structure, q: &[f64], tasks: &[TaskSpec], mu: &[f64]) -> f64 {
    let sol = dpik::oracle::solve(s, q, tasks, mu).unwrap();
    let j = &sol.jacobian;
    let mut n = j.transpose() * j;
    for (i, m) in mu.iter().enumerate() {
        n[(i, i)] += m;
    }
    let ev = n.symmetric_eigenvalues();
    ev.max() / ev.min()
}

/// The singular values of `a`, to high relative accuracy: Householder QR
/// down to a square triangular factor (twice, through the transpose, when
/// `a` is wide), then one-sided Jacobi rotations (Hestenes) on its columns
/// until every pair is orthogonal to `ε`; the values are the column norms.
/// (Not nalgebra 0.35's SVD, whose singular values are wrong for some
/// matrices, nalgebra #1172.)
fn singular_values(a: &DMatrix<f64>) -> Vec<f64> {
    let square = |m: DMatrix<f64>| -> DMatrix<f64> {
        if m.nrows() > m.ncols() {
            m.qr().r()
        } else {
            m
        }
    };
    let mut u = square(a.clone());
    if u.nrows() < u.ncols() {
        u = square(u.transpose());
    }
    let n = u.ncols();
    for _sweep in 0..80 {
        let mut rotated = false;
        for p in 0..n {
            for q in p + 1..n {
                let (alpha, beta, gamma) = {
                    let (cp, cq) = (u.column(p), u.column(q));
                    (cp.norm_squared(), cq.norm_squared(), cp.dot(&cq))
                };
                if gamma == 0.0 || gamma.abs() <= f64::EPSILON * (alpha * beta).sqrt() {
                    continue;
                }
                rotated = true;
                let zeta = (beta - alpha) / (2.0 * gamma);
                let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
                let c = 1.0 / (1.0 + t * t).sqrt();
                let sn = c * t;
                for i in 0..u.nrows() {
                    let (x, y) = (u[(i, p)], u[(i, q)]);
                    u[(i, p)] = c * x - sn * y;
                    u[(i, q)] = sn * x + c * y;
                }
            }
        }
        if !rotated {
            break;
        }
    }
    (0..n).map(|j| u.column(j).norm()).collect()
}

/// Where some μ_i is 0, which problems any double-precision solver can be
/// held to: those whose augmented matrix `[W^½ H J; diag √μ]` has no
/// singular value between `1e-13 σ_max` (numerically zero: a direction no
/// joint moves) and `1e-6 σ_max` (a direction joints move only barely, where
/// the minimizer's size and so the cost's rounding are set by how barely).
fn separated(a: &DMatrix<f64>) -> bool {
    let sv = singular_values(a);
    let max = sv.iter().cloned().fold(0.0, f64::max);
    sv.iter().all(|&x| x <= 1e-13 * max || x >= 1e-6 * max)
}

/// `‖A x − b‖²` with each row's `a·x − b` summed in twice the working
/// precision (Ogita, Rump and Oishi's Dot2: error-free products and sums),
/// so that a large `x` costs no accuracy of its own.
fn residual_accurate(a: &DMatrix<f64>, x: &DVector<f64>, b: &DVector<f64>) -> f64 {
    let two_sum = |a: f64, b: f64| {
        let s = a + b;
        let z = s - a;
        (s, (a - (s - z)) + (b - z))
    };
    (0..a.nrows())
        .map(|i| {
            let (mut s, mut c) = (-b[i], 0.0);
            for j in 0..a.ncols() {
                let p = a[(i, j)] * x[j];
                let e = a[(i, j)].mul_add(x[j], -p);
                let (t, f) = two_sum(s, p);
                s = t;
                c += f + e;
            }
            let r = s + c;
            r * r
        })
        .sum()
}

/// What [`check_undamped`] found of a case.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Held {
    /// Not [`separated`]: not held.
    NotSeparated,
    /// Held to the tolerance.
    Yes,
    /// Held, the cost at q̇ within the tolerance plus the model's floor only.
    ModelFloor,
}

/// Which joints go undamped in [`check_undamped`].
#[derive(Clone, Copy, Debug)]
enum Undamped {
    /// μ = 0 on every joint.
    All,
    /// μ = 0 on each joint with probability ½, log-uniform in [1e-6, 1] on the others.
    Some,
}

/// With μ = 0 on some or all joints (the network then passes its messages
/// in square-root form, ALGORITHM.md §3a): the DP's optimal cost (the root's)
/// and the cost at the q̇ it commands, each within `1e-9 ‖W^½θ̄‖² + 1e-8 γ*`
/// of the oracle's optimum `γ*`, wherever the problem is [`separated`].
/// Returns whether it was (and so held), and whether the cost at q̇ needed
/// the model's own floor.
fn check_undamped(
    s: &Structure,
    links: &[String],
    tasks: usize,
    rng: &mut Lcg,
    undamped: Undamped,
) -> Result<Held, TestCaseError> {
    let tasks = random_tasks(links, tasks, rng);
    let q = random_q(s, rng);
    let mu: Vec<f64> = match undamped {
        Undamped::All => vec![0.0; s.dof()],
        Undamped::Some => random_mu(s.dof(), rng)
            .into_iter()
            .map(|m| if rng.next() < 0.5 { 0.0 } else { m })
            .collect(),
    };
    let sol = dpik::oracle::solve(s, &q, &tasks, &mu).unwrap();
    let (m, n) = sol.jacobian.shape();
    let damped: Vec<usize> = (0..n).filter(|&j| mu[j] > 0.0).collect();
    let mut a = DMatrix::zeros(m + damped.len(), n);
    a.view_mut((0, 0), (m, n)).copy_from(&sol.jacobian);
    for (row, &j) in damped.iter().enumerate() {
        a[(m + row, j)] = mu[j].sqrt();
    }
    if !separated(&a) {
        return Ok(Held::NotSeparated);
    }
    let mut exec = Sequential::new(s, &tasks, &Damping::PerJoint(mu.clone())).unwrap();
    exec.set_positions(&q).unwrap();
    let gamma = exec.tick(0.0).unwrap().gamma;
    let qdot = DVector::from_vec(exec.velocities());
    // W^½ θ̄, in the oracle's row order.
    let mut b = Vec::with_capacity(m);
    for t in &tasks {
        let tool = s.link_pose(&q, &t.link).unwrap() * t.task.tool();
        let theta = t.task.desired(&tool);
        b.extend((0..t.task.rows()).map(|i| t.task.weights()[i].sqrt() * theta[i]));
    }
    let b = DVector::from_vec(b);
    // Evaluated accurately: the undamped DP's q̇ (a basic solution of its
    // tip-to-root order) can be large where the min-norm one is not, and
    // the rounding of a plain `J q̇` would then be the test's own error.
    let at_qdot = residual_accurate(&sol.jacobian, &qdot, &b)
        + mu.iter()
            .zip(qdot.iter())
            .map(|(m, x)| m * x * x)
            .sum::<f64>();
    let tol = 1e-9 * still_cost(&tasks) + 1e-8 * sol.cost;
    // The cost at a q̇ is known only as well as the model's entries: a
    // Jacobian computed in double precision, J + δJ with ‖δJ‖ ≈ ε ‖J‖,
    // moves the residual by ε ‖J‖_F ‖q̇‖, however it is evaluated. Below
    // 1e-9 of the tolerance where ‖q̇‖ is moderate; it counts only where the
    // DP's basic solution is large (see `check_undamped`'s callers).
    let floor = 4.0 * f64::EPSILON * sol.jacobian.norm() * qdot.norm();
    let floor = 2.0 * floor * sol.cost.sqrt() + floor * floor;
    prop_assert!(
        (gamma - sol.cost).abs() <= tol && (at_qdot - sol.cost).abs() <= tol + floor,
        "{undamped:?} undamped, {n} joints: γ = {gamma:e}, cost at q̇ {at_qdot:e}, oracle {:e}, tol {tol:e} (+ {floor:e} at ‖q̇‖ = {:e})",
        sol.cost,
        qdot.norm()
    );
    if (at_qdot - sol.cost).abs() > tol {
        return Ok(Held::ModelFloor);
    }
    Ok(Held::Yes)
}

/// An independent check of the oracle's undamped optimum: the same
/// tip-to-root recursion as the DP, carried in square-root form by
/// orthogonal transformations (the cost downstream of a body is
/// `‖R V − z‖² + ρ`, `P = RᵀR`), which loses nothing to cancellation. A
/// body stacks its tasks' rows `W^½ H X(p)` (right side `W^½ θ̄`) and its
/// children's `[R | z]`, compressed by QR to at most 6 rows (what drops out
/// adds to `ρ`); its joint then takes the column `R s` out by one Householder
/// reflection and drops the row that `q̇` zeroes. Where `‖R s‖` is below
/// 1e-6 of `‖s‖` times the root of the tasks' `Σ‖W^½ H X(p)‖²` downstream,
/// the joint cannot move the cost (the DP's rank test, in root form). At the
/// root, `V = 0`: the cost is `‖z‖² + ρ`. Centralized (it reads the whole
/// structure), for tests only.
fn orthogonal_cost(s: &Structure, q: &[f64], tasks: &[TaskSpec]) -> f64 {
    let n = s.dof();
    let joints = s.joints();
    let mut poses = vec![Pose::identity(); n + 1];
    let mut screws = vec![Vector6::zeros(); n];
    for (j, joint) in joints.iter().enumerate() {
        let frame = joint.model.joint_frame(&poses[joint.parent_body]);
        screws[j] = *joint.model.screw(&frame).twist();
        poses[j + 1] = joint.model.link_pose(&frame, q[j]);
    }
    // Per body: rows [a | y] of ‖A V − y‖², and the tasks' scale downstream.
    let mut rows: Vec<Vec<[f64; 7]>> = vec![Vec::new(); n + 1];
    let mut scale = vec![0.0; n + 1];
    let mut rho = 0.0;
    for t in tasks {
        let link = s.link(&t.link).unwrap();
        let tool = t.task.tool_pose(&(poses[link.body] * link.offset));
        let p = tool.translation.vector;
        let theta = t.task.desired(&tool);
        for i in 0..t.task.rows() {
            let h = t.task.selection().row(i);
            let top = p.cross(&Vector3::new(h[3], h[4], h[5]));
            let w = t.task.weights()[i].sqrt();
            let b = [h[0] + top.x, h[1] + top.y, h[2] + top.z, h[3], h[4], h[5]].map(|x| w * x);
            rows[link.body].push([b[0], b[1], b[2], b[3], b[4], b[5], w * theta[i]]);
            scale[link.body] += b.iter().map(|x| x * x).sum::<f64>();
        }
    }
    // [R | z] of a body's rows: QR of the stacked rows when more than 6.
    let compress = |rows: &[[f64; 7]], rho: &mut f64| -> DMatrix<f64> {
        let a = DMatrix::from_fn(rows.len(), 7, |i, c| rows[i][c]);
        if rows.len() <= 6 {
            return a;
        }
        let r = a.qr().r();
        *rho += r[(6, 6)] * r[(6, 6)];
        r.rows(0, 6).into_owned()
    };
    for body in (1..=n).rev() {
        let mut rz = compress(&std::mem::take(&mut rows[body]), &mut rho);
        let j = body - 1;
        let s_j = DVector::from_column_slice(screws[j].as_slice());
        let u = rz.columns(0, 6) * &s_j;
        let parent = joints[j].parent_body;
        let k = rz.nrows();
        let first = if k > 0 && u.norm() > 1e-6 * scale[body].sqrt() * s_j.norm() {
            // Householder: u ↦ ∓‖u‖ e₁, applied to every column of [R | z].
            let mut v = u.clone();
            v[0] += u.norm().copysign(u[0]);
            let vv = v.norm_squared();
            for c in 0..7 {
                let d = 2.0 * v.dot(&rz.column(c)) / vv;
                let col = rz.column(c) - &v * d;
                rz.set_column(c, &col);
            }
            1
        } else {
            0
        };
        for i in first..k {
            rows[parent].push(std::array::from_fn(|c| rz[(i, c)]));
        }
        scale[parent] += scale[body];
    }
    let rz = compress(&rows[0], &mut rho);
    rz.column(6).norm_squared() + rho
}

/// The undamped oracle (rank-revealing least squares over the stacked
/// Jacobian) against [`orthogonal_cost`], to 1e-9 relative and 1e-10 of
/// `‖W^½θ̄‖²`: two different algorithms, the same optimum.
fn check_undamped_oracle(
    s: &Structure,
    links: &[String],
    tasks: usize,
    rng: &mut Lcg,
) -> Result<(), TestCaseError> {
    let tasks = random_tasks(links, tasks, rng);
    let q = random_q(s, rng);
    let sol = dpik::oracle::solve(s, &q, &tasks, &vec![0.0; s.dof()]).unwrap();
    let other = orthogonal_cost(s, &q, &tasks);
    let tol = 1e-9 * sol.cost + 1e-10 * still_cost(&tasks);
    prop_assert!(
        (other - sol.cost).abs() <= tol,
        "μ = 0: oracle {:e}, orthogonal recursion {other:e}, tol {tol:e}",
        sol.cost
    );
    Ok(())
}

fn chain(n: usize, seed: u64) -> (Structure, Vec<String>) {
    let s = Structure::from_urdf_str(&chain_urdf(n, seed)).unwrap();
    let links = s.link_names().iter().map(|l| l.to_string()).collect();
    (s, links)
}

fn tree(n: usize, seed: u64) -> (Structure, Vec<String>) {
    let (xml, links) = tree_urdf(n, seed);
    (Structure::from_urdf_str(&xml).unwrap(), links)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn random_chains_equal_the_oracle(n in 1usize..=200, tasks in 1usize..=4, seed in any::<u64>()) {
        let (s, links) = chain(n, seed);
        let mut rng = Lcg(seed ^ 0x9e37);
        check_damped(&s, &links, tasks, &mut rng)?;
    }

    #[test]
    fn random_trees_equal_the_oracle(n in 2usize..=300, tasks in 1usize..=10, seed in any::<u64>()) {
        let (s, links) = tree(n, seed);
        let mut rng = Lcg(seed ^ 0x51ed);
        check_damped(&s, &links, tasks, &mut rng)?;
    }

    /// The oracle's undamped optimum against the orthogonal recursion.
    #[test]
    fn the_undamped_oracle_agrees_with_the_orthogonal_recursion(n in 1usize..=300, tasks in 1usize..=10, seed in any::<u64>()) {
        let (s, links) = if seed % 2 == 0 { chain(n.min(200), seed) } else { tree(n.max(2), seed) };
        let mut rng = Lcg(seed ^ 0x7f4a);
        check_undamped_oracle(&s, &links, tasks, &mut rng)?;
    }
}

/// Structures for [`undamped_structures_reach_the_oracle`]: `DPIK_UNDAMPED_CASES`
/// of each kind (chains of 1–200 joints, trees of 2–300; μ = 0 everywhere or
/// on some joints), 64 unless told.
fn undamped_cases() -> usize {
    std::env::var("DPIK_UNDAMPED_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(64)
}

/// μ = 0 on all or some joints, on random chains and trees with 1–10 random
/// tasks: every separated case within tolerance of the oracle (no miss), and
/// the census printed (`--nocapture`): how many were separated, and any miss.
#[test]
fn undamped_structures_reach_the_oracle() {
    let cases = undamped_cases();
    let mut census = Vec::new();
    let mut misses = 0;
    for (kind, undamped) in [
        ("chains", Undamped::All),
        ("chains", Undamped::Some),
        ("trees", Undamped::All),
        ("trees", Undamped::Some),
    ] {
        let (mut held, mut floor) = (0, 0);
        let mut missed = Vec::new();
        for case in 0..cases {
            let mut rng = Lcg(0x5eed_0000 + case as u64 * 7919 + census.len() as u64);
            let seed = (rng.next() * u64::MAX as f64) as u64;
            let (s, links) = match kind {
                "chains" => chain(1 + (rng.next() * 200.0) as usize % 200, seed),
                _ => tree(2 + (rng.next() * 299.0) as usize % 299, seed),
            };
            let tasks = 1 + (rng.next() * 10.0) as usize % 10;
            match check_undamped(&s, &links, tasks, &mut rng, undamped) {
                Ok(Held::Yes) => held += 1,
                Ok(Held::ModelFloor) => {
                    held += 1;
                    floor += 1;
                }
                Ok(Held::NotSeparated) => {}
                Err(e) => missed.push(format!(
                    "case {case} (seed {seed}, {} joints): {e}",
                    s.dof()
                )),
            }
        }
        misses += missed.len();
        census.push(format!(
            "{kind}, μ = 0 on {undamped:?}: {held} of {cases} separated ({floor} at the model's floor), {} missed{}",
            missed.len(),
            missed.iter().map(|m| format!("\n  {m}")).collect::<String>()
        ));
    }
    let report = census.join("\n");
    println!("{report}");
    assert_eq!(misses, 0, "{report}");
}

#[test]
fn tasks_behind_fixed_joints_and_on_the_root_are_placed_on_their_body() {
    // The built-in robot's hands sit behind fixed joints; a task on the base
    // (V = 0) only adds its constant cost.
    let s = Structure::default_robot();
    let mut rng = Lcg(7);
    let mut tasks = random_tasks(&["left_hand".into(), "right_hand".into()], 2, &mut rng);
    tasks.extend(random_tasks(&["base_link".into()], 1, &mut rng));
    let q = random_q(&s, &mut rng);
    let (e_q, e_c, _, _) = compare(&s, &q, &tasks, &vec![1e-4; s.dof()]);
    assert!(e_q < 1e-9 && e_c < 1e-9, "{e_q:e} {e_c:e}");
}

#[test]
fn pose_references_give_the_same_targets_to_dp_and_oracle() {
    let s = Structure::default_robot();
    let target = Pose::from_parts(
        Translation3::new(0.3, 0.4, 0.8),
        Rotation3::from_euler_angles(0.2, -0.3, 0.5),
    );
    let mut task = Task::of(TaskKind::Pose);
    task.set_reference(Reference::Pose {
        target,
        feedforward: Twist::new(0.0, 0.0, 0.1, 0.0, 0.05, 0.0),
        gains: Gains::new(3.0, 5.0).unwrap(),
    })
    .unwrap();
    let tasks = [TaskSpec::new("left_hand", task)];
    let q = vec![0.2; s.dof()];
    let (e_q, e_c, _, _) = compare(&s, &q, &tasks, &vec![1e-3; s.dof()]);
    assert!(e_q < 1e-9 && e_c < 1e-9, "{e_q:e} {e_c:e}");
}

#[test]
fn the_report_counts_constant_size_messages_per_pcu() {
    let (s, links) = tree(60, 3);
    let mut rng = Lcg(3);
    let tasks = random_tasks(&links, 6, &mut rng);
    let mut exec = Sequential::new(&s, &tasks, &Damping::Uniform(1e-3)).unwrap();
    let report = exec.tick(0.0).unwrap().clone();
    let net = exec.network();
    assert_eq!(report.traffic.len(), net.nodes.len());
    // A PCU runs if some task sits on its branch (every joint is in range
    // here); an idle branch sends nothing.
    let mut busy: Vec<bool> = vec![false; net.nodes.len()];
    busy[0] = true;
    for t in &tasks {
        let mut node = net.owner[s.link(&t.link).unwrap().body];
        loop {
            busy[node] = true;
            match net.nodes[node].parent {
                Some(p) => node = p,
                None => break,
            }
        }
    }
    assert!(busy.iter().any(|b| !b), "the test tree has no idle branch");
    for ((node, t), &runs) in net.nodes.iter().zip(&report.traffic).zip(&busy) {
        let down = node.children.iter().filter(|&&c| busy[c]).count();
        assert_eq!(
            t.up_messages as usize,
            usize::from(runs && node.parent.is_some())
        );
        assert_eq!(t.down_messages as usize, down);
        assert_eq!(
            t.bytes as usize,
            t.up_messages as usize * 264 + t.down_messages as usize * 176
        );
    }
    // The per-task residuals add up to γ less the damping term.
    let qdot = exec.velocities();
    let damping: f64 = qdot.iter().map(|x| 1e-3 * x * x).sum();
    let residual: f64 = report.task_residuals.iter().sum();
    assert!((residual + damping - report.gamma).abs() <= 1e-9 * report.gamma.max(1e-12));
}

/// The measurement behind `Form::SQUARE_ROOT_BELOW` (`DPIK_FORM_CASES=400
/// … -- --nocapture`): with the same μ on every joint, 10⁻⁶ down to 10⁻¹⁰,
/// the optimal cost of each form against the oracle's, at the damped tests'
/// tolerance, on `DPIK_FORM_CASES` random structures per μ (half chains,
/// half trees; 40 unless told); prints each form's misses, and fails if the
/// square-root form misses any, or the information form at μ = 1e-6.
#[test]
fn the_forms_against_the_oracle_by_damping() {
    let cases: u64 = std::env::var("DPIK_FORM_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(40);
    let mut lines = Vec::new();
    let mut must_hold = 0;
    for mu in [1e-6, 1e-7, 1e-8, 1e-9, 1e-10] {
        let mut missed = [0usize; 2];
        for case in 0..cases {
            let mut rng = Lcg(0xf0_0000 + case * 104729);
            let seed = (rng.next() * u64::MAX as f64) as u64;
            let (s, links) = if case % 2 == 0 {
                chain(1 + (rng.next() * 200.0) as usize % 200, seed)
            } else {
                tree(2 + (rng.next() * 299.0) as usize % 299, seed)
            };
            let tasks = random_tasks(&links, 1 + (rng.next() * 10.0) as usize % 10, &mut rng);
            let q = random_q(&s, &mut rng);
            let damping = Damping::Uniform(mu);
            let sol = dpik::oracle::solve(&s, &q, &tasks, &vec![mu; s.dof()]).unwrap();
            let tol = 1e-9 * sol.cost + 1e-12 * still_cost(&tasks);
            for (k, form) in [Form::Information, Form::SquareRoot]
                .into_iter()
                .enumerate()
            {
                let mut exec = Sequential::with_form(&s, &tasks, &damping, form).unwrap();
                exec.set_positions(&q).unwrap();
                let gamma = exec.tick(0.0).unwrap().gamma;
                if (gamma - sol.cost).abs() > tol {
                    missed[k] += 1;
                }
            }
        }
        must_hold += missed[1]
            + if mu >= Form::SQUARE_ROOT_BELOW {
                missed[0]
            } else {
                0
            };
        lines.push(format!(
            "μ = {mu:e}: information form missed {} of {cases}, square-root form {}",
            missed[0], missed[1]
        ));
    }
    println!("{}", lines.join("\n"));
    assert_eq!(must_hold, 0, "{}", lines.join("\n"));
}
