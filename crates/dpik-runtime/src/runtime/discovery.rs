//! Modules that find each other over Zenoh (ALGORITHM.md §8). A module
//! process (`dpik modules run FILE [--plug PARENT:CONNECTOR]`) knows only
//! its module file and its plug. It announces itself — a liveliness token
//! `dpik/modules/alive/<name>`, and a queryable `dpik/modules/describe/<name>`
//! that answers its file and its plug — and serves the runtimes that place
//! its PCUs on it, each giving them as a query on `dpik/modules/part/<name>`
//! (the same as a `dpik worker --zenoh-listen`).
//!
//! The operator's handle ([`connect`]) finds the modules alive, asks each
//! for its description, keeps those that hang from the base it names and
//! assembles the robot they form ([`dpik_model::modules::assemble`]); a runtime
//! placed `modules:BASE` then runs each PCU on the module that carries it.

use super::hosts::{serve_on, Site};
use super::options::Interrupt;
use crate::error::{Error, Result};
use dpik_model::modules::{assemble, Module, Plug};
use dpik_model::structure::{Network, PcuKind, Structure};
use dpik_model::Error as ModelError;
use dpik_transport::keys::{self, ModuleKey};
use dpik_transport::zenoh as z;
use dpik_transport::{Op, TransportError};
use std::collections::HashMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::Wait;

/// What a module answers when asked to describe itself.
#[derive(serde::Serialize, serde::Deserialize)]
struct Described {
    /// Its module file.
    xml: String,
    /// Where it is plugged (`PARENT:CONNECTOR`), none for a base.
    plug: Option<String>,
    /// The host it runs on ([`host_id`]).
    host: String,
}

/// What module `name` answered when asked to describe itself (postcard
/// of its file, plug and host): its module, plug and host, or why they do
/// not decode. Any bytes give one or the other, never a panic (the fuzz
/// target `description` holds it).
pub fn decode_description(
    bytes: &[u8],
    name: &str,
) -> std::result::Result<(Module, Option<Plug>, String), String> {
    let d = postcard::from_bytes::<Described>(bytes)
        .map_err(|e| format!("its description does not decode: {e}"))?;
    let m = Module::from_str(&d.xml, &format!("module {name}")).map_err(|e| e.to_string())?;
    let plug = d.plug.map(|p| p.parse::<Plug>()).transpose()?;
    Ok((m, plug, d.host))
}

/// This host, as modules and handles compare it: the machine id and the
/// boot id (two hosts, or one booted twice, never share both).
pub fn host_id() -> String {
    let read = |p: &str| std::fs::read_to_string(p).map(|s| s.trim().to_string());
    match (
        read("/etc/machine-id"),
        read("/proc/sys/kernel/random/boot_id"),
    ) {
        (Ok(m), Ok(b)) => format!("{m}:{b}"),
        (Ok(m), Err(_)) => m,
        (Err(_), Ok(b)) => b,
        (Err(_), Err(_)) => read("/proc/sys/kernel/hostname").unwrap_or_default(),
    }
}

fn zenoh_error<'a>(op: Op, key: &'a str) -> impl FnOnce(zenoh::Error) -> Error + 'a {
    move |e| {
        Error::Transport(TransportError::Zenoh {
            op,
            key: key.to_string(),
            message: e.to_string(),
        })
    }
}

/// `dpik modules run FILE [--plug PARENT:CONNECTOR]`: announces the module
/// of `file` plugged at `plug`, and serves the runtimes that place its PCUs
/// on it; returns only on an error. The base module is a Zenoh router
/// listening on `listen` (default [`BASE`]); every other module a client of
/// the router at `connect` (the base's).
///
/// When `leave` is set (Ctrl-C, SIGTERM) the module asks to leave: it
/// withdraws its announcement and says it is leaving (a liveliness token
/// `dpik/modules/leaving/<name>`); the handle then ends its runtime at the
/// next tick boundary and starts one without it, and the module returns
/// once its runtime has ended.
pub fn run_module(
    file: &Path,
    plug: Option<Plug>,
    listen: &[String],
    connect: &[String],
    leave: Arc<AtomicBool>,
) -> Result<()> {
    run_module_on(file, plug, listen, connect, leave, host_id())
}

