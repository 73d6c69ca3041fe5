//! The `dpik` program's side of a control session: the plan its arguments
//! make, the executor they name, a progress bar, the lines it prints, an
//! MCAP log and a live view, and Ctrl-C stopping the robot. The session
//! itself (reach, then track; the robot stopped and the run's events noted
//! on a fault or an interruption) is the runtime's [`Session`].

use crate::args::{Exec, RelativeArg, RunOptions, TaskArg, TrackArg};
use dpik::motion::{Drive, Goal, TickState};
use dpik::prelude::*;
use dpik::runtime::runtime::modular::Modular;
use dpik::runtime::session::pose_of;
use dpik::runtime::{Aim, Session};
use dpik::Trajectory;
use dpik::{Recorded, Recorder, Telemetry};
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::{Quaternion, Translation3, UnitQuaternion, Vector3};
use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

pub use dpik::runtime::Outcome;

/// What to do: the robot, its tasks, per task a target to reach (or none;
/// a relative task's in its other link's frame) and a trajectory to track
/// after (or none), where to start.
pub struct Plan {
    pub robot: Structure,
    pub tasks: Vec<TaskSpec>,
    pub targets: Vec<Option<Pose>>,
    pub tracks: Vec<Option<TrackArg>>,
    pub start: Vec<f64>,
    pub options: RunOptions,
    /// The collision geometry watched every tick, and the margin (m)
    /// within which its pairs are near.
    pub watch: Option<(dpik::model::collision::Geometry, f64)>,
    /// The tick keeps the links off the watched geometry's obstacles
    /// (`Sequential::keeping_clear`).
    pub keep_clear: bool,
}

impl Plan {
    /// The plan of `dpik run`: the tasks, relative tasks and trajectories of
    /// the arguments (a `--track` on a link without a `--task` adds a pose
    /// task there).
    pub fn from_args(
        robot: Structure,
        task_args: &[TaskArg],
        relative_args: &[RelativeArg],
        track_args: &[TrackArg],
        options: RunOptions,
    ) -> dpik::Result<Plan> {
        let start = robot.neutral();
        let mut tasks = Vec::new();
        let mut targets = Vec::new();
        for t in task_args {
            let task = task_at(tasks.len(), &t.link, t.kind, t.priority)?;
            let spec = TaskSpec::new(t.link.clone(), task);
            targets.push(target_of(t, &pose_of(&robot, &spec, &start)?));
            tasks.push(spec);
        }
        for r in relative_args {
            let spec = match &r.task {
                Some(t) => {
                    let task = task_at(tasks.len(), &r.a, t.kind, t.priority)?;
                    TaskSpec::relative(&r.a, &r.b, task)
                }
                None => TaskSpec::rigid(&r.a, &r.b),
            };
            let now = pose_of(&robot, &spec, &start)?;
            targets.push(r.task.as_ref().and_then(|t| target_of(t, &now)));
            tasks.push(spec);
        }
        let mut tracks = vec![None; tasks.len()];
        for tr in track_args {
            robot.link(tr.link())?;
            let absolute = |t: &TaskSpec| t.link == tr.link() && t.relative_to.is_none();
            match tasks.iter().position(absolute) {
                Some(i) => tracks[i] = Some(tr.clone()),
                None => {
                    tasks.push(TaskSpec::new(tr.link(), Task::of(TaskKind::Pose)));
                    targets.push(None);
                    tracks.push(Some(tr.clone()));
                }
            }
        }
        Ok(Plan {
            watch: None,
            keep_clear: false,
            robot,
            tasks,
            targets,
            tracks,
            start,
            options,
        })
    }
}

/// Task `index` (on `link`): a task of `kind` at priority `level`, or the
/// error naming it.
pub fn task_at(index: usize, link: &str, kind: TaskKind, level: u32) -> dpik::Result<Task> {
    Task::of(kind).with_priority(level).map_err(|source| {
        dpik::Error::Model(dpik::ModelError::Task {
            index,
            link: link.to_string(),
            source,
        })
    })
}

/// The signal that asked the run to end (0: none yet).
static SIGNAL: std::sync::atomic::AtomicI32 = std::sync::atomic::AtomicI32::new(0);

