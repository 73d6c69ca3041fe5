//! iceoryx2 inter-process shared-memory services (crate `iceoryx2` 0.10).
//!
//! Per worker `k`: `c/k` (the handle's commands to its PCUs, each addressed
//! to one) and the event service `w/k` that wakes it, notified by the
//! handle and by the workers of its neighbours, each notification naming
//! what it fed. Per PCU `i` whose parent runs in another worker: `u/i` (its
//! up messages; the parent's worker subscribes); per PCU with a child in
//! another worker: `d/i` (its down messages; each such child's worker
//! subscribes once, for all its children of `i`); per edge of a relative
//! task's coupled paths between two workers, one way: `x/i/j` (the coupled
//! messages of PCU `i` to its neighbour `j`). One service `r` carries
//! every worker's reports to the handle, woken through `w/ctl`.
//!
//! Each runtime has its own prefix and root path, so several runtimes and
//! several processes run at once without seeing each other; resources of a
//! process that died (SIGKILL) are cleaned by the next runtime's start.

use crate::error::{Malformed, On, Op, TResult, TransportError};
use crate::ports::{ControlPorts, Hop, Inbound, Sizes, Transport, Wiring, WorkerPorts};
use dpik_core::message::control::{CommandFrame, ReportFrame};
use dpik_core::{Command, Coupled, Down, FromPcu, Up};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

/// The shared-memory payload of a core message or of a control frame.
#[derive(Debug, Clone, Copy)]
#[repr(transparent)]
pub struct Wire<T>(pub T);
// SAFETY: Down is #[repr(C)] plain data (numbers only, no pointers, every
// bit pattern a value).
unsafe impl ZeroCopySend for Wire<Down> {}
// SAFETY: control frames are #[repr(C)] numbers only; every bit pattern
// is a valid value (decoding checks what they mean).
unsafe impl ZeroCopySend for Wire<CommandFrame> {}
// SAFETY: as above.
unsafe impl ZeroCopySend for Wire<ReportFrame> {}
// SAFETY: a PCU index and a command frame: numbers only.
unsafe impl ZeroCopySend for Wire<Addressed> {}

/// A command frame and the PCU it is for (a worker's command service
/// serves all its PCUs).
#[derive(Debug, Clone, Copy)]
#[repr(C)]
pub struct Addressed {
    /// The PCU's index in the network.
    pub pcu: u64,
    /// The command.
    pub frame: CommandFrame,
}

type Pub<T> = Publisher<ipc::Service, T, ()>;
type Sub<T> = Subscriber<ipc::Service, T, ()>;
type PortFactory<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;
type PubSubBuilder<T> = iceoryx2::service::builder::publish_subscribe::Builder<T, (), ipc::Service>;
type Wake = Notifier<ipc::Service>;
type CommandPub = Named<Pub<Wire<Addressed>>>;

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
    sizes: Sizes,
    /// Each PCU's part (the handle's side knows every PCU's).
    part: Vec<usize>,
    /// On a host other than the handle's: a shared lock on the runtime's
    /// `member.lock`, held while this worker is in the runtime (the kernel
    /// lets it go when the process dies).
    member: Option<std::fs::File>,
}

/// The lock file of a runtime's folder on a host other than the handle's.
const MEMBER_LOCK: &str = "member.lock";

/// `flock(2)` on `file`, without waiting; false if another holds a lock
/// that excludes it.
fn try_lock(file: &std::fs::File, exclusive: bool) -> bool {
    use std::os::fd::AsRawFd;
    let how = if exclusive {
        libc::LOCK_EX
    } else {
        libc::LOCK_SH
    };
    // SAFETY: flock on a file descriptor this File owns.
    unsafe { libc::flock(file.as_raw_fd(), how | libc::LOCK_NB) == 0 }
}

impl Iceoryx2 {
    /// A transport for the PCUs of `wirings`, isolated from every other
    /// runtime. Cleans first what dead processes left.
    pub fn new(wirings: &[Wiring]) -> TResult<Iceoryx2> {
        static COUNT: AtomicU64 = AtomicU64::new(0);
        quiet();
        sweep_dead();
        raise_fd_limit();
        let tag = format!(
            "{}-{}",
            std::process::id(),
            COUNT.fetch_add(1, Ordering::Relaxed)
        );
        let root = base_dir().join(&tag);
        make_dir(&root).map_err(|source| TransportError::Io {
            path: root.clone(),
            source,
        })?;
        Ok(Iceoryx2 {
            config: config_for(&tag, &root)?,
            tag,
            root,
            sizes: Sizes::of(wirings),
            part: wirings.iter().map(|w| w.part).collect(),
            member: None,
        })
    }

