//! Worker processes: the workers of a placement `processes:N`, each in its
//! own OS process, over iceoryx2 between them. A worker process is given its
//! part on its standard input — each of its PCUs' wiring (the indices and
//! workers of its neighbours, which name their services) and local
//! parameters, never the structure — and says `ready` on its standard output
//! once its ports are made. It ends at the handle's shutdown, and with the
//! handle's thread if that dies first.

use super::actor::Actor;
use super::options::{Interrupt, Options};
use super::spawn::{abandon, groups, name_of, with_control, Member, Spawned};
use super::worker::Worker;
use crate::error::{Error, Result};
use crate::units::Spec;
use dpik_model::structure::Network;
use dpik_transport::iceoryx2::Iceoryx2;
use dpik_transport::mixed::Mixed;
use dpik_transport::zenoh::Zenoh;
use dpik_transport::{Sizes, Transport, Wiring};
use std::ffi::OsString;
use std::io::{BufRead, Read, Write};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

/// What a worker process is given.
#[derive(serde::Serialize, serde::Deserialize)]
pub(super) struct WorkerSpec {
    /// The runtime's tag (its services' prefix, its Zenoh keys' root).
    pub tag: String,
    /// The sizes of its services.
    pub sizes: Sizes,
    /// This worker's part.
    pub part: usize,
    /// How long a PCU waits for a neighbour.
    pub deadline: Duration,
    /// Its PCUs: wiring and local parameters.
    pub pcus: Vec<(Wiring, Spec)>,
    /// For a worker of the handle's host with neighbours on other hosts:
    /// how it reaches them over Zenoh.
    pub zenoh: Option<ZenohSide>,
}

impl WorkerSpec {
    /// The part a worker is given, from its bytes (postcard): why not, if
    /// they do not decode.
    pub(super) fn decode(bytes: &[u8]) -> std::result::Result<WorkerSpec, String> {
        postcard::from_bytes(bytes)
            .map_err(|e| format!("its part does not decode ({} bytes): {e}", bytes.len()))
    }
}

/// Checks `bytes` as a worker checks the part it is given, short of
/// making its ports: decoded, and each of its PCUs built from its
/// parameters. Gives the number of its PCUs. Any bytes give a count or an
/// error, never a panic (the fuzz target `worker_part` holds it).
pub fn check_worker_part(bytes: &[u8]) -> Result<usize> {
    let spec = WorkerSpec::decode(bytes).map_err(|reason| Error::WorkerInput { reason })?;
    for (_, p) in spec.pcus.iter() {
        p.clone().build()?;
    }
    Ok(spec.pcus.len())
}

/// How a worker reaches the workers of other hosts (and, on another host
/// than the handle's, the handle).
#[derive(Clone, serde::Serialize, serde::Deserialize)]
pub(super) struct ZenohSide {
    /// The runtime's Zenoh tag.
    pub tag: String,
    /// The endpoints its session connects to.
    pub connect: Vec<String>,
    /// Per part: whether its worker is on another host.
    pub remote: Vec<bool>,
    /// The worker is on another host than the handle's: its iceoryx2 is
    /// that of its host's workers only, and the handle's commands and its
    /// reports go over Zenoh.
    pub over_zenoh: bool,
}

/// The line a worker process writes once its ports are made.
const READY: &str = "ready";

/// How long a worker process may take to come up.
const START: Duration = Duration::from_secs(30);