/// Ctrl-C, SIGTERM or SIGHUP sets this (from the first call on); the loop
/// stops the robot at the next tick.
pub fn interrupt_flag() -> Arc<AtomicBool> {
    static FLAG: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();
    FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        for signal in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
            let f = flag.clone();
            // SAFETY: the action only stores to atomics, which is
            // async-signal-safe. If it cannot be registered, the signal
            // keeps its default (it ends the process).
            let _ = unsafe {
                signal_hook_registry::register(signal, move || {
                    SIGNAL.store(signal, Ordering::SeqCst);
                    f.store(true, Ordering::SeqCst);
                })
            };
        }
        flag
    })
    .clone()
}

/// The exit code of a run the flag ended: 128 + the signal's number, as a
/// shell reports a process the signal ended (130 for Ctrl-C, 143 for
/// SIGTERM).
pub fn interrupted_exit_code() -> u8 {
    match SIGNAL.load(Ordering::SeqCst) {
        s @ 1..=127 => 128 + s as u8,
        _ => 130,
    }
}

/// The target of `t` (position and orientation as given, the rest from
/// `now`), if it gives one.
fn target_of(t: &TaskArg, now: &Pose) -> Option<Pose> {
    (t.position.is_some() || t.orientation.is_some()).then(|| {
        let p = t.position.map_or(now.translation.vector, Vector3::from);
        let r = t.orientation.map_or(now.rotation, |q| {
            UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2]))
                .to_rotation_matrix()
        });
        Pose::from_parts(Translation3::from(p), r)
    })
}

/// The trajectory of `track` (for task `index`) from the tool pose `now`.
fn trajectory(index: usize, track: &TrackArg, now: &Pose) -> dpik::Result<Trajectory> {
    let bad = |link: &str, source| {
        dpik::Error::Model(dpik::ModelError::Task {
            index,
            link: link.to_string(),
            source,
        })
    };
    match track {
        TrackArg::Circle {
            link,
            radius,
            frequency,
            axis,
        } => {
            let n = Vector3::from(*axis);
            // Start direction: world x in the circle's plane (y if x is the axis).
            let pick = if n.normalize().x.abs() < 0.9 {
                Vector3::x()
            } else {
                Vector3::y()
            };
            let u = (pick - n.normalize() * n.normalize().dot(&pick)).normalize();
            let centre = now.translation.vector - u * *radius;
            let orientation = UnitQuaternion::from_rotation_matrix(&now.rotation);
            Trajectory::circle(centre, n, u, *radius, *frequency, orientation)
                .map_err(|e| bad(link, e))
        }
        TrackArg::Line {
            link,
            position,
            orientation,
            seconds,
        } => {
            let q = orientation;
            let to = Pose::from_parts(
                Translation3::from(Vector3::from(*position)),
                UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2]))
                    .to_rotation_matrix(),
            );
            Trajectory::line(now, &to, *seconds).map_err(|e| bad(link, e))
        }
    }
}

/// What the loop keeps across ticks and phases.
struct Ctx<'a> {
    plan: &'a Plan,
    bar: ProgressBar,
    plain: bool,
    flag: Arc<AtomicBool>,
    /// Ticks and seconds of the phases before this one.
    ticks: u64,
    time: f64,
}

impl Ctx<'_> {
    /// After every tick: show progress, see whether Ctrl-C came.
    fn on_tick(&mut self, s: &TickState<'_>) -> bool {
        let time = self.time + s.time;
        let tick = self.ticks + s.tick;
        if !self.plan.options.quiet {
            for c in s.changes {
                let line = format!("  {c}");
                if self.plain {
                    println!("{line}");
                } else {
                    self.bar.println(line);
                }
            }
        }
        if s.tick.is_multiple_of(20) {
            let worst = s
                .errors
                .iter()
                .flatten()
                .fold(PoseError::default(), |a, e| a.max(*e));
            let (p, r) = (worst.position, worst.orientation);
            self.bar.set_position(s.tick);
            self.bar
                .set_message(format!("position error {p:.2e} m, orientation {r:.2e} rad"));
            if self.plain && !self.plan.options.quiet && s.tick.is_multiple_of(1000) {
                println!("  tick {tick:>6}  t = {time:7.3} s  position error {p:.3e} m  orientation error {r:.3e} rad");
            }
        }
        !self.flag.load(Ordering::SeqCst)
    }

    fn bar(&mut self, len: u64, what: &str) {
        self.bar.finish_and_clear();
        self.bar = if self.plain || self.plan.options.quiet {
            ProgressBar::hidden()
        } else {
            ProgressBar::new(len)
        };
        self.bar.set_style(
            ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} ticks  {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        self.bar.set_prefix(what.to_string());
    }

    /// A phase of `ticks` ticks of `dt` s ended; true if Ctrl-C ended it.
    fn end_phase(&mut self, ticks: u64, dt: f64, interrupted: bool) -> bool {
        self.ticks += ticks;
        self.time += ticks as f64 * dt;
        self.bar.finish_and_clear();
        interrupted
    }

    /// Finishes the log and the live view (also after a fault or Ctrl-C)
    /// and says where the log is.
    fn finish(&mut self, recorder: Option<Recorder>) -> dpik::Result<()> {
        self.bar.finish_and_clear();
        let Some(r) = recorder else { return Ok(()) };
        let path = r.telemetry().path().map(|p| p.display().to_string());
        let n = r.telemetry().messages();
        r.finish()?;
        if let (Some(path), false) = (path, self.plan.options.quiet) {
            println!("log: {path} ({n} messages; open it in Foxglove)");
        }
        Ok(())
    }
}

