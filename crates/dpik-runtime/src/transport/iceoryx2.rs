//! iceoryx2 inter-process shared-memory services (crate `iceoryx2` 0.10).
//!
//! Per PCU `i`: `u/i` (its up messages; the parent subscribes), `d/i` (its down
//! messages; every child subscribes: the fan-out of a Y node is the
//! service's), `c/i` (commands from the handle), and the event service `w/i`
//! that wakes it (notified by its neighbours and the handle). One service `r`
//! carries every PCU's reports to the handle, woken through `w/ctl`.
//!
//! Each runtime has its own prefix and root path, so several runtimes and
//! several processes run at once without seeing each other; resources of a
//! process that died (SIGKILL) are cleaned by the next runtime's start.

use super::{ControlPorts, Inbound, PcuPorts, TResult, Transport, TransportError, Wiring};
use crate::runtime::control::{Command, Report};
use dpik_core::{Down, Up};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

/// The shared-memory payload of a core message.
#[derive(Debug, Clone, Copy)]
#[repr(transparent)]
pub struct Wire<T>(pub T);
// SAFETY: Up and Down are #[repr(C)] plain data (numbers only, no pointers),
// so their bytes mean the same in every process of the same build.
unsafe impl ZeroCopySend for Wire<Up> {}
// SAFETY: as above.
unsafe impl ZeroCopySend for Wire<Down> {}
// SAFETY: Command is #[repr(C)] plain data.
unsafe impl ZeroCopySend for Command {}
// SAFETY: Report is #[repr(C)] plain data.
unsafe impl ZeroCopySend for Report {}

type Pub<T> = Publisher<ipc::Service, T, ()>;
type Sub<T> = Subscriber<ipc::Service, T, ()>;
type Wake = Notifier<ipc::Service>;
/// A notifier and the event id it sends with.
type Doorbell = (Wake, EventId);

/// Where every runtime keeps its iceoryx2 files: one folder per runtime,
/// named `<pid>-<n>`.
fn base_dir() -> PathBuf {
    std::env::temp_dir().join("dpik-iceoryx2")
}

const SHM: &str = "/dev/shm";

fn err(what: &str) -> impl Fn(&dyn std::fmt::Debug) -> TransportError + '_ {
    move |e| TransportError(format!("iceoryx2: {what}: {e:?}"))
}

/// The iceoryx2 transport of one runtime.
pub struct Iceoryx2 {
    config: Config,
    tag: String,
    root: PathBuf,
    wirings: Vec<Wiring>,
}

impl Iceoryx2 {
    /// A transport for the PCUs of `wirings`, isolated from every other
    /// runtime. Cleans first what dead processes left.
    pub fn new(wirings: &[Wiring]) -> TResult<Iceoryx2> {
        static COUNT: AtomicU64 = AtomicU64::new(0);
        static LOG: std::sync::Once = std::sync::Once::new();
        // iceoryx2 warns while it cleans what a killed process left; errors
        // stay visible (IOX2_LOG_LEVEL overrides).
        LOG.call_once(|| set_log_level_from_env_or(LogLevel::Error));
        sweep_dead();
        raise_fd_limit();
        let tag = format!(
            "{}-{}",
            std::process::id(),
            COUNT.fetch_add(1, Ordering::Relaxed)
        );
        let root = base_dir().join(&tag);
        std::fs::create_dir_all(&root)
            .map_err(|e| TransportError(format!("cannot create {}: {e}", root.display())))?;
        Ok(Iceoryx2 {
            config: config_for(&tag, &root)?,
            tag,
            root,
            wirings: wirings.to_vec(),
        })
    }

    fn node(&self) -> TResult<Node<ipc::Service>> {
        // No signal handlers: Ctrl-C belongs to the program (the dpik CLI
        // stops the robot and finishes its log; Python raises
        // KeyboardInterrupt), not to the transport.
        NodeBuilder::new()
            .signal_handling_mode(iceoryx2::prelude::SignalHandlingMode::Disabled)
            .config(&self.config)
            .create::<ipc::Service>()
            .map_err(|e| err("create node")(&e))
    }