/// Runs one worker process: reads its part from `input` (until end of
/// file), opens its ports, says `ready` on `ready`, and runs its PCUs until
/// the handle shuts it down. What `dpik worker` (and `python -m dpik
/// worker`) runs.
pub fn worker_main(input: &mut impl Read, ready: &mut impl Write) -> Result<()> {
    let io = |what: &'static str| {
        move |e: std::io::Error| Error::WorkerInput {
            reason: format!("{what}: {e}"),
        }
    };
    let mut bytes = Vec::new();
    input
        .read_to_end(&mut bytes)
        .map_err(io("reading its part from standard input"))?;
    let spec = WorkerSpec::decode(&bytes).map_err(|e| Error::WorkerInput {
        reason: format!("on standard input: {e}"),
    })?;
    let ice = Iceoryx2::join(&spec.tag, spec.sizes)?;
    match spec.zenoh.clone() {
        None => run_part(&ice, spec, ready),
        Some(z) => {
            let session = dpik_transport::zenoh::open(&[], &z.connect)?;
            let zenoh = Zenoh::new(session, &z.tag, Vec::new(), z.remote.len());
            run_part(&Mixed::new(ice, zenoh, z.remote, Vec::new()), spec, ready)
        }
    }
}

/// Makes the ports of the worker `spec` describes on `t`, says `ready`,
/// and runs its PCUs.
fn run_part<T: Transport>(t: &T, spec: WorkerSpec, ready: &mut impl Write) -> Result<()> {
    let wirings: Vec<Wiring> = spec.pcus.iter().map(|(w, _)| w.clone()).collect();
    let ports = t.worker_ports(spec.part, &wirings)?;
    let actors = spec
        .pcus
        .into_iter()
        .map(|(w, p)| Ok(Actor::new(p.build()?, w, spec.deadline)))
        .collect::<Result<Vec<_>>>()?;
    writeln!(ready, "{READY}")
        .and_then(|_| ready.flush())
        .map_err(|e| Error::WorkerInput {
            reason: format!("saying it is ready: {e}"),
        })?;
    let stop = Arc::new(AtomicBool::new(false));
    Worker::new(spec.part, actors, ports, spec.deadline, stop).run()?;
    Ok(())
}

/// The program a worker process runs: `options.worker_program`, else this
/// executable with the argument `worker` (right for the `dpik` binary).
fn program(options: &Options) -> Result<Vec<OsString>> {
    if let Some(p) = options.worker_program.as_ref().filter(|p| !p.is_empty()) {
        return Ok(p.clone());
    }
    let exe = std::env::current_exe().map_err(|e| Error::Worker {
        worker: 0,
        program: "this executable".into(),
        reason: format!("cannot find it: {e}"),
    })?;
    Ok(vec![exe.into_os_string(), "worker".into()])
}

/// Starts one worker process per part of `wirings`, each given its part;
/// waits until every one is ready, then makes the handle's ports. On a
/// failure, kills and reaps what started, cleans up and says which worker
/// failed and why.
pub(super) fn spawn_processes(
    t: Arc<Iceoryx2>,
    network: &Network,
    wirings: Vec<Wiring>,
    params: Vec<Spec>,
    options: &Options,
) -> Result<Spawned> {
    let specs = groups(wirings, params)
        .into_iter()
        .map(|(part, pcus)| WorkerSpec {
            tag: t.tag().to_string(),
            sizes: t.sizes(),
            part,
            deadline: options.deadline,
            pcus,
            zenoh: None,
        })
        .collect();
    with_control(
        &t,
        start_processes(network, specs, options),
        &AtomicBool::new(false),
    )
}