/// Runs the plan on the executor its arguments name.
pub fn execute(plan: &Plan) -> dpik::Result<Outcome> {
    let damping = Damping::Uniform(plan.options.damping);
    match plan.options.transport {
        Exec::Sequential => {
            let mut exec = match (&plan.watch, plan.keep_clear) {
                (Some((g, _)), true) => {
                    let damper = dpik::model::collision::Damper::default();
                    Sequential::keeping_clear(
                        &plan.robot,
                        &plan.tasks,
                        &damping,
                        g.clone(),
                        damper,
                    )?
                }
                _ => Sequential::new(&plan.robot, &plan.tasks, &damping)?,
            };
            exec.set_max_sweeps(plan.options.max_sweeps)?;
            exec.set_positions(&plan.start)?;
            session(plan, &mut exec)
        }
        Exec::Iceoryx2 | Exec::Inproc => {
            let transport = if plan.options.transport == Exec::Iceoryx2 {
                TransportKind::Iceoryx2
            } else {
                TransportKind::InProcess
            };
            let mut rt = Runtime::new(
                &plan.robot,
                &plan.tasks,
                &damping,
                Options {
                    transport,
                    ..runtime_options(&plan.options)
                },
            )?;
            rt.set_positions(&plan.start)?;
            let outcome = session(plan, &mut rt);
            let stats = rt.stats();
            rt.close()?;
            summary(&plan.options, &stats);
            outcome
        }
    }
}

/// The runtime options of the arguments (placement and Zenoh endpoints).
pub fn runtime_options(o: &RunOptions) -> Options {
    Options {
        placement: o.placement.clone(),
        zenoh_listen: o.zenoh_listen.clone(),
        zenoh_connect: o.zenoh_connect.clone(),
        max_sweeps: o.max_sweeps,
        ..Options::default()
    }
}

/// Runs the plan on the robot that running modules form, as it changes:
/// the runtime of the structure there is at each tick.
pub fn execute_on_modules(plan: &Plan, mut m: Modular) -> dpik::Result<Outcome> {
    m.runtime()?.set_positions(&plan.start)?;
    let outcome = session(plan, &mut m);
    let stats = m.runtime()?.stats();
    m.close()?;
    summary(&plan.options, &stats);
    outcome
}

/// The placement, its edges and the tick latency of a run, unless quiet.
fn summary(o: &RunOptions, stats: &dpik::runtime::Stats) {
    if o.quiet || stats.ticks == 0 {
        return;
    }
    let (between, zenoh) = (stats.edges_transported, stats.edges_over_zenoh);
    println!(
        "placement {}: {} {}; {} edge(s) in memory, {}",
        stats.placement,
        stats.workers,
        match stats.placement {
            dpik::Placement::Processes(_) => "worker process(es)",
            dpik::Placement::Hosts(_) => "worker(s)",
            dpik::Placement::Modules(_) => "module(s)",
            _ => "worker thread(s)",
        },
        stats.edges_in_memory,
        if zenoh == 0 || zenoh == between {
            let over = if zenoh == 0 {
                stats.transport.to_string()
            } else {
                "zenoh".into()
            };
            format!("{between} over {over}")
        } else {
            format!(
                "{} over {}, {zenoh} over zenoh",
                between - zenoh,
                stats.transport
            )
        }
    );
    let coupled: u32 = stats.coupled_per_pcu.iter().map(|&(u, d)| u + d).sum();
    let coupled = match coupled {
        0 => String::new(),
        n => format!("; of them {n} coupled, {} B each", stats.coupled_bytes),
    };
    println!(
        "tick latency: p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs; {} of {} ticks over their period; per tick {} messages, {} bytes (up {} B, down {} B each{coupled})",
        stats.latency_p50_us,
        stats.latency_p99_us,
        stats.latency_max_us,
        stats.missed_periods,
        stats.ticks,
        stats.messages_per_tick,
        stats.bytes_per_tick,
        stats.up_bytes,
        stats.down_bytes
    );
}