/// [`run_module`], saying it runs on `host` (a test stands modules of one
/// machine on two hosts so).
pub fn run_module_on(
    file: &Path,
    plug: Option<Plug>,
    listen: &[String],
    connect: &[String],
    leave: Arc<AtomicBool>,
    host: String,
) -> Result<()> {
    let module = Module::from_file(file)?;
    let shown = file.display().to_string();
    match (&module.joint, &plug) {
        (Some(j), None) => {
            return Err(Error::Model(ModelError::Module {
                module: module.name.clone(),
                file: shown,
                reason: format!("it has a joint of its own ('{j}'): give --plug PARENT:CONNECTOR"),
            }))
        }
        (None, Some(p)) => {
            return Err(Error::Model(ModelError::Module {
                module: module.name.clone(),
                file: shown,
                reason: format!("it is a base (no joint of its own) and cannot plug into {p}"),
            }))
        }
        _ => {}
    }
    // The base routes for the others (Zenoh clients of it): a module has
    // one link to the base, not one to every other module.
    let session = match &plug {
        None if listen.is_empty() => z::open_as(z::Mode::Router, &[BASE.to_string()], connect)?,
        None => z::open_as(z::Mode::Router, listen, connect)?,
        Some(_) if !listen.is_empty() => {
            return Err(Error::Model(ModelError::Module {
                module: module.name.clone(),
                file: shown,
                reason: format!(
                "only the base module listens (the others connect to it); drop --zenoh-listen {}",
                listen.join(" ")
            ),
            }))
        }
        Some(_) if connect.is_empty() => {
            return Err(Error::Model(ModelError::Module {
                module: module.name.clone(),
                file: shown,
                reason: "give --zenoh-connect ENDPOINT: the base module's (or a router's)".into(),
            }))
        }
        // Until the base is up (modules may start before it), or asked to
        // leave.
        Some(_) => {
            let mut said = false;
            loop {
                match z::open_as(z::Mode::Client, &[], connect) {
                    Ok(s) => break s,
                    Err(e) if leave.load(Ordering::SeqCst) => return Err(e.into()),
                    Err(_) => {
                        if !said {
                            eprintln!(
                                "dpik modules run: module '{}' waits for the base at {}",
                                module.name,
                                connect.join(", ")
                            );
                            said = true;
                        }
                        std::thread::sleep(Duration::from_millis(200));
                    }
                }
            }
        }
    };
    let alive = keys::module(ModuleKey::Alive, &module.name);
    let token = session
        .liveliness()
        .declare_token(alive.clone())
        .wait()
        .map_err(zenoh_error(Op::DeclareLivelinessToken, &alive))?;
    let described = postcard::to_stdvec(&Described {
        xml: module.to_xml(),
        plug: plug.as_ref().map(Plug::to_string),
        host: host.clone(),
    })
    .map_err(|e| {
        Error::Model(ModelError::Module {
            module: module.name.clone(),
            file: file.display().to_string(),
            reason: format!("cannot encode its description: {e}"),
        })
    })?;
    let describe = keys::module(ModuleKey::Describe, &module.name);
    let _describe = session
        .declare_queryable(describe.clone())
        .callback(move |q| {
            let _ = q.reply(q.key_expr().clone(), described.clone()).wait();
        })
        .wait()
        .map_err(zenoh_error(Op::DeclareQueryable, &describe))?;
    // Asked to leave: no longer alive, leaving; served runtimes end at the
    // handle's next boundary, then the serving ends.
    let done = Arc::new(AtomicBool::new(false));
    let (flag, watcher, name) = (done.clone(), session.clone(), module.name.clone());
    std::thread::spawn(move || {
        while !leave.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(20));
        }
        let leaving = watcher
            .liveliness()
            .declare_token(keys::module(ModuleKey::Leaving, &name))
            .wait();
        drop(token);
        // Until the handle has seen it (it looks for a second at least).
        std::thread::sleep(LINGER);
        flag.store(true, Ordering::Relaxed);
        std::thread::sleep(LINGER);
        drop(leaving);
    });
    serve_on(
        &session,
        &keys::module(ModuleKey::Part, &module.name),
        &done,
    )
}

/// Where the base module listens unless told (what `dpik modules launch`
/// gives it unless told).
pub const BASE: &str = "tcp/127.0.0.1:7447";

/// How long a leaving module stays to be seen leaving.
const LINGER: Duration = Duration::from_secs(2);

/// The robot that the running modules hanging from a base form.
#[derive(Clone, Debug)]
pub struct Inventory {
    /// The robot.
    pub structure: Structure,
    /// Its URDF, as the modules formed it.
    pub urdf: String,
    /// The modules, in the order they were joined (depth first from the
    /// base), each with its plug (none for the base).
    pub modules: Vec<(Module, Option<Plug>)>,
    /// Modules alive that were left out, and why (a bad description, a
    /// missing connector, two on one connector, a cycle, a name clash): the
    /// robot runs without them (and what hangs from them).
    pub refused: Vec<(String, String)>,
    /// Modules that asked to leave (and are still there to say so).
    pub leaving: Vec<String>,
    /// The host of each module.
    pub hosts: HashMap<String, String>,
}