/// Starts one worker process per spec and waits until every one is ready;
/// returns them by part. On a failure kills and reaps what started and
/// says which worker failed and why.
pub(super) fn start_processes(
    network: &Network,
    specs: Vec<WorkerSpec>,
    options: &Options,
) -> Result<Vec<(usize, String, Member)>> {
    let program = program(options)?;
    let shown = program
        .iter()
        .map(|a| a.to_string_lossy())
        .collect::<Vec<_>>()
        .join(" ");
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<(usize, std::io::Result<String>)>();
    let mut members: Vec<(usize, String, Member)> = Vec::with_capacity(specs.len());
    let mut failure = None;
    for spec in specs {
        let part = spec.part;
        let name = name_of(network, &spec.pcus);
        let fail = |reason: String| Error::Worker {
            worker: part,
            program: shown.clone(),
            reason,
        };
        let started = postcard::to_stdvec(&spec)
            .map_err(|e| fail(format!("cannot encode its part: {e}")))
            .and_then(|bytes| start(&program, &bytes).map_err(fail));
        match started {
            Ok(mut child) => {
                if let Some(out) = child.stdout.take() {
                    let tx = ready_tx.clone();
                    std::thread::spawn(move || {
                        let mut line = String::new();
                        let r = std::io::BufReader::new(out).read_line(&mut line);
                        let _ = tx.send((part, r.map(|_| line)));
                    });
                }
                members.push((part, name, Member::Process(child)));
            }
            Err(e) => {
                failure = Some(e);
                break;
            }
        }
    }
    drop(ready_tx);
    let until = std::time::Instant::now() + START;
    let mut up = 0;
    while failure.is_none() && up < members.len() {
        if Interrupt::asked_of(options.interrupt.as_ref()) {
            failure = Some(Error::Interrupted {
                during: "started its worker processes",
            });
            break;
        }
        let left = until.saturating_duration_since(std::time::Instant::now());
        match ready_rx.recv_timeout(left.min(Interrupt::POLL)) {
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) if !left.is_zero() => {}
            Ok((_, Ok(line))) if line.trim() == READY => up += 1,
            Ok((part, got)) => {
                let said = match got {
                    Ok(l) if l.is_empty() => {
                        "it ended before it was ready (its error is above)".into()
                    }
                    Ok(l) => format!("it said '{}' instead of '{READY}'", l.trim()),
                    Err(e) => format!("its output cannot be read: {e}"),
                };
                failure = Some(Error::Worker {
                    worker: part,
                    program: shown.clone(),
                    reason: said,
                });
            }
            Err(_) => {
                failure = Some(Error::Worker {
                    worker: members.get(up).map_or(up, |m| m.0),
                    program: shown.clone(),
                    reason: format!("not ready within {} s", START.as_secs()),
                })
            }
        }
    }
    match failure {
        None => Ok(members),
        Some(e) => {
            abandon(members, &AtomicBool::new(false));
            Err(e)
        }
    }
}

/// Starts `program` with `part` on its standard input (then closed), its
/// standard output piped, in its own process group (a Ctrl-C at the terminal
/// is the handle's to handle), and killed when the thread that started it
/// ends.
fn start(program: &[OsString], part: &[u8]) -> std::result::Result<Child, String> {
    use std::os::unix::process::CommandExt;
    let parent = std::process::id() as libc::pid_t;
    let mut cmd = Command::new(&program[0]);
    cmd.args(&program[1..])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .process_group(0);
    // SAFETY: prctl, getppid and _exit are async-signal-safe; nothing is
    // allocated between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
            if libc::getppid() != parent {
                libc::_exit(1);
            }
            Ok(())
        });
    }
    let mut child = cmd.spawn().map_err(|e| format!("cannot start it: {e}"))?;
    if let Some(mut stdin) = child.stdin.take() {
        if let Err(e) = stdin.write_all(part) {
            let _ = child.kill();
            let _ = child.wait();
            return Err(format!(
                "it ended before it was ready: it did not read its part ({e})"
            ));
        }
    }
    Ok(child)
}

/// The state of a worker process that is no longer running its PCUs:
/// exited, killed, or stopped. `None` while it runs.
pub(super) fn lost(child: &mut Child) -> Option<String> {
    use std::os::unix::process::ExitStatusExt;
    match child.try_wait() {
        Ok(Some(status)) => Some(match (status.code(), status.signal()) {
            (Some(c), _) => format!("exited with status {c}"),
            (_, Some(s)) => format!("was killed by signal {s}"),
            _ => "ended".into(),
        }),
        Ok(None) => {
            let stat = std::fs::read_to_string(format!("/proc/{}/stat", child.id())).ok()?;
            // The state follows the command name, which is in parentheses.
            let state = stat.rsplit_once(')')?.1.split_whitespace().next()?;
            matches!(state, "T" | "t").then(|| "is stopped".into())
        }
        Err(e) => Some(format!("cannot be waited for: {e}")),
    }
}