    fn pubsub<T: std::fmt::Debug + ZeroCopySend>(
        node: &Node<ipc::Service>,
        name: &str,
        publishers: usize,
        subscribers: usize,
        buffer: usize,
    ) -> TResult<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>>
    {
        let name: ServiceName = name.try_into().map_err(|e| err("service name")(&e))?;
        retry(&name, || {
            node.service_builder(&name)
                .publish_subscribe::<T>()
                .max_publishers(publishers)
                .max_subscribers(subscribers.max(1))
                .max_nodes(publishers + subscribers + 1)
                .subscriber_max_buffer_size(buffer)
                .history_size(0)
                .open_or_create()
        })
    }

    fn event(
        node: &Node<ipc::Service>,
        name: &str,
        notifiers: usize,
    ) -> TResult<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>> {
        let name: ServiceName = name.try_into().map_err(|e| err("service name")(&e))?;
        retry(&name, || {
            node.service_builder(&name)
                .event()
                .event_id_max_value(notifiers)
                .max_notifiers(notifiers)
                .max_listeners(1)
                .max_nodes(notifiers + 2)
                .open_or_create()
        })
    }

    fn wake_notifiers(&self, w: &Wiring) -> usize {
        w.children.len() + 2
    }
}

/// `open_or_create` of one service from many threads at once can lose the race
/// against its creator (`DoesNotExist` while the creator is still writing it):
/// try again for a while before giving up.
fn retry<T, E: std::fmt::Debug>(
    name: &ServiceName,
    mut f: impl FnMut() -> Result<T, E>,
) -> TResult<T> {
    let mut last = None;
    for attempt in 0..200u32 {
        match f() {
            Ok(v) => return Ok(v),
            Err(e) => last = Some(e),
        }
        std::thread::sleep(Duration::from_micros(200 + 50 * u64::from(attempt)));
    }
    Err(TransportError(format!(
        "iceoryx2: service {name}: {last:?}"
    )))
}

/// The event id that tells a PCU which port was fed: 0 for the handle's
/// commands, `1 + port` for a child's up message, `1 + children` for the
/// parent's down message. A woken PCU then reads only those ports.
const FROM_HANDLE: EventId = EventId::new(0);
fn from_child(port: usize) -> EventId {
    EventId::new(1 + port)
}
fn from_parent(children: usize) -> EventId {
    EventId::new(1 + children)
}

fn config_for(tag: &str, root: &std::path::Path) -> TResult<Config> {
    let mut c = Config::default();
    c.global.prefix = FileName::new(format!("dpik_{}_", tag.replace('-', "_")).as_bytes())
        .map_err(|e| err("prefix")(&e))?;
    let mut root_s = root.display().to_string();
    root_s.push('/');
    c.global
        .set_root_path(&Path::new(root_s.as_bytes()).map_err(|e| err("root path")(&e))?);
    // Dead nodes are cleaned once, at start (sweep_dead), not at every node.
    c.global.node.cleanup_dead_nodes_on_creation = false;
    c.global.node.cleanup_dead_nodes_on_destruction = false;
    Ok(c)
}

/// Each service costs file descriptors: raise the soft limit to the hard one.
fn raise_fd_limit() {
    // SAFETY: getrlimit/setrlimit with a valid, initialized struct.
    unsafe {
        let mut lim = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) == 0 && lim.rlim_cur < lim.rlim_max {
            lim.rlim_cur = lim.rlim_max;
            libc::setrlimit(libc::RLIMIT_NOFILE, &lim);
        }
    }
}

fn process_alive(pid: u32) -> bool {
    std::path::Path::new(&format!("/proc/{pid}")).exists()
}