    /// The transport of a runtime that another process started (its tag):
    /// what a worker process opens.
    pub fn join(tag: &str, sizes: Sizes) -> TResult<Iceoryx2> {
        let root = base_dir().join(tag);
        if !root.is_dir() {
            return Err(TransportError::Io {
                path: root,
                source: std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    "no runtime of this tag is running",
                ),
            });
        }
        quiet();
        raise_fd_limit();
        Ok(Iceoryx2 {
            config: config_for(tag, &root)?,
            tag: tag.to_string(),
            root,
            sizes,
            part: Vec::new(),
            member: None,
        })
    }

    /// The transport that the workers of a runtime on a host other than
    /// the handle's share among themselves (its tag, from the handle): the
    /// first of them makes its folder. The handle's own folders are named
    /// after its process, and such a folder is not (a tag starting with
    /// `f`): a sweep for dead processes leaves it to [`Iceoryx2::leave`].
    pub fn join_far(tag: &str, sizes: Sizes) -> TResult<Iceoryx2> {
        let root = base_dir().join(tag);
        let io = |source| TransportError::Io {
            path: root.join(MEMBER_LOCK),
            source,
        };
        make_dir(&root).map_err(io)?;
        let member = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(root.join(MEMBER_LOCK))
            .map_err(io)?;
        if !try_lock(&member, false) {
            return Err(io(std::io::Error::new(
                std::io::ErrorKind::WouldBlock,
                "the runtime is ending on this host",
            )));
        }
        let mut t = Iceoryx2::join(tag, sizes)?;
        t.member = Some(member);
        Ok(t)
    }

    /// After a worker of another host than the handle's left its runtime
    /// (its ports and its [`Iceoryx2`] dropped): the last to leave (the
    /// only one that can lock `member.lock` alone; workers that died hold
    /// no lock) removes the runtime's files there.
    pub fn leave(tag: &str) {
        let root = base_dir().join(tag);
        let Ok(lock) = std::fs::File::open(root.join(MEMBER_LOCK)) else {
            return;
        };
        if try_lock(&lock, true) {
            remove_files(tag, &root);
        }
    }

    /// The runtime's tag (`<pid>-<n>`): its services' prefix and folder.
    pub fn tag(&self) -> &str {
        &self.tag
    }

    /// The sizes of its services.
    pub fn sizes(&self) -> Sizes {
        self.sizes
    }

    fn node(&self) -> TResult<Node<ipc::Service>> {
        // No signal handlers: Ctrl-C belongs to the program (the dpik CLI
        // stops the robot and finishes its log; Python raises
        // KeyboardInterrupt), not to the transport.
        NodeBuilder::new()
            .signal_handling_mode(iceoryx2::prelude::SignalHandlingMode::Disabled)
            .config(&self.config)
            .create::<ipc::Service>()
            .on(Op::CreateNode, &self.tag)
    }

    fn pubsub<T: std::fmt::Debug + ZeroCopySend>(
        node: &Node<ipc::Service>,
        service: &str,
        publishers: usize,
        subscribers: usize,
        buffer: usize,
    ) -> TResult<Service<T>> {
        Self::service_of(
            node,
            service,
            publishers,
            subscribers,
            buffer,
            |b: PubSubBuilder<T>| b.open_or_create(),
        )
    }

    /// A publish-subscribe service of messages of `u64` words, as many as
    /// each publisher says when it is created.
    fn words(node: &Node<ipc::Service>, service: &str) -> TResult<Service<[u64]>> {
        Self::service_of(
            node,
            service,
            1,
            1,
            DATA_BUFFER,
            |b: PubSubBuilder<[u64]>| b.open_or_create(),
        )
    }

    /// A publish-subscribe service of `T` (sized or a slice: `open` opens or
    /// creates it, the one step whose function differs between the two).
    fn service_of<T: std::fmt::Debug + IceoryxSend + ?Sized, E>(
        node: &Node<ipc::Service>,
        service: &str,
        publishers: usize,
        subscribers: usize,
        buffer: usize,
        open: impl Fn(PubSubBuilder<T>) -> Result<PortFactory<T>, E>,
    ) -> TResult<Service<T>>
    where
        E: std::error::Error + Send + Sync + 'static,
    {
        let name: ServiceName = service.try_into().on(Op::NameService, service)?;
        let factory = retry(&name, || {
            open(
                node.service_builder(&name)
                    .publish_subscribe::<T>()
                    .max_publishers(publishers)
                    .max_subscribers(subscribers.max(1))
                    .max_nodes(publishers + subscribers + 1)
                    .subscriber_max_buffer_size(buffer)
                    .history_size(0),
            )
        })?;
        Ok(Service {
            name: service.to_string(),
            factory,
        })
    }

    fn event(&self, node: &Node<ipc::Service>, service: &str, notifiers: usize) -> TResult<Event> {
        let name: ServiceName = service.try_into().on(Op::NameService, service)?;
        let factory = retry(&name, || {
            node.service_builder(&name)
                .event()
                .event_id_max_value(4 * self.sizes.pcus + 4)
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

    /// The event service that wakes worker `part`: notified by the handle
    /// and by one notifier of each neighbouring worker.
    fn wake_of(&self, node: &Node<ipc::Service>, part: usize) -> TResult<Event> {
        self.event(node, &format!("w/{part}"), self.sizes.neighbours + 1)
    }

    fn reports(&self, node: &Node<ipc::Service>) -> TResult<Service<Wire<ReportFrame>>> {
        // Reports one worker may have queued for the handle: a tick's and a
        // pose pass's per PCU, and an acknowledgement per command in flight
        // (the handle keeps at most COMMAND_BUFFER in flight).
        let buffer = 2 * self.sizes.largest_part + COMMAND_BUFFER + 16;
        Self::pubsub(node, "r", self.sizes.parts, 1, buffer)
    }

    /// The coupled messages of PCU `from` to its neighbour `to`.
    fn coupled_service(
        node: &Node<ipc::Service>,
        from: usize,
        to: usize,
    ) -> TResult<Service<[u64]>> {
        Self::words(node, &format!("x/{from}/{to}"))
    }

    /// The up messages of PCU `from`.
    fn up_service(node: &Node<ipc::Service>, from: usize) -> TResult<Service<[u64]>> {
        Self::words(node, &format!("u/{from}"))
    }

    /// Words of an up message of the network's levels.
    fn up_words(&self) -> usize {
        Up::words(self.sizes.levels)
    }

    /// Words of a coupled message of the network's levels, with its hop.
    fn coupled_words(&self) -> usize {
        1 + Coupled::wire_size(self.sizes.levels) / 8
    }

    fn down_service(&self, node: &Node<ipc::Service>, pcu: usize) -> TResult<Service<Wire<Down>>> {
        Self::pubsub(
            node,
            &format!("d/{pcu}"),
            1,
            self.sizes.neighbours,
            DATA_BUFFER,
        )
    }
}

/// iceoryx2 warns while it cleans what a killed process left; errors stay
/// visible (IOX2_LOG_LEVEL overrides).
fn quiet() {
    static LOG: std::sync::Once = std::sync::Once::new();
    LOG.call_once(|| set_log_level_from_env_or(LogLevel::Error));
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
    f().on(Op::OpenService, &name.to_string())
}

/// A publish-subscribe service and its name (for errors).
struct Service<T: std::fmt::Debug + IceoryxSend + ?Sized> {
    name: String,
    factory: PortFactory<T>,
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
            n.on(Op::CreateNotifier, &self.name)?,
            self.name.clone(),
        ))
    }

    fn listener(&self) -> TResult<Named<Listener<ipc::Service>>> {
        let l = self.factory.listener_builder().create();
        Ok(Named(
            l.on(Op::CreateListener, &self.name)?,
            self.name.clone(),
        ))
    }
}

