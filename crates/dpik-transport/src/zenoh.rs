//! Zenoh between hosts (crate `zenoh` 1.x, peer mode with explicit
//! endpoints, no multicast scouting).
//!
//! Per worker `k`: one key ([`keys::worker_inbox`]) carries everything sent to it —
//! the handle's commands, its PCUs' up messages from children in other
//! workers, down messages from parents in other workers, a relative task's
//! coupled messages from neighbours in other workers — each with a 12-byte
//! header (kind, PCU, port or sender and hop) before the message's own
//! bytes, which are those of the fixed-size `#[repr(C)]` message (176 B
//! down) or of the network's priority levels of it (an up message's words,
//! 264 B with one level and 240 B more per level; a coupled message's
//! first levels, 1 KB with one level): the tick's bytes per message do not
//! change. `dpik/<tag>/r` carries every
//! worker's reports to the handle, those of one round of the worker in one
//! sample; `dpik/<tag>/alive/<k>` is worker `k`'s
//! liveliness token. Every host runs the same build of dpik (the messages'
//! bytes are their in-memory layout).

use crate::error::{Malformed, Op, TResult, TransportError};
use crate::keys;
use crate::poll::{wait_any, Inbox};
use crate::ports::{ControlPorts, Hop, Inbound, Transport, Wiring, WorkerPorts};
use dpik_core::message::control::{CommandFrame, ReportFrame};
use dpik_core::{Command, Coupled, Down, FromPcu, Up};
use std::collections::HashMap;
use std::os::fd::RawFd;
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::{Session, Wait};

/// A Zenoh call that failed: what, on which key, and Zenoh's error.
fn failed<'a>(op: Op, key: &'a str) -> impl FnOnce(zenoh::Error) -> TransportError + 'a {
    move |e| TransportError::Zenoh {
        op,
        key: key.to_string(),
        message: e.to_string(),
    }
}

/// A Zenoh session's configuration: peer mode, these endpoints, no
/// multicast scouting (peers learn each other's endpoints by gossip through
/// those they connect to).
pub fn config(listen: &[String], connect: &[String]) -> TResult<zenoh::Config> {
    config_as(Mode::Peer, listen, connect)
}

/// What a Zenoh session is to the others.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Talks to the peers it learns of directly.
    Peer,
    /// Routes for the clients connected to it (and talks to peers).
    Router,
    /// Talks through the router it connects to.
    Client,
}

/// [`config`] in `mode`.
pub fn config_as(mode: Mode, listen: &[String], connect: &[String]) -> TResult<zenoh::Config> {
    let mut c = zenoh::Config::default();
    let json = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    let mode = match mode {
        Mode::Peer => "\"peer\"",
        Mode::Router => "\"router\"",
        Mode::Client => "\"client\"",
    };
    for (key, value) in [
        ("mode", mode.to_string()),
        ("scouting/multicast/enabled", "false".to_string()),
        ("listen/endpoints", json(listen)),
        ("connect/endpoints", json(connect)),
    ] {
        c.insert_json5(key, &value)
            .map_err(|e| TransportError::Zenoh {
                op: Op::Configure,
                key: format!("{key} = {value}"),
                message: e.to_string(),
            })?;
    }
    Ok(c)
}

/// Opens a Zenoh session (a peer) on these endpoints.
pub fn open(listen: &[String], connect: &[String]) -> TResult<Session> {
    open_as(Mode::Peer, listen, connect)
}

/// Opens a Zenoh session in `mode` on these endpoints.
pub fn open_as(mode: Mode, listen: &[String], connect: &[String]) -> TResult<Session> {
    let what = format!("{mode:?}: listen {listen:?}, connect {connect:?}");
    zenoh::open(config_as(mode, listen, connect)?)
        .wait()
        .map_err(|e| TransportError::Zenoh {
            op: Op::OpenSession,
            key: what,
            message: e.to_string(),
        })
}

/// The kinds of what a worker's key carries.
const COMMAND: u32 = 0;
const UP: u32 = 1;
const DOWN: u32 = 2;
/// A coupled message: the header's third word is its sender and hop
/// (`from · 4 + hop`), its second the PCU it is for.
const COUPLED: u32 = 3;
const HEADER: usize = 12;

/// The bytes of a fixed-size message.
fn bytes_of<T: Copy>(header: [u32; 3], msg: &T) -> Vec<u8> {
    // SAFETY: T is one of Down, CommandFrame, ReportFrame: #[repr(C)],
    // numbers only, without padding (their sizes are the sums of their
    // fields'), so every byte is initialized.
    let raw = unsafe {
        std::slice::from_raw_parts((msg as *const T).cast::<u8>(), std::mem::size_of::<T>())
    };
    sample(header, raw)
}