impl Inventory {
    /// The base module's name.
    pub fn base(&self) -> &str {
        self.modules.first().map_or("", |(m, _)| m.name.as_str())
    }
}

/// Polls (100 ms apart) that must find the same modules alive before they
/// are taken as the robot: a module that starts with the others announces
/// itself within a second.
const STABLE: u32 = 10;

/// How long the modules alive may take to answer.
const ASK: Duration = Duration::from_secs(5);

/// Finds the modules alive on the Zenoh network that `listen`/`connect`
/// reach, and assembles those that hang from the module `base`. Waits up
/// to `within` for the base to appear, then until the modules alive stay
/// the same for a second (modules that start together announce themselves
/// within it).
pub fn connect(
    base: &str,
    listen: &[String],
    connect: &[String],
    within: Duration,
) -> Result<Inventory> {
    let session = z::open(listen, connect)?;
    inventory(&session, base, within, None)
}

fn alive(session: &zenoh::Session) -> Result<Vec<String>> {
    tokens(session, &keys::modules(ModuleKey::Alive))
}

/// The modules of the liveliness tokens matching `pattern`.
fn tokens(session: &zenoh::Session, pattern: &str) -> Result<Vec<String>> {
    let replies = session
        .liveliness()
        .get(pattern)
        .timeout(ASK)
        .wait()
        .map_err(zenoh_error(Op::LivelinessGet, pattern))?;
    let mut names = Vec::new();
    while let Ok(r) = replies.recv() {
        if let Ok(s) = r.into_result() {
            if let Some(n) = keys::last_name(s.key_expr().as_str()) {
                names.push(n);
            }
        }
    }
    names.sort();
    names.dedup();
    Ok(names)
}

