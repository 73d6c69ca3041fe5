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

use super::{ControlPorts, Inbound, On, PcuPorts, TResult, Transport, TransportError, Wiring};
use dpik_core::message::control::{CommandFrame, ReportFrame};
use dpik_core::{Command, Down, FromPcu, Up};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

/// The shared-memory payload of a core message or of a control frame.
#[derive(Debug, Clone, Copy)]
#[repr(transparent)]
pub struct Wire<T>(pub T);
// SAFETY: Up and Down are #[repr(C)] plain data (numbers only, no pointers),
// so their bytes mean the same in every process of the same build.
unsafe impl ZeroCopySend for Wire<Up> {}
// SAFETY: as above.
unsafe impl ZeroCopySend for Wire<Down> {}
// SAFETY: control frames are #[repr(C)] numbers only; every bit pattern
// is a valid value (decoding checks what they mean).
unsafe impl ZeroCopySend for Wire<CommandFrame> {}
// SAFETY: as above.
unsafe impl ZeroCopySend for Wire<ReportFrame> {}

type Pub<T> = Publisher<ipc::Service, T, ()>;
type Sub<T> = Subscriber<ipc::Service, T, ()>;
type Wake = Notifier<ipc::Service>;

/// Where every runtime keeps its iceoryx2 files: one folder per runtime,
/// named `<pid>-<n>`.
fn base_dir() -> PathBuf {
    std::env::temp_dir().join("dpik-iceoryx2")
}

const SHM: &str = "/dev/shm";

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
        std::fs::create_dir_all(&root).map_err(|source| TransportError::Io {
            path: root.clone(),
            source,
        })?;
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
            .on("create node", &self.tag)
    }

    fn pubsub<T: std::fmt::Debug + ZeroCopySend>(
        node: &Node<ipc::Service>,
        service: &str,
        publishers: usize,
        subscribers: usize,
        buffer: usize,
    ) -> TResult<Service<T>> {
        let name: ServiceName = service.try_into().on("name service", service)?;
        let factory = retry(&name, || {
            node.service_builder(&name)
                .publish_subscribe::<T>()
                .max_publishers(publishers)
                .max_subscribers(subscribers.max(1))
                .max_nodes(publishers + subscribers + 1)
                .subscriber_max_buffer_size(buffer)
                .history_size(0)
                .open_or_create()
        })?;
        Ok(Service {
            name: service.to_string(),
            factory,
        })
    }

    fn event(node: &Node<ipc::Service>, service: &str, notifiers: usize) -> TResult<Event> {
        let name: ServiceName = service.try_into().on("name service", service)?;
        let factory = retry(&name, || {
            node.service_builder(&name)
                .event()
                .event_id_max_value(notifiers)
                .max_notifiers(notifiers)
                .max_listeners(1)
                .max_nodes(notifiers + 2)
                .open_or_create()
        })?;
        Ok(Event {
            name: service.to_string(),
            factory,
        })
    }

    fn wake_notifiers(&self, w: &Wiring) -> usize {
        w.children.len() + 2
    }
}

/// `open_or_create` of one service from many threads at once can lose the race
/// against its creator (`DoesNotExist` while the creator is still writing it):
/// try again for a while before giving up.
fn retry<T, E: std::error::Error + Send + Sync + 'static>(
    name: &ServiceName,
    mut f: impl FnMut() -> Result<T, E>,
) -> TResult<T> {
    const ATTEMPTS: u32 = 200;
    for attempt in 1..ATTEMPTS {
        if let Ok(v) = f() {
            return Ok(v);
        }
        std::thread::sleep(Duration::from_micros(200 + 50 * u64::from(attempt)));
    }
    f().on("open or create service", &name.to_string())
}

/// A publish-subscribe service and its name (for errors).
struct Service<T: std::fmt::Debug + ZeroCopySend> {
    name: String,
    factory: iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
}

/// An event service and its name (for errors).
struct Event {
    name: String,
    factory: iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
}

impl Event {
    fn notifier(&self) -> TResult<Named<Wake>> {
        let n = self.factory.notifier_builder().create();
        Ok(Named(
            n.on("create notifier", &self.name)?,
            self.name.clone(),
        ))
    }

    fn listener(&self) -> TResult<Named<Listener<ipc::Service>>> {
        let l = self.factory.listener_builder().create();
        Ok(Named(
            l.on("create listener", &self.name)?,
            self.name.clone(),
        ))
    }
}

/// A port and the name of its service (for errors).
struct Named<T>(T, String);

impl<T: std::fmt::Debug + ZeroCopySend> Service<T> {
    fn publisher(&self) -> TResult<Named<Pub<T>>> {
        let p = self.factory.publisher_builder().create();
        Ok(Named(
            p.on("create publisher", &self.name)?,
            self.name.clone(),
        ))
    }