/// A sample: the header, then `body`.
fn sample(header: [u32; 3], body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER + body.len());
    for h in header {
        out.extend_from_slice(&h.to_le_bytes());
    }
    out.extend_from_slice(body);
    out
}

/// The bytes of an up message of `levels` levels ([`Up::write_words`]).
fn up_bytes(header: [u32; 3], msg: &Up, levels: usize) -> Vec<u8> {
    let mut words = [0; Up::words(dpik_core::MAX_LEVELS)];
    let words = &mut words[..Up::words(levels)];
    msg.write_words(levels, words);
    let mut out = sample(header, &[]);
    for w in words {
        out.extend_from_slice(&w.to_ne_bytes());
    }
    out
}

/// A fixed-size message from its bytes, if there are exactly enough.
fn from_bytes<T: Copy>(raw: &[u8]) -> Option<T> {
    (raw.len() == std::mem::size_of::<T>()).then(|| {
        // SAFETY: the length is checked; every bit pattern of these
        // numbers-only types is a value (decoding checks what it means).
        unsafe { std::ptr::read_unaligned(raw.as_ptr().cast::<T>()) }
    })
}

/// A sample between workers: a header `[kind, pcu, port]` (little-endian
/// u32), then one fixed-size frame. Gives the PCU it is for (for a down
/// message: the PCU that sent it, whose children take it) and what it
/// carries. Any bytes give a sample or an error, never a panic.
pub fn decode_sample(raw: &[u8]) -> Result<(usize, Inbound), Malformed> {
    let bad = |what: &str| Malformed::Frame(format!("{what} ({} bytes)", raw.len()));
    let [kind, pcu, port] = header(raw).ok_or_else(|| bad("no header"))?;
    let body = &raw[HEADER..];
    let (pcu, port) = (pcu as usize, port as usize);
    let inbound = match kind {
        COMMAND => {
            let frame: CommandFrame = from_bytes(body).ok_or_else(|| bad("a short command"))?;
            Inbound::Command(Box::new(
                Command::decode(&frame).map_err(Malformed::Content)?,
            ))
        }
        UP => {
            if !body.len().is_multiple_of(8) {
                return Err(bad("an up message of no whole number of words"));
            }
            let words: Vec<u64> = body
                .chunks_exact(8)
                .map(|b| u64::from_ne_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
                .collect();
            Inbound::Up {
                port,
                msg: Up::from_words(&words).map_err(Malformed::Content)?,
            }
        }
        DOWN => Inbound::Down(from_bytes(body).ok_or_else(|| bad("a short down message"))?),
        COUPLED => Inbound::Coupled {
            from: port / 4,
            hop: Hop::of_code((port % 4) as u32).ok_or_else(|| bad("an unknown hop"))?,
            msg: Box::new(
                Coupled::from_bytes(body)
                    .ok_or_else(|| bad("a coupled message of no number of levels"))?,
            ),
        },
        _ => return Err(bad("an unknown kind")),
    };
    Ok((pcu, inbound))
}

/// A worker's round of reports to the handle: a header whose second word
/// is the count, then that many report frames.
pub fn decode_reports(raw: &[u8], into: &mut Vec<FromPcu>) -> Result<(), Malformed> {
    let size = std::mem::size_of::<ReportFrame>();
    let count = header(raw).map_or(0, |h| h[1] as usize);
    if count == 0 || Some(raw.len()) != count.checked_mul(size).and_then(|n| n.checked_add(HEADER))
    {
        return Err(Malformed::Frame(format!(
            "{count} reports in {} bytes",
            raw.len()
        )));
    }
    for chunk in raw[HEADER..].chunks_exact(size) {
        // Each chunk is a frame's size: it decodes.
        let Some(frame) = from_bytes::<ReportFrame>(chunk) else {
            continue;
        };
        into.push(FromPcu::decode(&frame).map_err(Malformed::Content)?);
    }
    Ok(())
}

/// The transport error of bytes that came on `key` and do not decode.
fn undecodable(reason: Malformed, key: &str) -> TransportError {
    TransportError::Decode {
        service: key.to_string(),
        reason,
    }
}

fn header(raw: &[u8]) -> Option<[u32; 3]> {
    let h = raw.get(..HEADER)?;
    let word = |i: usize| u32::from_le_bytes([h[i], h[i + 1], h[i + 2], h[i + 3]]);
    Some([word(0), word(4), word(8)])
}

/// The Zenoh transport of one runtime, on a session of this process.
pub struct Zenoh {
    session: Session,
    tag: String,
    /// Each PCU's part (the handle's side knows every PCU's).
    part: Vec<usize>,
    parts: usize,
}

impl Zenoh {
    /// A transport for the runtime `tag` on `session`; `part` (the handle's
    /// side): each PCU's part; `parts`: how many.
    pub fn new(session: Session, tag: &str, part: Vec<usize>, parts: usize) -> Zenoh {
        Zenoh {
            session,
            tag: tag.to_string(),
            part,
            parts,
        }
    }

    /// The runtime's tag.
    pub fn tag(&self) -> &str {
        &self.tag
    }

    /// The handle's liveliness key: its workers leave when it goes.
    pub fn handle_key(&self) -> String {
        keys::handle(&self.tag)
    }

    /// Worker `part`'s liveliness key.
    pub fn alive_key(&self, part: usize) -> String {
        keys::worker_alive(&self.tag, part)
    }

    fn publisher(&self, key: String) -> TResult<Publisher<'static>> {
        self.session
            .declare_publisher(key.clone())
            .wait()
            .map_err(failed(Op::DeclarePublisher, &key))
    }

    /// A subscription whose samples' bytes the receiving callback queues in
    /// an inbox, ringing its bell.
    fn subscriber(&self, key: String) -> TResult<Subscription> {
        let inbox = Arc::new(Inbox::new().map_err(|e| TransportError::Zenoh {
            op: Op::MakeEventfd,
            key: key.clone(),
            message: e.to_string(),
        })?);
        let queued = inbox.clone();
        let sub = self
            .session
            .declare_subscriber(key.clone())
            .callback(move |s| queued.put(s.payload().to_bytes().into_owned()))
            .wait()
            .map_err(failed(Op::DeclareSubscriber, &key))?;
        Ok(Subscription {
            inbox,
            key,
            _sub: sub,
        })
    }

    /// The workers alive now (their liveliness tokens), by part.
    pub fn alive(&self, within: Duration) -> Vec<bool> {
        let mut alive = vec![false; self.parts];
        let key = keys::workers_alive(&self.tag);
        if let Ok(replies) = self.session.liveliness().get(key).timeout(within).wait() {
            while let Ok(Some(r)) = replies.recv_timeout(within) {
                if let Ok(s) = r.into_result() {
                    let k = s
                        .key_expr()
                        .as_str()
                        .rsplit('/')
                        .next()
                        .and_then(|p| p.parse().ok());
                    if let Some(a) = k.and_then(|k: usize| alive.get_mut(k)) {
                        *a = true;
                    }
                }
            }
        }
        alive
    }
}