/// [`connect`] on an open session; `interrupt`, asked between looks, ends
/// the wait with [`Error::Interrupted`].
pub(super) fn inventory(
    session: &zenoh::Session,
    base: &str,
    within: Duration,
    interrupt: Option<&Interrupt>,
) -> Result<Inventory> {
    let until = Instant::now() + within;
    let (mut names, mut same) = (Vec::new(), 0);
    loop {
        if Interrupt::asked_of(interrupt) {
            return Err(Error::Interrupted {
                during: "looked for its modules",
            });
        }
        let now = alive(session)?;
        same = if now == names { same + 1 } else { 0 };
        names = now;
        if names.iter().any(|n| n == base) && same >= STABLE {
            break;
        }
        if Instant::now() >= until {
            if names.iter().any(|n| n == base) {
                break;
            }
            return Err(Error::Model(ModelError::Module {
                module: base.to_string(),
                file: String::new(),
                reason: format!(
                    "no such module is running (within {:.1} s); the modules alive are: {}",
                    within.as_secs_f64(),
                    if names.is_empty() {
                        "none".to_string()
                    } else {
                        names.join(", ")
                    }
                ),
            }));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let mut modules: Vec<Module> = Vec::new();
    let mut plugs: HashMap<String, Plug> = HashMap::new();
    // Modules left out, and why: the rest of the robot runs without them.
    let mut refused: Vec<(String, String)> = Vec::new();
    let mut hosts: HashMap<String, String> = HashMap::new();
    for name in &names {
        let k = keys::module(ModuleKey::Describe, name);
        let replies = session
            .get(k.clone())
            .timeout(ASK)
            .wait()
            .map_err(zenoh_error(Op::Get, &k))?;
        // A module that left since it was seen alive does not answer.
        let Ok(reply) = replies.recv() else { continue };
        let Ok(sample) = reply.into_result() else {
            continue;
        };
        let bytes = sample.payload().to_bytes();
        match decode_description(&bytes, name) {
            Ok((m, plug, host)) => {
                if let Some(p) = plug {
                    plugs.insert(m.name.clone(), p);
                }
                hosts.insert(m.name.clone(), host);
                modules.push(m);
            }
            Err(reason) if name == base => {
                return Err(Error::Model(ModelError::Module {
                    module: name.clone(),
                    file: String::new(),
                    reason,
                }))
            }
            Err(reason) => refused.push((name.clone(), reason)),
        }
    }
    let (urdf, order) = loop {
        hanging_from(base, &mut modules, &mut plugs, &mut refused);
        match assemble(base, &modules, &plugs) {
            Ok(r) => break r,
            // A module that does not fit is left out, with what hangs from it.
            Err(e @ ModelError::Module { .. }) => match &e {
                ModelError::Module { module, .. } if !module.is_empty() && module != base => {
                    let m = module.clone();
                    refused.push((m.clone(), e.to_string()));
                    modules.retain(|x| x.name != m);
                    plugs.remove(&m);
                }
                _ => return Err(e.into()),
            },
            Err(e) => return Err(e.into()),
        }
    };
    refused.sort();
    refused.dedup();
    let structure = Structure::from_urdf_str(&urdf).map_err(|e| {
        Error::Model(ModelError::Module {
            module: base.to_string(),
            file: String::new(),
            reason: format!(
                "the robot its modules form: {}",
                e.to_string().replace("<string>: ", "")
            ),
        })
    })?;
    let by_name: HashMap<String, Module> =
        modules.into_iter().map(|m| (m.name.clone(), m)).collect();
    let modules = order
        .iter()
        .filter_map(|n| {
            let m = by_name.get(n)?.clone();
            Some((m, plugs.get(n).cloned()))
        })
        .collect();
    Ok(Inventory {
        structure,
        urdf,
        modules,
        refused,
        leaving: tokens(session, &keys::modules(ModuleKey::Leaving))?,
        hosts,
    })
}

/// Keeps the modules that hang from `base` (the others are another
/// robot's), refusing those whose plugs go round in a cycle.
fn hanging_from(
    base: &str,
    modules: &mut Vec<Module>,
    plugs: &mut HashMap<String, Plug>,
    refused: &mut Vec<(String, String)>,
) {
    let mut ours: Vec<String> = vec![base.to_string()];
    loop {
        let more: Vec<String> = plugs
            .iter()
            .filter(|(m, p)| ours.contains(&p.parent) && !ours.contains(m))
            .map(|(m, _)| m.clone())
            .collect();
        if more.is_empty() {
            break;
        }
        ours.extend(more);
    }
    for m in modules.iter().filter(|m| !ours.contains(&m.name)) {
        // Up its plugs: a module seen twice is a cycle.
        let mut seen = vec![m.name.clone()];
        let mut at = plugs.get(&m.name);
        while let Some(p) = at {
            if seen.contains(&p.parent) {
                refused.push((
                    m.name.clone(),
                    format!(
                        "module '{}': its plugs go round in a cycle through '{}'",
                        m.name, p.parent
                    ),
                ));
                break;
            }
            seen.push(p.parent.clone());
            at = plugs.get(&p.parent);
        }
    }
    modules.retain(|m| ours.contains(&m.name));
    plugs.retain(|m, _| ours.contains(m));
}

/// The parts of a runtime placed `modules:BASE`: each PCU on the module
/// that carries it (a joint's on its module, a Y node's on the module that
/// carries its body, the root's on the base), found again by discovery;
/// `structure` must be the robot they form.
pub(super) fn parts(
    base: &str,
    structure: &Structure,
    network: &Network,
    listen: &[String],
    connect: &[String],
) -> Result<(Vec<usize>, Vec<Site>)> {
    let session = z::open(listen, connect)?;
    let inv = inventory(&session, base, ASK, None)?;
    if inv.structure.joint_names() != structure.joint_names() {
        return Err(Error::Placement {
            placement: format!("modules:{base}"),
            reason: format!(
                "the modules running form another robot (joints {}) than the one given ({})",
                inv.structure.joint_names().join(", "),
                structure.joint_names().join(", ")
            ),
        });
    }
    Ok(parts_of(&inv, network))
}

/// Each PCU of `network` (the robot `inv` forms) on the module that carries
/// it, and each part's site.
pub(super) fn parts_of(inv: &Inventory, network: &Network) -> (Vec<usize>, Vec<Site>) {
    let structure = &inv.structure;
    let module_of_joint: HashMap<&str, usize> = inv
        .modules
        .iter()
        .enumerate()
        .filter_map(|(k, (m, _))| Some((m.joint.as_deref()?, k)))
        .collect();
    let joints = structure.joints();
    let module_of_body = |b: usize| -> usize {
        b.checked_sub(1)
            .and_then(|j| module_of_joint.get(joints[j].name.as_str()).copied())
            .unwrap_or(0)
    };
    let part: Vec<usize> = network
        .nodes
        .iter()
        .map(|n| match n.kind {
            PcuKind::Joint { joint } => module_of_body(joint + 1),
            PcuKind::YNode { body } => module_of_body(body),
            _ => 0,
        })
        .collect();
    // Parts numbered in network order of the modules that run PCUs; those
    // of one host talk iceoryx2 among themselves.
    let here = host_id();
    let mut number: HashMap<usize, usize> = HashMap::new();
    let mut sites = Vec::new();
    let part = part
        .into_iter()
        .map(|m| {
            *number.entry(m).or_insert_with(|| {
                let name = inv.modules[m].0.name.clone();
                sites.push(match inv.hosts.get(&name) {
                    Some(h) if *h == here => Site::LocalModule(name),
                    h => Site::Module(name, h.cloned().unwrap_or_default()),
                });
                sites.len() - 1
            })
        })
        .collect();
    (part, sites)
}