/// Removes the files of runtimes whose process is gone: iceoryx2's own
/// dead-node cleanup first, then whatever is left under their prefix.
fn sweep_dead() {
    let Ok(dirs) = std::fs::read_dir(base_dir()) else {
        return;
    };
    for d in dirs.flatten() {
        let name = d.file_name().to_string_lossy().to_string();
        let Some(pid) = name.split('-').next().and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        if pid == std::process::id() || process_alive(pid) {
            continue;
        }
        if let Ok(cfg) = config_for(&name, &d.path()) {
            let _ = Node::<ipc::Service>::list(&cfg, |state| {
                if let NodeState::Dead(view) = state {
                    let _ = view.try_remove_stale_resources();
                }
                CallbackProgression::Continue
            });
        }
        remove_files(&name, &d.path());
    }
}

fn remove_files(tag: &str, root: &std::path::Path) {
    let _ = std::fs::remove_dir_all(root);
    let prefix = format!("dpik_{}_", tag.replace('-', "_"));
    if let Ok(entries) = std::fs::read_dir(SHM) {
        for e in entries.flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

/// The files a runtime of this process holds now (for tests of the cleanup).
pub fn resources_of_this_process() -> Vec<PathBuf> {
    let pid = std::process::id();
    let mut out = Vec::new();
    if let Ok(dirs) = std::fs::read_dir(base_dir()) {
        out.extend(
            dirs.flatten()
                .filter(|d| {
                    d.file_name()
                        .to_string_lossy()
                        .starts_with(&format!("{pid}-"))
                })
                .map(|d| d.path()),
        );
    }
    if let Ok(entries) = std::fs::read_dir(SHM) {
        let prefix = format!("dpik_{pid}_");
        out.extend(
            entries
                .flatten()
                .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
                .map(|e| e.path()),
        );
    }
    out
}

/// One PCU's iceoryx2 ports.
pub struct Iceoryx2Pcu {
    _node: Node<ipc::Service>,
    up: Option<(Pub<Wire<Up>>, Wake, EventId)>,
    down: Option<(Pub<Wire<Down>>, Vec<Doorbell>)>,
    from_children: Vec<Sub<Wire<Up>>>,
    from_parent: Option<Sub<Wire<Down>>>,
    commands: Sub<Command>,
    reports: (Pub<Report>, Notifier<ipc::Service>),
    listener: Listener<ipc::Service>,
    /// Which ports the last wake-up named: commands, each child, the parent.
    fed: Vec<bool>,
}

/// The handle's iceoryx2 ports.
pub struct Iceoryx2Control {
    _node: Node<ipc::Service>,
    commands: Vec<(Pub<Command>, Notifier<ipc::Service>)>,
    reports: Sub<Report>,
    listener: Listener<ipc::Service>,
}

const DATA_BUFFER: usize = 4;
const COMMAND_BUFFER: usize = 32;
/// Reports one PCU may have queued for the handle: an acknowledgement per
/// command it holds (at most [`COMMAND_BUFFER`]) plus a tick's and a pose
/// pass's. Each PCU's publisher has its own queue to the handle, so this
/// does not grow with the structure.
const REPORT_BUFFER: usize = COMMAND_BUFFER + 16;

impl Transport for Iceoryx2 {
    type Pcu = Iceoryx2Pcu;
    type Control = Iceoryx2Control;

    fn pcu_ports(&self, w: &Wiring) -> TResult<Iceoryx2Pcu> {
        let node = self.node()?;
        let n = self.wirings.len();
        let i = w.pcu;
        let wake = |j: usize| -> TResult<Notifier<ipc::Service>> {
            let ev = Self::event(
                &node,
                &format!("w/{j}"),
                self.wake_notifiers(&self.wirings[j]),
            )?;
            ev.notifier_builder()
                .create()
                .map_err(|e| err("notifier")(&e))
        };
        let up = match w.parent {
            Some(p) => {
                let s = Self::pubsub::<Wire<Up>>(&node, &format!("u/{i}"), 1, 1, DATA_BUFFER)?;
                Some((
                    s.publisher_builder()
                        .create()
                        .map_err(|e| err("publisher")(&e))?,
                    wake(p)?,
                    from_child(w.port_in_parent),
                ))
            }
            None => None,
        };
        let down = if w.children.is_empty() {
            None
        } else {
            let s = Self::pubsub::<Wire<Down>>(
                &node,
                &format!("d/{i}"),
                1,
                w.children.len(),
                DATA_BUFFER,
            )?;
            let notifiers = w
                .children
                .iter()
                .map(|&c| Ok((wake(c)?, from_parent(self.wirings[c].children.len()))))
                .collect::<TResult<Vec<_>>>()?;
            Some((
                s.publisher_builder()
                    .create()
                    .map_err(|e| err("publisher")(&e))?,
                notifiers,
            ))
        };
        let from_children = w
            .children
            .iter()
            .map(|&c| {
                let s = Self::pubsub::<Wire<Up>>(&node, &format!("u/{c}"), 1, 1, DATA_BUFFER)?;
                s.subscriber_builder()
                    .create()
                    .map_err(|e| err("subscriber")(&e))
            })
            .collect::<TResult<Vec<_>>>()?;
        let from_parent = match w.parent {
            Some(p) => {
                let s = Self::pubsub::<Wire<Down>>(
                    &node,
                    &format!("d/{p}"),
                    1,
                    self.wirings[p].children.len(),
                    DATA_BUFFER,
                )?;
                Some(
                    s.subscriber_builder()
                        .create()
                        .map_err(|e| err("subscriber")(&e))?,
                )
            }
            None => None,
        };
        let cmd = Self::pubsub::<Command>(&node, &format!("c/{i}"), 1, 1, COMMAND_BUFFER)?;
        let commands = cmd
            .subscriber_builder()
            .create()
            .map_err(|e| err("subscriber")(&e))?;
        let rep = Self::pubsub::<Report>(&node, "r", n, 1, REPORT_BUFFER)?;
        let ctl = Self::event(&node, "w/ctl", n)?;
        let reports = (
            rep.publisher_builder()
                .create()
                .map_err(|e| err("publisher")(&e))?,
            ctl.notifier_builder()
                .create()
                .map_err(|e| err("notifier")(&e))?,
        );
        let mine = Self::event(&node, &format!("w/{i}"), self.wake_notifiers(w))?;
        let listener = mine
            .listener_builder()
            .create()
            .map_err(|e| err("listener")(&e))?;
        Ok(Iceoryx2Pcu {
            _node: node,
            up,
            down,
            from_children,
            from_parent,
            commands,
            reports,
            listener,
            fed: vec![false; w.children.len() + 2],
        })
    }

    fn control_ports(&self, pcus: usize) -> TResult<Iceoryx2Control> {
        let node = self.node()?;
        let mut commands = Vec::with_capacity(pcus);
        for i in 0..pcus {
            let s = Self::pubsub::<Command>(&node, &format!("c/{i}"), 1, 1, COMMAND_BUFFER)?;
            let ev = Self::event(
                &node,
                &format!("w/{i}"),
                self.wake_notifiers(&self.wirings[i]),
            )?;
            commands.push((
                s.publisher_builder()
                    .create()
                    .map_err(|e| err("publisher")(&e))?,
                ev.notifier_builder()
                    .create()
                    .map_err(|e| err("notifier")(&e))?,
            ));
        }
        let rep = Self::pubsub::<Report>(&node, "r", pcus, 1, REPORT_BUFFER)?;
        let reports = rep
            .subscriber_builder()
            .create()
            .map_err(|e| err("subscriber")(&e))?;
        let ctl = Self::event(&node, "w/ctl", pcus)?;
        let listener = ctl
            .listener_builder()
            .create()
            .map_err(|e| err("listener")(&e))?;
        Ok(Iceoryx2Control {
            _node: node,
            commands,
            reports,
            listener,
        })
    }

    fn cleanup(&self) -> TResult<()> {
        remove_files(&self.tag, &self.root);
        Ok(())
    }
}

impl PcuPorts for Iceoryx2Pcu {
    fn send_up(&mut self, msg: &Up) -> TResult<()> {
        if let Some((p, n, id)) = &self.up {
            p.send_copy(Wire(*msg)).map_err(|e| err("send up")(&e))?;
            n.notify_with_custom_event_id(*id)
                .map_err(|e| err("notify")(&e))?;
        }
        Ok(())
    }

    fn send_down(&mut self, msg: &Down) -> TResult<()> {
        if let Some((p, ns)) = &self.down {
            p.send_copy(Wire(*msg)).map_err(|e| err("send down")(&e))?;
            for (n, id) in ns {
                n.notify_with_custom_event_id(*id)
                    .map_err(|e| err("notify")(&e))?;
            }
        }
        Ok(())
    }

    fn report(&mut self, report: &Report, wake: bool) -> TResult<()> {
        self.reports
            .0
            .send_copy(*report)
            .map_err(|e| err("send report")(&e))?;
        if wake {
            self.reports.1.notify().map_err(|e| err("notify")(&e))?;
        }
        Ok(())
    }

    fn wait(&mut self, timeout: Duration, into: &mut Vec<Inbound>) -> TResult<()> {
        let fed = &mut self.fed;
        let mark = |e: iceoryx2::port::EventActivation| {
            if let Some(f) = fed.get_mut(e.id.as_value()) {
                *f = true;
            }
        };
        interruptible(self.listener.timed_wait(mark, timeout))?;
        // Commands are read at every wake-up: the handle posts some without
        // a notification (`ControlPorts::post`). Other data is sent before
        // its notification: a port that was not named holds nothing that an
        // earlier wake-up did not read.
        self.fed[0] = false;
        while let Some(s) = self.commands.receive().map_err(|e| err("receive")(&e))? {
            into.push(Inbound::Command(*s));
        }
        for (port, sub) in self.from_children.iter().enumerate() {
            if std::mem::take(&mut self.fed[1 + port]) {
                while let Some(s) = sub.receive().map_err(|e| err("receive")(&e))? {
                    into.push(Inbound::Up { port, msg: s.0 });
                }
            }
        }
        let last = self.fed.len() - 1;
        if let Some(sub) = &self.from_parent {
            if std::mem::take(&mut self.fed[last]) {
                while let Some(s) = sub.receive().map_err(|e| err("receive")(&e))? {
                    into.push(Inbound::Down(s.0));
                }
            }
        }
        Ok(())
    }
}

/// A wait that a signal (Ctrl-C, which the program handles) cut short is a
/// wake-up with nothing new: the caller waits again until its deadline.
fn interruptible(r: Result<u64, iceoryx2::port::listener::ListenerWaitError>) -> TResult<()> {
    match r {
        Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(()),
        other => other.map(|_| ()).map_err(|e| err("wait")(&e)),
    }
}

impl ControlPorts for Iceoryx2Control {
    fn command(&mut self, pcu: usize, cmd: &Command) -> TResult<()> {
        let (p, n) = &self.commands[pcu];
        p.send_copy(*cmd).map_err(|e| err("send command")(&e))?;
        n.notify_with_custom_event_id(FROM_HANDLE)
            .map_err(|e| err("notify")(&e))?;
        Ok(())
    }

    fn post(&mut self, pcu: usize, cmd: &Command) -> TResult<()> {
        let (p, _) = &self.commands[pcu];
        p.send_copy(*cmd).map_err(|e| err("send command")(&e))?;
        Ok(())
    }

    fn wait(&mut self, timeout: Duration, into: &mut Vec<Report>) -> TResult<()> {
        interruptible(self.listener.timed_wait(|_| {}, timeout))?;
        while let Some(s) = self.reports.receive().map_err(|e| err("receive")(&e))? {
            into.push(*s);
        }
        Ok(())
    }
}