    fn subscriber(&self) -> TResult<Named<Sub<T>>> {
        let s = self.factory.subscriber_builder().create();
        Ok(Named(
            s.on("create subscriber", &self.name)?,
            self.name.clone(),
        ))
    }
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
    let prefix = format!("dpik_{}_", tag.replace('-', "_"));
    c.global.prefix = FileName::new(prefix.as_bytes()).on("set prefix", &prefix)?;
    let mut root_s = root.display().to_string();
    root_s.push('/');
    c.global
        .set_root_path(&Path::new(root_s.as_bytes()).on("set root path", &root_s)?);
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
    up: Option<Outlet<Wire<Up>>>,
    down: Option<Outlet<Wire<Down>>>,
    from_children: Vec<Named<Sub<Wire<Up>>>>,
    from_parent: Option<Named<Sub<Wire<Down>>>>,
    commands: Named<Sub<Wire<CommandFrame>>>,
    reports: Outlet<Wire<ReportFrame>>,
    listener: Named<Listener<ipc::Service>>,
    /// Which ports the last wake-up named: commands, each child, the parent.
    fed: Vec<bool>,
}

/// The handle's iceoryx2 ports.
pub struct Iceoryx2Control {
    _node: Node<ipc::Service>,
    commands: Vec<Outlet<Wire<CommandFrame>>>,
    reports: Named<Sub<Wire<ReportFrame>>>,
    listener: Named<Listener<ipc::Service>>,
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
        let wake = |j: usize| -> TResult<Named<Wake>> {
            let notifiers = self.wake_notifiers(&self.wirings[j]);
            Self::event(&node, &format!("w/{j}"), notifiers)?.notifier()
        };
        let up = match w.parent {
            Some(p) => {
                let s = Self::pubsub::<Wire<Up>>(&node, &format!("u/{i}"), 1, 1, DATA_BUFFER)?;
                Some(Outlet {
                    publisher: s.publisher()?,
                    bells: vec![(wake(p)?, from_child(w.port_in_parent))],
                })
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
            Some(Outlet {
                publisher: s.publisher()?,
                bells: notifiers,
            })
        };
        let from_children = w
            .children
            .iter()
            .map(|&c| {
                Self::pubsub::<Wire<Up>>(&node, &format!("u/{c}"), 1, 1, DATA_BUFFER)?.subscriber()
            })
            .collect::<TResult<Vec<_>>>()?;
        let from_parent = match w.parent {
            Some(p) => {
                let children = self.wirings[p].children.len();
                let s =
                    Self::pubsub::<Wire<Down>>(&node, &format!("d/{p}"), 1, children, DATA_BUFFER)?;
                Some(s.subscriber()?)
            }
            None => None,
        };
        let commands =
            Self::pubsub::<Wire<CommandFrame>>(&node, &format!("c/{i}"), 1, 1, COMMAND_BUFFER)?
                .subscriber()?;
        let rep = Self::pubsub::<Wire<ReportFrame>>(&node, "r", n, 1, REPORT_BUFFER)?;
        let reports = Outlet {
            publisher: rep.publisher()?,
            bells: vec![(Self::event(&node, "w/ctl", n)?.notifier()?, ANY)],
        };
        let mine = Self::event(&node, &format!("w/{i}"), self.wake_notifiers(w))?;
        Ok(Iceoryx2Pcu {
            _node: node,
            up,
            down,
            from_children,
            from_parent,
            commands,
            reports,
            listener: mine.listener()?,
            fed: vec![false; w.children.len() + 2],
        })
    }

    fn control_ports(&self, pcus: usize) -> TResult<Iceoryx2Control> {
        let node = self.node()?;
        let mut commands = Vec::with_capacity(pcus);
        for i in 0..pcus {
            let s =
                Self::pubsub::<Wire<CommandFrame>>(&node, &format!("c/{i}"), 1, 1, COMMAND_BUFFER)?;
            let notifiers = self.wake_notifiers(&self.wirings[i]);
            let ev = Self::event(&node, &format!("w/{i}"), notifiers)?;
            commands.push(Outlet {
                publisher: s.publisher()?,
                bells: vec![(ev.notifier()?, FROM_HANDLE)],
            });
        }
        let rep = Self::pubsub::<Wire<ReportFrame>>(&node, "r", pcus, 1, REPORT_BUFFER)?;
        let reports = rep.subscriber()?;
        let listener = Self::event(&node, "w/ctl", pcus)?.listener()?;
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

impl<T: std::fmt::Debug + ZeroCopySend + Copy> Named<Pub<T>> {
    fn send(&self, msg: T) -> TResult<()> {
        self.0.send_copy(msg).on("send", &self.1).map(|_| ())
    }
}

impl<T: std::fmt::Debug + ZeroCopySend + Copy> Named<Sub<T>> {
    /// Appends every queued message, mapped by `f`.
    fn drain<U>(&self, into: &mut Vec<U>, mut f: impl FnMut(T) -> TResult<U>) -> TResult<()> {
        while let Some(s) = self.0.receive().on("receive", &self.1)? {
            into.push(f(*s)?);
        }
        Ok(())
    }
}

/// A publisher and the notifiers that wake its subscribers, each with the
/// event id that names the port it feeds.
struct Outlet<T: std::fmt::Debug + ZeroCopySend + 'static> {
    publisher: Named<Pub<T>>,
    bells: Vec<(Named<Wake>, EventId)>,
}

impl<T: std::fmt::Debug + ZeroCopySend + Copy + 'static> Outlet<T> {
    /// Publishes `msg`, without waking anyone.
    fn post(&self, msg: T) -> TResult<()> {
        self.publisher.send(msg)
    }