/// A subscription and what its callback queued.
pub struct Subscription {
    inbox: Arc<Inbox>,
    key: String,
    _sub: Subscriber<()>,
}

impl Subscription {
    /// Blocks until something is queued or `timeout` passes; takes it.
    fn wait(&self, timeout: Duration) -> TResult<std::collections::VecDeque<Vec<u8>>> {
        wait_any(&[self.inbox.bell.fd()], timeout).map_err(|e| TransportError::Zenoh {
            op: Op::Wait,
            key: self.key.clone(),
            message: e.to_string(),
        })?;
        Ok(self.inbox.take())
    }
}

/// A publisher that waits, before its first put, until it has a subscriber
/// (Zenoh drops what it sends before the other end's subscription has
/// reached it). The ports of every end of a runtime are made before its
/// first message, so the wait is short; it ends in an error after `MATCH`.
struct MatchedPublisher {
    publisher: Publisher<'static>,
    matched: bool,
}

impl MatchedPublisher {
    fn put(&mut self, bytes: Vec<u8>) -> TResult<()> {
        if !self.matched {
            matched(&[&self.publisher], MATCH)?;
            self.matched = true;
        }
        self.publisher
            .put(bytes)
            .wait()
            .map_err(failed(Op::Put, self.publisher.key_expr().as_str()))
    }
}