/// The MCAP log and the live view the options ask for, if any.
fn telemetry(plan: &Plan) -> dpik::Result<Option<Telemetry>> {
    let o = &plan.options;
    if o.mcap.is_none() && o.live.is_none() {
        return Ok(None);
    }
    let t = Telemetry::new(&plan.robot, o.mcap.as_deref(), o.live.as_deref())?;
    if let (Some(port), false) = (t.live_port(), o.quiet) {
        println!(
            "live view: ws://{}:{port} (in Foxglove: Open connection → Foxglove WebSocket)",
            o.live
                .as_deref()
                .and_then(|a| a.rsplit_once(':'))
                .map_or("127.0.0.1", |(host, _)| host)
        );
    }
    Ok(Some(t))
}

fn session<D: Drive>(plan: &Plan, d: &mut D) -> dpik::Result<Outcome> {
    let quiet = plan.options.quiet;
    let mut recorder = telemetry(plan)?.map(|t| Recorder::new(t, &plan.tasks));
    let mut ctx = Ctx {
        plan,
        bar: ProgressBar::hidden(),
        plain: !std::io::stderr().is_terminal(),
        flag: interrupt_flag(),
        ticks: 0,
        time: 0.0,
    };
    let mut d = Recorded::new(d, recorder.as_mut());
    if let Some((g, margin)) = &plan.watch {
        d = d.watching(g.clone(), &plan.robot, *margin)?;
    }
    let done = Session::new(
        &mut d,
        &plan.robot,
        &plan.tasks,
        plan.options.control_loop(),
    )
    .and_then(|mut s| phases(plan, &mut s, &mut ctx).map(|()| s.outcome()));
    if let (Some(c), Some((g, _)), false) = (d.clearance(), &plan.watch, quiet) {
        println!("{}", clearance(c, g, plan.keep_clear));
    }
    // The log is finished whatever happened (the session stopped the robot
    // and noted why).
    ctx.finish(recorder)?;
    let outcome = done?;
    if outcome == Outcome::Interrupted && !quiet {
        println!("interrupted: every joint commanded zero velocity");
    }
    Ok(outcome)
}