    /// Wakes every subscriber.
    fn ring(&self) -> TResult<()> {
        for (n, id) in &self.bells {
            let r = n.0.notify_with_custom_event_id(*id);
            r.on("notify", &n.1)?;
        }
        Ok(())
    }

    /// Publishes `msg` and wakes every subscriber.
    fn send(&self, msg: T) -> TResult<()> {
        self.post(msg)?;
        self.ring()
    }
}

/// The wake-up id of a notifier that does not say which port it fed.
const ANY: EventId = EventId::new(0);

impl PcuPorts for Iceoryx2Pcu {
    fn send_up(&mut self, msg: &Up) -> TResult<()> {
        match &self.up {
            Some(o) => o.send(Wire(*msg)),
            None => Ok(()),
        }
    }

    fn send_down(&mut self, msg: &Down) -> TResult<()> {
        match &self.down {
            Some(o) => o.send(Wire(*msg)),
            None => Ok(()),
        }
    }

    fn report(&mut self, report: &FromPcu, wake: bool) -> TResult<()> {
        let frame = Wire(report.encode());
        if wake {
            self.reports.send(frame)
        } else {
            self.reports.post(frame)
        }
    }

    fn wait(&mut self, timeout: Duration, into: &mut Vec<Inbound>) -> TResult<()> {
        let fed = &mut self.fed;
        let mark = |e: iceoryx2::port::EventActivation| {
            if let Some(f) = fed.get_mut(e.id.as_value()) {
                *f = true;
            }
        };
        interruptible(self.listener.0.timed_wait(mark, timeout), &self.listener.1)?;
        // Commands are read at every wake-up: the handle posts some without
        // a notification (`ControlPorts::post`). Other data is sent before
        // its notification: a port that was not named holds nothing that an
        // earlier wake-up did not read.
        self.fed[0] = false;
        let commands = &self.commands.1;
        self.commands.drain(into, |f| {
            Command::decode(&f.0)
                .map(|c| Inbound::Command(Box::new(c)))
                .map_err(|source| TransportError::Decode {
                    service: commands.clone(),
                    source,
                })
        })?;
        for (port, sub) in self.from_children.iter().enumerate() {
            if std::mem::take(&mut self.fed[1 + port]) {
                sub.drain(into, |s| Ok(Inbound::Up { port, msg: s.0 }))?;
            }
        }
        let last = self.fed.len() - 1;
        if let Some(sub) = &self.from_parent {
            if std::mem::take(&mut self.fed[last]) {
                sub.drain(into, |s| Ok(Inbound::Down(s.0)))?;
            }
        }
        Ok(())
    }
}

/// A wait that a signal (Ctrl-C, which the program handles) cut short is a
/// wake-up with nothing new: the caller waits again until its deadline.
fn interruptible(
    r: Result<u64, iceoryx2::port::listener::ListenerWaitError>,
    service: &str,
) -> TResult<()> {
    match r {
        Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(()),
        other => other.map(|_| ()).on("wait", service),
    }
}

impl ControlPorts for Iceoryx2Control {
    fn command(&mut self, pcu: usize, cmd: &Command) -> TResult<()> {
        self.commands[pcu].send(Wire(cmd.encode()))
    }

    fn post(&mut self, pcu: usize, cmd: &Command) -> TResult<()> {
        self.commands[pcu].post(Wire(cmd.encode()))
    }

    fn wait(&mut self, timeout: Duration, into: &mut Vec<FromPcu>) -> TResult<()> {
        interruptible(
            self.listener.0.timed_wait(|_| {}, timeout),
            &self.listener.1,
        )?;
        let service = &self.reports.1;
        self.reports.drain(into, |f| {
            FromPcu::decode(&f.0).map_err(|source| TransportError::Decode {
                service: service.clone(),
                source,
            })
        })
    }
}