/// Waits until every publisher has a subscriber.
fn matched(publishers: &[&Publisher<'static>], within: Duration) -> TResult<()> {
    let until = Instant::now() + within;
    for p in publishers {
        loop {
            let m = p
                .matching_status()
                .wait()
                .map_err(failed(Op::MatchingStatus, p.key_expr().as_str()))?;
            if m.matching() {
                break;
            }
            if Instant::now() >= until {
                return Err(TransportError::Zenoh {
                    op: Op::WaitForSubscriber,
                    key: p.key_expr().as_str().to_string(),
                    message: format!("none within {} s", within.as_secs()),
                });
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    Ok(())
}

/// How long the ends of a new runtime may take to find each other.
const MATCH: Duration = Duration::from_secs(20);

/// One worker's Zenoh ports.
pub struct ZenohWorker {
    inbox: Subscription,
    /// To each neighbouring worker, by part.
    to: HashMap<usize, MatchedPublisher>,
    reports: MatchedPublisher,
    /// This round's reports, sent at its end.
    batch: Vec<u8>,
    batched: u32,
    /// The wirings of this worker's PCUs.
    wirings: HashMap<usize, Wiring>,
    /// A remote parent → its children in this worker.
    children_of: HashMap<usize, Vec<usize>>,
    _alive: zenoh::liveliness::LivelinessToken,
}

/// The handle's Zenoh ports.
pub struct ZenohControl {
    part: Vec<usize>,
    /// Per part, if the handle commands it over Zenoh.
    to: Vec<Option<Publisher<'static>>>,
    reports: Subscription,
}

impl Zenoh {
    /// The handle's subscription to the reports, made before any worker
    /// starts (a worker waits for it).
    pub fn reports(&self) -> TResult<Subscription> {
        self.subscriber(keys::reports(&self.tag))
    }

    /// The handle's ports to the workers of the parts `addressed` takes, on
    /// the reports subscription made first.
    pub fn control_with(
        &self,
        reports: Subscription,
        addressed: impl Fn(usize) -> bool,
    ) -> TResult<ZenohControl> {
        let to = (0..self.parts)
            .map(|k| {
                addressed(k)
                    .then(|| self.publisher(keys::worker_inbox(&self.tag, k)))
                    .transpose()
            })
            .collect::<TResult<Vec<_>>>()?;
        matched(&to.iter().flatten().collect::<Vec<_>>(), MATCH)?;
        Ok(ZenohControl {
            part: self.part.clone(),
            to,
            reports,
        })
    }
}

impl Transport for Zenoh {
    type Worker = ZenohWorker;
    type Control = ZenohControl;

    fn worker_ports(&self, part: usize, pcus: &[Wiring]) -> TResult<ZenohWorker> {
        let inbox = self.subscriber(keys::worker_inbox(&self.tag, part))?;
        let mut to = HashMap::new();
        let mut children_of: HashMap<usize, Vec<usize>> = HashMap::new();
        for w in pcus {
            for &k in w.parent_part.iter().chain(&w.child_parts) {
                if k != part && !to.contains_key(&k) {
                    let publisher = self.publisher(keys::worker_inbox(&self.tag, k))?;
                    to.insert(
                        k,
                        MatchedPublisher {
                            publisher,
                            matched: false,
                        },
                    );
                }
            }
            if let (true, Some(p)) = (w.remote_parent(), w.parent) {
                children_of.entry(p).or_default().push(w.pcu);
            }
        }
        let reports = MatchedPublisher {
            publisher: self.publisher(keys::reports(&self.tag))?,
            matched: false,
        };
        let alive_key = self.alive_key(part);
        let alive = self
            .session
            .liveliness()
            .declare_token(alive_key.clone())
            .wait()
            .map_err(failed(Op::DeclareLivelinessToken, &alive_key))?;
        Ok(ZenohWorker {
            inbox,
            to,
            reports,
            batch: Vec::new(),
            batched: 0,
            wirings: pcus.iter().map(|w| (w.pcu, w.clone())).collect(),
            children_of,
            _alive: alive,
        })
    }

    fn control_ports(&self) -> TResult<ZenohControl> {
        self.control_with(self.reports()?, |_| true)
    }

    fn cleanup(&self) -> TResult<()> {
        Ok(())
    }
}

impl ZenohWorker {
    fn put(&mut self, part: usize, bytes: Vec<u8>) -> TResult<()> {
        match self.to.get_mut(&part) {
            Some(p) => p.put(bytes),
            None => Ok(()),
        }
    }

    /// The descriptor that is readable while something waits to be taken.
    pub fn fd(&self) -> RawFd {
        self.inbox.inbox.bell.fd()
    }

    /// Appends what arrived, without waiting.
    pub fn collect(&mut self, into: &mut Vec<(usize, Inbound)>) -> TResult<()> {
        self.wait(Duration::ZERO, into)
    }

    /// What one sample carries, for which PCUs.
    fn decode(&self, raw: &[u8], into: &mut Vec<(usize, Inbound)>) -> TResult<()> {
        match decode_sample(raw).map_err(|e| undecodable(e, &self.inbox.key))? {
            (pcu, Inbound::Down(msg)) => {
                for &c in self.children_of.get(&pcu).into_iter().flatten() {
                    into.push((c, Inbound::Down(msg)));
                }
            }
            sample => into.push(sample),
        }
        Ok(())
    }
}

impl WorkerPorts for ZenohWorker {
    fn send_up(&mut self, from: usize, msg: &Up) -> TResult<()> {
        let Some(w) = self.wirings.get(&from) else {
            return Ok(());
        };
        match (w.parent, w.parent_part) {
            (Some(p), Some(k)) => {
                let header = [UP, p as u32, w.port_in_parent as u32];
                let bytes = up_bytes(header, msg, w.levels);
                self.put(k, bytes)
            }
            _ => Ok(()),
        }
    }

    fn send_down(&mut self, from: usize, msg: &Down) -> TResult<()> {
        let Some(w) = self.wirings.get(&from) else {
            return Ok(());
        };
        let mut sent: Vec<usize> = Vec::new();
        for &k in &w.child_parts {
            if k != w.part && !sent.contains(&k) {
                sent.push(k);
                if let Some(o) = self.to.get_mut(&k) {
                    o.put(bytes_of([DOWN, from as u32, 0], msg))?;
                }
            }
        }
        Ok(())
    }

    fn send_coupled(&mut self, from: usize, to: usize, hop: Hop, msg: &Coupled) -> TResult<()> {
        let Some(w) = self.wirings.get(&from) else {
            return Ok(());
        };
        let Some(k) = w.part_of(to) else {
            return Ok(());
        };
        let word = from as u32 * 4 + hop.code();
        let bytes = sample([COUPLED, to as u32, word], msg.bytes(w.levels));
        self.put(k, bytes)
    }

    fn report(&mut self, report: &FromPcu) -> TResult<()> {
        let frame: ReportFrame = report.encode();
        if self.batch.is_empty() {
            self.batch.resize(HEADER, 0);
        }
        // The frame's bytes, without a header of their own.
        self.batch
            .extend_from_slice(&bytes_of([0, 0, 0], &frame)[HEADER..]);
        self.batched += 1;
        Ok(())
    }

    fn wake_handle(&mut self) -> TResult<()> {
        // Every round's reports went at its end.
        Ok(())
    }

    fn flush(&mut self) -> TResult<()> {
        if self.batched == 0 {
            return Ok(());
        }
        let mut batch = std::mem::take(&mut self.batch);
        batch[4..8].copy_from_slice(&self.batched.to_le_bytes());
        self.batched = 0;
        self.reports.put(batch)
    }

    fn wait(&mut self, timeout: Duration, into: &mut Vec<(usize, Inbound)>) -> TResult<()> {
        let start = into.len();
        for raw in self.inbox.wait(timeout)? {
            self.decode(&raw, into)?;
        }
        // Commands first, as over any transport.
        into[start..].sort_by_key(|(_, m)| !matches!(m, Inbound::Command(_)));
        Ok(())
    }
}

impl ZenohControl {
    /// The descriptor that is readable while reports wait to be taken.
    pub fn fd(&self) -> RawFd {
        self.reports.inbox.bell.fd()
    }
}

impl ControlPorts for ZenohControl {
    fn command(&mut self, pcu: usize, cmd: &Command) -> TResult<()> {
        let Some(p) = self.part.get(pcu).and_then(|&k| self.to.get(k)?.as_ref()) else {
            return Err(TransportError::Zenoh {
                op: Op::Command,
                key: format!("PCU {pcu}"),
                message: "its worker is not reached over Zenoh".into(),
            });
        };
        p.put(bytes_of([COMMAND, pcu as u32, 0], &cmd.encode()))
            .wait()
            .map_err(failed(Op::Put, p.key_expr().as_str()))
    }

    fn post(&mut self, pcu: usize, cmd: &Command) -> TResult<()> {
        // Over Zenoh every message wakes its receiver.
        self.command(pcu, cmd)
    }

    fn wake(&mut self, _pcu: usize) -> TResult<()> {
        Ok(())
    }

    fn wait(&mut self, timeout: Duration, into: &mut Vec<FromPcu>) -> TResult<()> {
        for raw in self.reports.wait(timeout)? {
            decode_reports(&raw, into).map_err(|e| undecodable(e, &self.reports.key))?;
        }
        Ok(())
    }
}