fn phases<D: Drive>(plan: &Plan, s: &mut Session<'_, D>, ctx: &mut Ctx<'_>) -> dpik::Result<()> {
    let args = &plan.options;
    let dt = args.period;
    let n = plan.tasks.len();
    if plan.targets.iter().any(Option::is_some) {
        // A task without a target holds still where it is.
        let aims: Vec<Aim> = (plan.targets.iter())
            .map(|t| t.map_or(Aim::Hold, Aim::Pose))
            .collect();
        let max = args.ticks.unwrap_or(Goal::DEFAULT_MAX_TICKS);
        if !args.quiet {
            println!(
                "reach: {n} task(s), at most {max} ticks of {:.3} ms",
                dt * 1e3
            );
        }
        ctx.bar(max, "reach");
        let goal = Goal::new(args.tol, args.tol_rot, max);
        let r = s.reach(&aims, &goal, |st| ctx.on_tick(st))?;
        if ctx.end_phase(r.ticks, dt, r.interrupted) {
            return Ok(());
        }
        if !args.quiet {
            println!(
                "{} after {} ticks ({:.3} s); {} joint-tick(s) at a bound{}",
                if r.converged {
                    "reached".to_string()
                } else if r.unreachable {
                    format!(
                        "UNREACHABLE (at its least-squares best pose; joints at up to {:.3} \
                         rad/s in the last tick)",
                        r.speed
                    )
                } else {
                    "NOT reached (out of ticks)".to_string()
                },
                r.ticks,
                r.ticks as f64 * dt,
                r.held,
                sweeps(&r.sweeps, r.ticks)
            );
            for (i, (t, o)) in plan.tasks.iter().zip(&r.tasks).enumerate() {
                if s.is_lost(i) {
                    println!("  {:<28} lost with its module", t.label());
                    continue;
                }
                println!(
                    "  {:<28} position error {:.2e} m, orientation error {:.2e} rad, {}",
                    t.label(),
                    o.position_error,
                    o.orientation_error,
                    match o.ticks {
                        Some(k) if o.reached => format!("reached at tick {k}"),
                        _ => "not reached".into(),
                    }
                );
            }
        }
    }
    if plan.tracks.iter().any(Option::is_some) {
        let mut longest = 0.0f64;
        let mut aims = Vec::with_capacity(n);
        for (i, track) in plan.tracks.iter().enumerate() {
            // A task without a trajectory holds its pose.
            let (Some(tr), Some(now)) = (track, s.tool_pose(i)?) else {
                aims.push(Aim::Hold);
                continue;
            };
            longest = longest.max(match tr {
                TrackArg::Circle { frequency, .. } => 2.0 / frequency.abs().max(1e-3),
                TrackArg::Line { seconds, .. } => seconds + 0.5,
            });
            aims.push(Aim::Track(Box::new(trajectory(i, tr, &now)?)));
        }
        let ticks = args.ticks.unwrap_or((longest / dt).ceil() as u64);
        let settle = (ticks as f64 * dt / 2.0).min(1.0);
        if !args.quiet {
            println!(
                "track: {ticks} ticks of {:.3} ms ({:.2} s); errors counted after {settle:.2} s",
                dt * 1e3,
                ticks as f64 * dt
            );
        }
        ctx.bar(ticks, "track");
        let r = s.track(&aims, ticks, settle, |st| ctx.on_tick(st))?;
        if ctx.end_phase(r.ticks, dt, r.interrupted) {
            return Ok(());
        }
        if !args.quiet {
            println!(
                "tracked {} ticks; {} joint-tick(s) at a bound{}",
                r.ticks,
                r.held,
                sweeps(&r.sweeps, r.ticks)
            );
            for (i, ((t, e), tr)) in plan
                .tasks
                .iter()
                .zip(&r.tasks)
                .zip(&plan.tracks)
                .enumerate()
            {
                if s.is_lost(i) {
                    println!("  {:<28} lost with its module", t.label());
                    continue;
                }
                println!(
                    "  {:<28} {} max position error {:.3} mm (RMS {:.3} mm), max orientation error {:.2e} rad",
                    t.label(),
                    if tr.is_some() { "tracking:" } else { "holding: " },
                    e.max_position * 1e3,
                    e.rms_position * 1e3,
                    e.max_orientation
                );
            }
        }
    }
    let lost: Vec<String> = s.lost().iter().map(|&i| plan.tasks[i].label()).collect();
    if !lost.is_empty() && !args.quiet {
        println!("task(s) lost with their modules: {}", lost.join(", "));
    }
    Ok(())
}

/// The sweeps of a run's bounds for its summary line (nothing where no tick
/// ran one).
fn sweeps(count: &dpik::runtime::SweepCount, ticks: u64) -> String {
    if count.total == 0 {
        return String::new();
    }
    let out = match count.exhausted {
        0 => String::new(),
        n => format!(", {n} tick(s) out of sweeps (moved at their last feasible point)"),
    };
    format!(
        "; sweeps per tick {:.2} mean, {} max{out}",
        count.mean(ticks),
        count.max
    )
}

/// The summary line of a run's clearance.
fn clearance(
    c: &dpik::telemetry::ClearanceRun,
    g: &dpik::model::collision::Geometry,
    kept: bool,
) -> String {
    let nearest = match c.nearest {
        Some((p, tick)) => format!(
            "; nearest: {} and {} at {:.1} mm (tick {tick})",
            g.name(p.a),
            g.name(p.b),
            p.distance * 1e3
        ),
        None => String::new(),
    };
    let penetrating = match c.penetrating {
        0 => String::new(),
        n => format!("; {n} tick(s) ended in penetration"),
    };
    let how = if kept {
        "obstacles kept off by the tick's rows, self-collision pairs measured"
    } else {
        "measured, not kept: the tick has no collision rows"
    };
    format!(
        "clearance ({how}): at most {} pair(s) within {:.1} mm (tick {}){nearest}{penetrating}",
        c.most_near.0,
        c.margin * 1e3,
        c.most_near.1
    )
}