/// A port and the name of its service (for errors).
struct Named<T>(T, String);

impl Service<[u64]> {
    /// A publisher of slices of `len` words.
    fn slice_publisher(&self, len: usize) -> TResult<Named<Pub<[u64]>>> {
        let p = self
            .factory
            .publisher_builder()
            .initial_max_slice_len(len)
            .create();
        Ok(Named(
            p.on(Op::CreatePublisher, &self.name)?,
            self.name.clone(),
        ))
    }
}

impl Named<Pub<[u64]>> {
    /// Publishes `words` (copied into a sample of their length).
    fn send_words(&self, words: &[u64]) -> TResult<()> {
        let sample = self
            .0
            .loan_slice_uninit(words.len())
            .on(Op::Send, &self.1)?;
        sample
            .write_from_slice(words)
            .send()
            .on(Op::Send, &self.1)
            .map(|_| ())
    }
}

impl Named<Sub<[u64]>> {
    /// Appends every queued message, mapped by `f` from its words.
    fn drain_words<U>(
        &self,
        into: &mut Vec<U>,
        mut f: impl FnMut(&[u64]) -> TResult<U>,
    ) -> TResult<()> {
        while let Some(s) = self.0.receive().on(Op::Receive, &self.1)? {
            into.push(f(&s)?);
        }
        Ok(())
    }
}

impl<T: std::fmt::Debug + IceoryxSend + ?Sized> Service<T> {
    fn publisher(&self) -> TResult<Named<Pub<T>>> {
        let p = self.factory.publisher_builder().create();
        Ok(Named(
            p.on(Op::CreatePublisher, &self.name)?,
            self.name.clone(),
        ))
    }

    fn subscriber(&self) -> TResult<Named<Sub<T>>> {
        let s = self.factory.subscriber_builder().create();
        Ok(Named(
            s.on(Op::CreateSubscriber, &self.name)?,
            self.name.clone(),
        ))
    }
}

/// The event id that tells a worker what was fed: 0 for the handle's
/// commands, `1 + 4i` for PCU `i`'s up message, `2 + 4i` for its down
/// message, `3 + 4i` for its coupled message up, `4 + 4i` for the coupled
/// message down to it. A woken worker then reads only those services.
const FROM_HANDLE: EventId = EventId::new(0);
fn up_from(pcu: usize) -> EventId {
    EventId::new(1 + 4 * pcu)
}
fn down_from(pcu: usize) -> EventId {
    EventId::new(2 + 4 * pcu)
}
fn coupled_up_from(pcu: usize) -> EventId {
    EventId::new(3 + 4 * pcu)
}
fn coupled_down_to(pcu: usize) -> EventId {
    EventId::new(4 + 4 * pcu)
}

fn config_for(tag: &str, root: &std::path::Path) -> TResult<Config> {
    let mut c = Config::default();
    let prefix = format!("dpik_{}_", tag.replace('-', "_"));
    c.global.prefix = FileName::new(prefix.as_bytes()).on(Op::SetPrefix, &prefix)?;
    let mut root_s = root.display().to_string();
    root_s.push('/');
    c.global
        .set_root_path(&Path::new(root_s.as_bytes()).on(Op::SetRootPath, &root_s)?);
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

/// Removes the files of runtimes whose process is gone. Each runtime's
/// files are its root folder and its prefix in /dev/shm, and nothing of a
/// dead process uses them: removing them is the whole cleanup (iceoryx2's
/// per-node stale-resource walk would take about 15 ms a file).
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
        remove_files(&name, &d.path());
    }
}

/// Makes a runtime's folder `root` in the base folder. A runtime that ends
/// removes the base folder when it leaves it empty, maybe between this
/// one's making of the base and of `root`: then again.
fn make_dir(root: &std::path::Path) -> std::io::Result<()> {
    let mut made = std::fs::create_dir_all(root);
    for _ in 0..3 {
        match &made {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                made = std::fs::create_dir_all(root);
            }
            _ => break,
        }
    }
    made
}

/// Removes a runtime's folder and shared memory, and the base folder if no
/// other runtime's is left in it (nothing of dpik stays in the temp
/// folder).
fn remove_files(tag: &str, root: &std::path::Path) {
    let _ = std::fs::remove_dir_all(root);
    // Fails, as it should, while another runtime has its folder there.
    let _ = std::fs::remove_dir(base_dir());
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

/// A subscription of a worker to a neighbouring worker's PCU.
enum Inlet {
    /// Child `from`'s up messages, for its parent `to` on port `port`: their
    /// words ([`Up::write_words`]).
    Up {
        sub: Named<Sub<[u64]>>,
        to: usize,
        port: usize,
    },
    /// A parent's down messages, for its children `to` in this worker.
    Down {
        sub: Named<Sub<Wire<Down>>>,
        to: Vec<usize>,
    },
    /// The coupled messages of PCU `from` to its neighbour `to`: the hop's
    /// code, then the message's words ([`Coupled::bytes`]).
    Coupled {
        sub: Named<Sub<[u64]>>,
        from: usize,
        to: usize,
    },
}

/// One worker's iceoryx2 ports.
pub struct Iceoryx2Worker {
    _node: Node<ipc::Service>,
    /// Per PCU whose parent is in another worker.
    up: HashMap<usize, Outlet<[u64]>>,
    /// Per PCU with a child in another worker.
    down: HashMap<usize, Outlet<Wire<Down>>>,
    /// Per edge of a coupled path to another worker: (from, to).
    coupled: HashMap<(usize, usize), Outlet<[u64]>>,
    /// The network's priority levels: the words of its messages.
    levels: usize,
    /// A message's words, before they are copied into a sample.
    words: Vec<u64>,
    /// One notifier per neighbouring worker, shared by the outlets.
    bells: Vec<Named<Wake>>,
    inlets: Vec<Inlet>,
    /// Event id → inlet.
    by_event: HashMap<usize, usize>,
    commands: Named<Sub<Wire<Addressed>>>,
    reports: Named<Pub<Wire<ReportFrame>>>,
    handle_bell: Named<Wake>,
    listener: Named<Listener<ipc::Service>>,
    /// Which inlets the last wake-up named.
    fed: Vec<bool>,
}

/// The handle's iceoryx2 ports.
pub struct Iceoryx2Control {
    _node: Node<ipc::Service>,
    /// Each PCU's worker.
    part: Vec<usize>,
    /// Per worker: its command service and the notifier that wakes it.
    commands: Vec<(CommandPub, Named<Wake>)>,
    reports: Named<Sub<Wire<ReportFrame>>>,
    listener: Named<Listener<ipc::Service>>,
}

const DATA_BUFFER: usize = 4;
/// Commands the handle keeps in flight at most (each worker's command
/// service holds as many).
pub const COMMAND_BUFFER: usize = 32;

impl Transport for Iceoryx2 {
    type Worker = Iceoryx2Worker;
    type Control = Iceoryx2Control;

    fn worker_ports(&self, part: usize, pcus: &[Wiring]) -> TResult<Iceoryx2Worker> {
        let node = self.node()?;
        // One notifier per neighbouring worker.
        let mut bell_of: HashMap<usize, usize> = HashMap::new();
        let mut bells = Vec::new();
        let mut bell = |k: usize| -> TResult<usize> {
            if let Some(&b) = bell_of.get(&k) {
                return Ok(b);
            }
            bells.push(self.wake_of(&node, k)?.notifier()?);
            bell_of.insert(k, bells.len() - 1);
            Ok(bells.len() - 1)
        };
        let mut up = HashMap::new();
        let mut down = HashMap::new();
        let mut inlets = Vec::new();
        let mut by_event = HashMap::new();
        let mut down_inlet: HashMap<usize, usize> = HashMap::new();
        let mut coupled = HashMap::new();
        for w in pcus {
            let i = w.pcu;
            // Each coupled edge to another worker, both ways: what `i` sends
            // `to`, and what `to` sends `i`.
            for (to, k) in w.coupled_edges() {
                if k == part {
                    continue;
                }
                let (sent, taken) = if w.parent == Some(to) {
                    (coupled_up_from(i), coupled_down_to(i))
                } else {
                    (coupled_down_to(to), coupled_up_from(to))
                };
                let s = Self::coupled_service(&node, i, to)?;
                coupled.insert(
                    (i, to),
                    Outlet {
                        publisher: s.slice_publisher(self.coupled_words())?,
                        bells: vec![(bell(k)?, sent)],
                    },
                );
                let sub = Self::coupled_service(&node, to, i)?.subscriber()?;
                inlets.push(Inlet::Coupled {
                    sub,
                    from: to,
                    to: i,
                });
                by_event.insert(taken.as_value(), inlets.len() - 1);
            }
            if let (Some(p), Some(k)) = (w.parent, w.parent_part) {
                if k != part {
                    let s = Self::up_service(&node, i)?;
                    up.insert(
                        i,
                        Outlet {
                            publisher: s.slice_publisher(self.up_words())?,
                            bells: vec![(bell(k)?, up_from(i))],
                        },
                    );
                    // The parent's down messages, once for all its children here.
                    match down_inlet.get(&p) {
                        Some(&d) => {
                            if let Inlet::Down { to, .. } = &mut inlets[d] {
                                to.push(i);
                            }
                        }
                        None => {
                            let sub = self.down_service(&node, p)?.subscriber()?;
                            inlets.push(Inlet::Down { sub, to: vec![i] });
                            down_inlet.insert(p, inlets.len() - 1);
                            by_event.insert(down_from(p).as_value(), inlets.len() - 1);
                        }
                    }
                }
            }
            let mut remote: Vec<usize> = Vec::new();
            for (port, (&c, &k)) in w.children.iter().zip(&w.child_parts).enumerate() {
                if k == part {
                    continue;
                }
                let s = Self::up_service(&node, c)?;
                inlets.push(Inlet::Up {
                    sub: s.subscriber()?,
                    to: i,
                    port,
                });
                by_event.insert(up_from(c).as_value(), inlets.len() - 1);
                if !remote.contains(&k) {
                    remote.push(k);
                }
            }
            if !remote.is_empty() {
                let s = self.down_service(&node, i)?;
                let bells = remote
                    .into_iter()
                    .map(|k| Ok((bell(k)?, down_from(i))))
                    .collect::<TResult<Vec<_>>>()?;
                down.insert(
                    i,
                    Outlet {
                        publisher: s.publisher()?,
                        bells,
                    },
                );
            }
        }
        let commands =
            Self::pubsub::<Wire<Addressed>>(&node, &format!("c/{part}"), 1, 1, COMMAND_BUFFER)?
                .subscriber()?;
        let reports = self.reports(&node)?.publisher()?;
        let handle_bell = self.event(&node, "w/ctl", self.sizes.parts)?.notifier()?;
        let listener = self.wake_of(&node, part)?.listener()?;
        let fed = vec![false; inlets.len()];
        Ok(Iceoryx2Worker {
            _node: node,
            up,
            down,
            coupled,
            levels: self.sizes.levels,
            words: Vec::with_capacity(self.up_words().max(self.coupled_words())),
            bells,
            inlets,
            by_event,
            commands,
            reports,
            handle_bell,
            listener,
            fed,
        })
    }

    fn control_ports(&self) -> TResult<Iceoryx2Control> {
        let node = self.node()?;
        let mut commands = Vec::with_capacity(self.sizes.parts);
        for k in 0..self.sizes.parts {
            let s =
                Self::pubsub::<Wire<Addressed>>(&node, &format!("c/{k}"), 1, 1, COMMAND_BUFFER)?;
            commands.push((s.publisher()?, self.wake_of(&node, k)?.notifier()?));
        }
        let reports = self.reports(&node)?.subscriber()?;
        let listener = self.event(&node, "w/ctl", self.sizes.parts)?.listener()?;
        Ok(Iceoryx2Control {
            _node: node,
            part: self.part.clone(),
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
        self.0.send_copy(msg).on(Op::Send, &self.1).map(|_| ())
    }
}

impl<T: std::fmt::Debug + ZeroCopySend + Copy> Named<Sub<T>> {
    /// Appends every queued message, mapped by `f`.
    fn drain<U>(&self, into: &mut Vec<U>, mut f: impl FnMut(T) -> TResult<U>) -> TResult<()> {
        while let Some(s) = self.0.receive().on(Op::Receive, &self.1)? {
            into.push(f(*s)?);
        }
        Ok(())
    }
}

/// A publisher and the notifiers (indices into the worker's bells) that
/// wake its subscribers, each with the event id that names what it fed.
struct Outlet<T: std::fmt::Debug + IceoryxSend + ?Sized + 'static> {
    publisher: Named<Pub<T>>,
    bells: Vec<(usize, EventId)>,
}

impl Outlet<[u64]> {
    /// Publishes `words` and wakes every subscriber.
    fn send_words(&self, words: &[u64], bells: &[Named<Wake>]) -> TResult<()> {
        self.publisher.send_words(words)?;
        for &(b, id) in &self.bells {
            ring(&bells[b], id)?;
        }
        Ok(())
    }
}

impl<T: std::fmt::Debug + ZeroCopySend + Copy + 'static> Outlet<T> {
    /// Publishes `msg` and wakes every subscriber.
    fn send(&self, msg: T, bells: &[Named<Wake>]) -> TResult<()> {
        self.publisher.send(msg)?;
        for &(b, id) in &self.bells {
            ring(&bells[b], id)?;
        }
        Ok(())
    }
}

fn ring(bell: &Named<Wake>, id: EventId) -> TResult<()> {
    bell.0
        .notify_with_custom_event_id(id)
        .on(Op::Notify, &bell.1)
        .map(|_| ())
}

impl WorkerPorts for Iceoryx2Worker {
    fn send_up(&mut self, from: usize, msg: &Up) -> TResult<()> {
        match self.up.get(&from) {
            Some(o) => {
                self.words.resize(Up::words(self.levels), 0);
                msg.write_words(self.levels, &mut self.words);
                o.send_words(&self.words, &self.bells)
            }
            None => Ok(()),
        }
    }

    fn send_down(&mut self, from: usize, msg: &Down) -> TResult<()> {
        match self.down.get(&from) {
            Some(o) => o.send(Wire(*msg), &self.bells),
            None => Ok(()),
        }
    }

    fn send_coupled(&mut self, from: usize, to: usize, hop: Hop, msg: &Coupled) -> TResult<()> {
        match self.coupled.get(&(from, to)) {
            Some(o) => {
                self.words.clear();
                self.words.push(u64::from(hop.code()));
                self.words.extend_from_slice(msg.words(self.levels));
                o.send_words(&self.words, &self.bells)
            }
            None => Ok(()),
        }
    }

    fn report(&mut self, report: &FromPcu) -> TResult<()> {
        self.reports.send(Wire(report.encode()))
    }

    fn wake_handle(&mut self) -> TResult<()> {
        ring(&self.handle_bell, FROM_HANDLE)
    }

    fn wait(&mut self, timeout: Duration, into: &mut Vec<(usize, Inbound)>) -> TResult<()> {
        let (fed, by_event) = (&mut self.fed, &self.by_event);
        let mark = |e: iceoryx2::port::EventActivation| {
            if let Some(&k) = by_event.get(&e.id.as_value()) {
                fed[k] = true;
            }
        };
        interruptible(
            timed_wait(&self.listener.0, mark, timeout),
            &self.listener.1,
        )?;
        self.take(into)
    }
}

impl Iceoryx2Worker {
    /// The descriptor that is readable while a notification waits.
    pub fn fd(&self) -> std::os::fd::RawFd {
        // SAFETY: only polled; the listener keeps owning it.
        unsafe { self.listener.0.file_descriptor().native_handle() }
    }

    /// Appends what arrived, without waiting.
    pub fn collect(&mut self, into: &mut Vec<(usize, Inbound)>) -> TResult<()> {
        let (fed, by_event) = (&mut self.fed, &self.by_event);
        let mark = |e: iceoryx2::port::EventActivation| {
            if let Some(&k) = by_event.get(&e.id.as_value()) {
                fed[k] = true;
            }
        };
        interruptible(self.listener.0.try_wait(mark), &self.listener.1)?;
        self.take(into)
    }

    /// Takes the commands and what the notifications named.
    fn take(&mut self, into: &mut Vec<(usize, Inbound)>) -> TResult<()> {
        let commands = &self.commands.1;
        self.commands.drain(into, |f| {
            let c = Command::decode(&f.0.frame).map_err(|e| TransportError::Decode {
                service: commands.clone(),
                reason: Malformed::Content(e),
            })?;
            Ok((f.0.pcu as usize, Inbound::Command(Box::new(c))))
        })?;
        for (k, inlet) in self.inlets.iter().enumerate() {
            if !std::mem::take(&mut self.fed[k]) {
                continue;
            }
            match inlet {
                Inlet::Up { sub, to, port } => sub.drain_words(into, |s| {
                    let msg = Up::from_words(s).map_err(|e| TransportError::Decode {
                        service: sub.1.clone(),
                        reason: Malformed::Content(e),
                    })?;
                    Ok((*to, Inbound::Up { port: *port, msg }))
                })?,
                Inlet::Down { sub, to } => {
                    let start = into.len();
                    sub.drain(into, |s| Ok((to[0], Inbound::Down(s.0))))?;
                    // The same message for every other child of that parent here.
                    for i in start..into.len() {
                        let (_, m) = into[i].clone();
                        into.extend(to[1..].iter().map(|&c| (c, m.clone())));
                    }
                }
                Inlet::Coupled { sub, from, to } => {
                    let service = &sub.1;
                    sub.drain_words(into, |s| {
                        let bad = |what: String| TransportError::Decode {
                            service: service.clone(),
                            reason: Malformed::Frame(what),
                        };
                        let (&code, words) = s
                            .split_first()
                            .ok_or_else(|| bad("an empty coupled message".into()))?;
                        let hop = u32::try_from(code).ok().and_then(Hop::of_code);
                        let hop = hop.ok_or_else(|| bad(format!("an unknown hop {code}")))?;
                        let msg = Coupled::from_words(words).ok_or_else(|| {
                            bad(format!("a coupled message of {} words", words.len()))
                        })?;
                        let msg = Box::new(msg);
                        Ok((
                            *to,
                            Inbound::Coupled {
                                from: *from,
                                hop,
                                msg,
                            },
                        ))
                    })?
                }
            }
        }
        Ok(())
    }
}

/// A wait that a signal (Ctrl-C, which the program handles) cut short is a
/// wake-up with nothing new: the caller waits again until its deadline.
/// Waits up to `timeout` for notifications; a zero timeout only polls
/// (iceoryx2's timed wait would take it as "no timeout" on its socket).
fn timed_wait<F: FnMut(iceoryx2::port::EventActivation)>(
    listener: &Listener<ipc::Service>,
    callback: F,
    timeout: Duration,
) -> Result<u64, iceoryx2::port::listener::ListenerWaitError> {
    if timeout.is_zero() {
        listener.try_wait(callback)
    } else {
        listener.timed_wait(callback, timeout)
    }
}

fn interruptible(
    r: Result<u64, iceoryx2::port::listener::ListenerWaitError>,
    service: &str,
) -> TResult<()> {
    match r {
        Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(()),
        other => other.map(|_| ()).on(Op::Wait, service),
    }
}

impl Iceoryx2Control {
    /// Takes the queued reports.
    fn take(&mut self, into: &mut Vec<FromPcu>) -> TResult<()> {
        let service = &self.reports.1;
        self.reports.drain(into, |f| {
            FromPcu::decode(&f.0).map_err(|e| TransportError::Decode {
                service: service.clone(),
                reason: Malformed::Content(e),
            })
        })
    }

    /// The descriptor that is readable while a notification waits.
    pub fn fd(&self) -> std::os::fd::RawFd {
        // SAFETY: only polled; the listener keeps owning it.
        unsafe { self.listener.0.file_descriptor().native_handle() }
    }

    /// Appends the reports that arrived, without waiting.
    pub fn collect(&mut self, into: &mut Vec<FromPcu>) -> TResult<()> {
        interruptible(self.listener.0.try_wait(|_| {}), &self.listener.1)?;
        self.take(into)
    }

    fn send(&self, pcu: usize, cmd: &Command, wake: bool) -> TResult<()> {
        let (publisher, bell) = &self.commands[self.part[pcu]];
        let frame = Addressed {
            pcu: pcu as u64,
            frame: cmd.encode(),
        };
        publisher.send(Wire(frame))?;
        if wake {
            ring(bell, FROM_HANDLE)?;
        }
        Ok(())
    }
}

impl ControlPorts for Iceoryx2Control {
    fn command(&mut self, pcu: usize, cmd: &Command) -> TResult<()> {
        self.send(pcu, cmd, true)
    }

    fn post(&mut self, pcu: usize, cmd: &Command) -> TResult<()> {
        self.send(pcu, cmd, false)
    }

    fn wake(&mut self, pcu: usize) -> TResult<()> {
        ring(&self.commands[self.part[pcu]].1, FROM_HANDLE)
    }

    fn wait(&mut self, timeout: Duration, into: &mut Vec<FromPcu>) -> TResult<()> {
        interruptible(
            timed_wait(&self.listener.0, |_| {}, timeout),
            &self.listener.1,
        )?;
        self.take(into)
    }
}
