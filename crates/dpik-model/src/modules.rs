//! Modules: what a modular robot's designer ships (ALGORITHM.md §8). A module
//! is one movable joint and the links it carries (those fixed to its child
//! link), with named connectors where other modules plug in; the base module
//! is the root link and the links fixed to it. A module file describes only
//! the module, in URDF's own elements:
//!
//! ```xml
//! <module name="elbow">
//!   <!-- The module's joint: no <parent>, its origin is in the frame of the
//!        connector it plugs into. -->
//!   <joint name="elbow" type="revolute">
//!     <origin xyz="0 0 0.3" rpy="0 0 0"/>
//!     <child link="forearm"/>
//!     <axis xyz="0 1 0"/>
//!     <limit lower="-2" upper="2" effort="10" velocity="2"/>
//!   </joint>
//!   <link name="forearm"/>
//!   <!-- Links fixed to it: URDF fixed joints inside the module. -->
//!   <joint name="forearm_tip_fixed" type="fixed">
//!     <parent link="forearm"/><child link="forearm_tip"/>
//!     <origin xyz="0 0 0.25"/>
//!   </joint>
//!   <link name="forearm_tip"/>
//!   <!-- Where children plug in: a link of the module, and optionally a
//!        frame on it. -->
//!   <connector name="c0" link="forearm_tip"/>
//!   <connector name="side" link="forearm"><origin xyz="0 0.05 0"/></connector>
//! </module>
//! ```
//!
//! Where a module is plugged (`PARENT:CONNECTOR`) is given when it starts,
//! or in a `plugs.toml` beside the module files ([`Plugs`]); [`assemble`]
//! joins modules and plugs into the URDF of the robot they form, and
//! [`split`] cuts a URDF into module files.

use crate::error::{Error, Result};
use crate::structure::Structure;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};

/// A connector: where a child module plugs in.
#[derive(Clone, Debug, PartialEq)]
pub struct Connector {
    /// Its name, unique in the module.
    pub name: String,
    /// The module's link it is on.
    pub link: String,
    /// Its frame on that link (`<origin xyz rpy>`, as written), if not the
    /// link's own frame.
    pub origin: Option<(String, String)>,
}

/// One module, as its file describes it.
#[derive(Clone, Debug)]
pub struct Module {
    /// Its name (a joint module's is usually its joint's).
    pub name: String,
    /// Where it was read from (for errors).
    pub file: String,
    /// Its movable joint (None for a base module).
    pub joint: Option<String>,
    /// Its links, the first the one its joint carries (or the base's root).
    pub links: Vec<String>,
    /// Its connectors, in file order.
    pub connectors: Vec<Connector>,
    /// Its `<link>` and `<joint>` elements, as URDF text; the module's own
    /// joint without a `<parent>`.
    elements: Vec<String>,
    /// Which element is the module's own joint.
    own: Option<usize>,
}

fn bad(module: &str, file: &str, reason: impl Into<String>) -> Error {
    Error::Module {
        module: module.to_string(),
        file: file.to_string(),
        reason: reason.into(),
    }
}

/// Escapes text for an XML attribute.
fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Writes an element back as XML, with the attributes `rename` maps (the
/// element's tag and the attribute's name, its value → the new value),
/// leaving out its children of tag `leave_out`.
fn write(
    node: roxmltree::Node<'_, '_>,
    rename: &dyn Fn(&str, &str, &str) -> String,
    leave_out: &str,
    out: &mut String,
) {
    if node.is_text() {
        out.push_str(&escape(node.text().unwrap_or("")));
        return;
    }
    if !node.is_element() {
        return;
    }
    let tag = node.tag_name().name();
    out.push('<');
    out.push_str(tag);
    for a in node.attributes() {
        out.push_str(&format!(
            " {}=\"{}\"",
            a.name(),
            escape(&rename(tag, a.name(), a.value()))
        ));
    }
    let mut children = node
        .children()
        .filter(|c| !c.has_tag_name(leave_out))
        .peekable();
    if children.peek().is_none() {
        out.push_str("/>");
        return;
    }
    out.push('>');
    for c in children {
        write(c, rename, "", out);
    }
    out.push_str(&format!("</{tag}>"));
}

/// The XML document of `xml` (read from `file`).
fn parsed<'a>(xml: &'a str, file: &str) -> Result<roxmltree::Document<'a>> {
    crate::xml::document(xml, file)
}

fn keep(_: &str, _: &str, v: &str) -> String {
    v.to_string()
}

impl Module {
    /// Reads a module file.
    pub fn from_file(path: &Path) -> Result<Module> {
        let xml = crate::xml::read_text(path).map_err(|e| Error::Module {
            module: String::new(),
            file: path.display().to_string(),
            reason: format!("cannot read the module file: {e}"),
        })?;
        Module::from_str(&xml, &path.display().to_string())
    }

    /// Reads a module's description from text (`file`: where it came from).
    pub fn from_str(xml: &str, file: &str) -> Result<Module> {
        let doc = parsed(xml, file)?;
        let root = doc.root_element();
        let name = root.attribute("name").unwrap_or("").to_string();
        if root.tag_name().name() != "module" || name.is_empty() {
            return Err(bad(
                &name,
                file,
                format!(
                    "the root element is <{}{}>; a module file holds one <module name=\"…\">",
                    root.tag_name().name(),
                    if name.is_empty() { "" } else { " name=…" }
                ),
            ));
        }
        let mut joint = None;
        let mut links = Vec::new();
        let mut elements = Vec::new();
        let mut connectors: Vec<Connector> = Vec::new();
        let mut carried = None;
        let mut own = None;
        for n in root.children().filter(|n| n.is_element()) {
            match n.tag_name().name() {
                "link" => {
                    links.push(n.attribute("name").unwrap_or("").to_string());
                    let mut s = String::new();
                    write(n, &keep, "", &mut s);
                    elements.push(s);
                }
                "joint" => {
                    let parent = n.children().any(|c| c.has_tag_name("parent"));
                    if !parent {
                        if n.attribute("type") == Some("fixed") {
                            return Err(bad(&name, file, format!(
                                "joint '{}' has no <parent> but is fixed; the module's own joint (the one that plugs in) moves",
                                n.attribute("name").unwrap_or("")
                            )));
                        }
                        if joint.is_some() {
                            return Err(bad(
                                &name,
                                file,
                                "two joints without <parent>; a module has one joint of its own",
                            ));
                        }
                        joint = Some(n.attribute("name").unwrap_or("").to_string());
                        own = Some(elements.len());
                        carried = n
                            .children()
                            .find(|c| c.has_tag_name("child"))
                            .and_then(|c| c.attribute("link"))
                            .map(str::to_string);
                    }
                    let mut s = String::new();
                    write(n, &keep, "", &mut s);
                    elements.push(s);
                }
                "connector" => {
                    let c = Connector {
                        name: n.attribute("name").unwrap_or("").to_string(),
                        link: n.attribute("link").unwrap_or("").to_string(),
                        origin: n.children().find(|c| c.has_tag_name("origin")).map(|o| {
                            (
                                o.attribute("xyz").unwrap_or("0 0 0").to_string(),
                                o.attribute("rpy").unwrap_or("0 0 0").to_string(),
                            )
                        }),
                    };
                    if c.name.is_empty() || c.name.contains(':') {
                        return Err(bad(
                            &name,
                            file,
                            format!(
                                "connector '{}': a connector needs a name, without ':'",
                                c.name
                            ),
                        ));
                    }
                    if connectors.iter().any(|o| o.name == c.name) {
                        return Err(bad(
                            &name,
                            file,
                            format!("two connectors named '{}'", c.name),
                        ));
                    }
                    connectors.push(c);
                }
                other => {
                    return Err(bad(
                        &name,
                        file,
                        format!(
                            "<{other}>: a module holds <link>, <joint> and <connector> elements"
                        ),
                    ))
                }
            }
        }
        for c in &connectors {
            if !links.contains(&c.link) {
                return Err(bad(
                    &name,
                    file,
                    format!(
                        "connector '{}' is on link '{}', which is not one of the module's: {}",
                        c.name,
                        c.link,
                        links.join(", ")
                    ),
                ));
            }
        }
        // The module's first link: the one its joint carries.
        if let Some(c) = &carried {
            if let Some(i) = links.iter().position(|l| l == c) {
                links.swap(0, i);
            }
        }
        let module = Module {
            name,
            file: file.to_string(),
            joint,
            links,
            connectors,
            elements,
            own,
        };
        // The module alone must be a tree of its own links (a plugged module
        // hangs from a stand-in link).
        let alone = module.urdf_alone();
        Structure::from_urdf_str(&alone).map_err(|e| {
            bad(
                &module.name,
                file,
                e.to_string()
                    .replace("<string>: ", "")
                    .replace("<string>", ""),
            )
        })?;
        Ok(module)
    }

    /// The module on its own, as a URDF (hung from a stand-in link if it
    /// plugs in).
    fn urdf_alone(&self) -> String {
        let stand_in = "__dpik_plug__";
        let mut s = format!("<robot name=\"{}\">", escape(&self.name));
        if self.joint.is_some() {
            s += &format!("<link name=\"{stand_in}\"/>");
        }
        for k in 0..self.elements.len() {
            s += &self.element(k, Some(stand_in));
        }
        s + "</robot>"
    }

    /// Element `k`; the module's own joint with `<parent link>` if given.
    fn element(&self, k: usize, parent: Option<&str>) -> String {
        let e = &self.elements[k];
        match parent {
            Some(parent) if self.own == Some(k) => match e.find('>') {
                // A joint is never self-closing (it has a <child>); the
                // writer escapes '>' in attribute values.
                Some(i) if !e[..i].ends_with('/') => format!(
                    "{}<parent link=\"{}\"/>{}",
                    &e[..=i],
                    escape(parent),
                    &e[i + 1..]
                ),
                _ => e.clone(),
            },
            _ => e.clone(),
        }
    }

    /// The module as a file.
    pub fn to_xml(&self) -> String {
        let mut s = format!("<module name=\"{}\">\n", escape(&self.name));
        for e in &self.elements {
            s += "  ";
            s += e;
            s += "\n";
        }
        for c in &self.connectors {
            s += &format!(
                "  <connector name=\"{}\" link=\"{}\"",
                escape(&c.name),
                escape(&c.link)
            );
            match &c.origin {
                Some((xyz, rpy)) => {
                    s += &format!(
                        "><origin xyz=\"{}\" rpy=\"{}\"/></connector>\n",
                        escape(xyz),
                        escape(rpy)
                    )
                }
                None => s += "/>\n",
            }
        }
        s + "</module>\n"
    }
}

/// Where a module is plugged: its parent module and that module's connector.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Plug {
    /// The parent module.
    pub parent: String,
    /// Its connector.
    pub connector: String,
}

impl std::str::FromStr for Plug {
    type Err = String;
    /// `PARENT:CONNECTOR` (a module's name may hold ':'; a connector's not).
    fn from_str(s: &str) -> std::result::Result<Plug, String> {
        match s.rsplit_once(':') {
            Some((p, c)) if !p.is_empty() && !c.is_empty() => Ok(Plug {
                parent: p.to_string(),
                connector: c.to_string(),
            }),
            _ => Err(format!("'{s}': expected PARENT:CONNECTOR")),
        }
    }
}

impl std::fmt::Display for Plug {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}", self.parent, self.connector)
    }
}

/// `plugs.toml`: the base module and where every other module plugs.
///
/// ```toml
/// base = "panda_link0"
/// [plugs]
/// panda_joint1 = "panda_link0:c0"
/// panda_joint2 = "panda_joint1:c0"
/// ```
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plugs {
    /// The base module's name.
    pub base: String,
    /// Module → `PARENT:CONNECTOR`.
    pub plugs: BTreeMap<String, String>,
}

impl Plugs {
    /// Reads a `plugs.toml`.
    pub fn read(path: &Path) -> Result<Plugs> {
        let shown = path.display().to_string();
        let text = crate::xml::read_text(path).map_err(|e| Error::Module {
            module: String::new(),
            file: shown.clone(),
            reason: format!("cannot read it: {e}"),
        })?;
        toml::from_str(&text).map_err(|e| Error::Module {
            module: String::new(),
            file: shown,
            reason: e.to_string().trim().replace('\n', " "),
        })
    }
}

/// The modules of a folder of module files (`*.module.urdf`) and its
/// `plugs.toml`, in file-name order.
pub fn read_dir(dir: &Path) -> Result<(Vec<Module>, Plugs)> {
    let plugs = Plugs::read(&dir.join("plugs.toml"))?;
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| Error::Module {
            module: String::new(),
            file: dir.display().to_string(),
            reason: format!("cannot read the folder: {e}"),
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.to_string_lossy().ends_with(MODULE_SUFFIX))
        .collect();
    files.sort();
    let modules = files
        .iter()
        .map(|p| Module::from_file(p))
        .collect::<Result<Vec<_>>>()?;
    Ok((modules, plugs))
}

/// How a module file's name ends.
pub const MODULE_SUFFIX: &str = ".module.urdf";

/// A module file's name for a module: its name, with every character that
/// is not a letter, a digit, `-`, `_` or `.` as `_`.
pub fn file_name(module: &str) -> String {
    let stem: String = module
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "-_.".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    format!("{stem}{MODULE_SUFFIX}")
}

/// The robot that `modules` form, plugged as `plugs` says (module →
/// plug; the base has none): its URDF, and the modules in the order they
/// were joined (depth first from the base, connectors in file order). Two
/// modules of one name, a plug into a missing module or connector, two
/// modules on one connector, a module left unattached (a cycle, or a
/// missing parent), and a link or joint name in two modules are errors
/// naming the modules and the connector.
pub fn assemble(
    name: &str,
    modules: &[Module],
    plugs: &HashMap<String, Plug>,
) -> Result<(String, Vec<String>)> {
    let mut by_name: HashMap<&str, &Module> = HashMap::new();
    for m in modules {
        if let Some(o) = by_name.insert(&m.name, m) {
            return Err(bad(
                &m.name,
                &m.file,
                format!("a module of this name is also in '{}'", o.file),
            ));
        }
    }
    let mut bases = modules.iter().filter(|m| !plugs.contains_key(&m.name));
    let base = match (bases.next(), bases.next()) {
        (Some(b), None) => b,
        (None, _) => {
            return Err(Error::Module {
                module: String::new(),
                file: String::new(),
                reason: "every module is plugged into another: no base".into(),
            })
        }
        (Some(a), Some(b)) => {
            return Err(bad(&b.name, &b.file, format!(
                "it has no plug, and neither has module '{}': one base only (give the others --plug PARENT:CONNECTOR)",
                a.name
            )))
        }
    };
    if base.joint.is_some() {
        return Err(bad(
            &base.name,
            &base.file,
            "the base module has a joint of its own (without <parent>): it would plug into nothing",
        ));
    }
    let mut on: HashMap<&Plug, &str> = HashMap::new();
    let mut children: HashMap<(&str, &str), &str> = HashMap::new();
    let mut names: BTreeMap<String, String> = BTreeMap::new();
    for (child, plug) in plugs {
        let Some(m) = by_name.get(child.as_str()) else {
            continue;
        };
        if m.joint.is_none() {
            return Err(bad(
                &m.name,
                &m.file,
                format!(
                    "it plugs into {plug} but has no joint of its own (a <joint> without <parent>)"
                ),
            ));
        }
        let parent = by_name.get(plug.parent.as_str()).ok_or_else(|| {
            bad(
                &m.name,
                &m.file,
                format!(
                    "it plugs into {plug}, but no module '{}' is there",
                    plug.parent
                ),
            )
        })?;
        if !parent.connectors.iter().any(|c| c.name == plug.connector) {
            return Err(bad(&m.name, &m.file, format!(
                "it plugs into {plug}, but module '{}' has no connector '{}'; its connectors are: {}",
                parent.name,
                plug.connector,
                parent.connectors.iter().map(|c| c.name.as_str()).collect::<Vec<_>>().join(", ")
            )));
        }
        if let Some(other) = on.insert(plug, child) {
            let (a, b) = if other < child.as_str() {
                (other, child.as_str())
            } else {
                (child.as_str(), other)
            };
            return Err(bad(
                b,
                &by_name[b].file,
                format!("it and module '{a}' both plug into {plug}"),
            ));
        }
        children.insert((plug.parent.as_str(), plug.connector.as_str()), child);
    }
    // Depth first from the base.
    let mut order: Vec<&Module> = Vec::new();
    let mut urdf = format!("<robot name=\"{}\">\n", escape(name));
    let mut stack: Vec<(&Module, Option<String>)> = vec![(base, None)];
    let mut seen: HashSet<&str> = HashSet::new();
    while let Some((m, parent_link)) = stack.pop() {
        seen.insert(&m.name);
        order.push(m);
        for l in &m.links {
            if let Some(o) = names.insert(format!("link '{l}'"), m.name.clone()) {
                return Err(bad(
                    &m.name,
                    &m.file,
                    format!("link '{l}' is also in module '{o}'"),
                ));
            }
        }
        for k in 0..m.elements.len() {
            urdf += &m.element(k, parent_link.as_deref());
            urdf += "\n";
        }
        let mut next = Vec::new();
        for c in &m.connectors {
            let Some(&child) = children.get(&(m.name.as_str(), c.name.as_str())) else {
                continue;
            };
            let at = match &c.origin {
                None => c.link.clone(),
                Some((xyz, rpy)) => {
                    // The connector's frame: a link fixed to its link.
                    let frame = format!("{}::{}", m.name, c.name);
                    urdf += &format!(
                        "<link name=\"{f}\"/>\n<joint name=\"{f}\" type=\"fixed\"><parent link=\"{}\"/><child link=\"{f}\"/><origin xyz=\"{}\" rpy=\"{}\"/></joint>\n",
                        escape(&c.link),
                        escape(xyz),
                        escape(rpy),
                        f = escape(&frame)
                    );
                    frame
                }
            };
            next.push((by_name[child], Some(at)));
        }
        // Connectors in file order: the first is taken first.
        stack.extend(next.into_iter().rev());
    }
    if let Some(m) = modules.iter().find(|m| !seen.contains(m.name.as_str())) {
        let plug = plugs
            .get(&m.name)
            .map(|p| p.to_string())
            .unwrap_or_default();
        return Err(bad(&m.name, &m.file, format!(
            "it plugs into {plug}, which does not hang from the base '{}' (a cycle, or its parent is missing)",
            base.name
        )));
    }
    urdf += "</robot>\n";
    Ok((urdf, order.iter().map(|m| m.name.clone()).collect()))
}

/// Cuts the URDF `xml` (read from `file`) into modules: one per movable
/// joint with the links fixed to its child, and the base (the root link and
/// those fixed to it); every name prefixed with `prefix`. Connectors are
/// named `c0`, `c1`, … in the URDF order of the joints that plug there,
/// each on the link the joint hangs from. Returns the modules and the plugs.
pub fn split(xml: &str, file: &str, prefix: &str) -> Result<(Vec<Module>, Plugs)> {
    // Checked as a robot first: its errors name the file and the joint.
    let structure = Structure::from_urdf_str(xml).map_err(|e| match e {
        Error::Xml {
            line,
            column,
            message,
            ..
        } => Error::Xml {
            file: file.to_string(),
            line,
            column,
            message,
        },
        other => Error::Module {
            module: String::new(),
            file: file.to_string(),
            reason: other.to_string().replace("<string>: ", ""),
        },
    })?;
    let doc = parsed(xml, file)?;
    let robot = doc.root_element();
    let p = |n: &str| format!("{prefix}{n}");
    let rename = |tag: &str, attr: &str, v: &str| -> String {
        match (tag, attr) {
            ("link", "name")
            | ("joint", "name")
            | ("parent", "link")
            | ("child", "link")
            | ("mimic", "joint") => p(v),
            _ => v.to_string(),
        }
    };
    let joints: Vec<roxmltree::Node> = robot
        .children()
        .filter(|n| n.has_tag_name("joint"))
        .collect();
    let link_nodes: HashMap<&str, roxmltree::Node> = robot
        .children()
        .filter(|n| n.has_tag_name("link"))
        .filter_map(|n| Some((n.attribute("name")?, n)))
        .collect();
    let attr = |n: &roxmltree::Node, tag: &str| -> String {
        n.children()
            .find(|c| c.has_tag_name(tag))
            .and_then(|c| c.attribute("link"))
            .unwrap_or("")
            .to_string()
    };
    let fixed = |n: &roxmltree::Node| n.attribute("type") == Some("fixed");
    // Each link's module: the root's (the base), or the movable joint above it.
    let mut module_of: HashMap<String, String> = HashMap::new();
    let root = structure.root_link().to_string();
    let base = p(&root);
    module_of.insert(root.clone(), base.clone());
    // Parents before children: repeat until every joint's child is placed.
    let mut left: Vec<&roxmltree::Node> = joints.iter().collect();
    while !left.is_empty() {
        let before = left.len();
        left.retain(|j| {
            let (parent, child) = (attr(j, "parent"), attr(j, "child"));
            match module_of.get(&parent).cloned() {
                Some(m) => {
                    let mine = if fixed(j) {
                        m
                    } else {
                        p(j.attribute("name").unwrap_or(""))
                    };
                    module_of.insert(child, mine);
                    false
                }
                None => true,
            }
        });
        if left.len() == before {
            break;
        }
    }
    let mut modules: BTreeMap<String, Module> = BTreeMap::new();
    let mut order: Vec<String> = vec![base.clone()];
    let mut plugs = Plugs {
        base: base.clone(),
        plugs: BTreeMap::new(),
    };
    let new = |name: &str| Module {
        name: name.to_string(),
        file: file_name(name),
        joint: None,
        links: Vec::new(),
        connectors: Vec::new(),
        elements: Vec::new(),
        own: None,
    };
    modules.insert(base.clone(), new(&base));
    for j in &joints {
        if !fixed(j) {
            let name = p(j.attribute("name").unwrap_or(""));
            modules.insert(name.clone(), new(&name));
            order.push(name);
        }
    }
    // Links, in URDF order, into their modules (the carried link first).
    for l in robot.children().filter(|n| n.has_tag_name("link")) {
        let name = l.attribute("name").unwrap_or("");
        if let Some(m) = module_of.get(name).and_then(|m| modules.get_mut(m)) {
            m.links.push(p(name));
        }
    }
    for j in &joints {
        let (parent, child) = (attr(j, "parent"), attr(j, "child"));
        let (Some(pm), Some(cm)) = (
            module_of.get(&parent).cloned(),
            module_of.get(&child).cloned(),
        ) else {
            continue;
        };
        let mut s = String::new();
        if fixed(j) {
            write(*j, &rename, "", &mut s);
            if let Some(m) = modules.get_mut(&pm) {
                m.elements.push(s);
            }
            continue;
        }
        // The module's own joint, without its parent.
        let mut without = String::new();
        write(*j, &rename, "parent", &mut without);
        let parent_module = modules.get_mut(&pm).ok_or_else(|| bad(&pm, file, "lost"))?;
        let connector = format!("c{}", parent_module.connectors.len());
        parent_module.connectors.push(Connector {
            name: connector.clone(),
            link: p(&parent),
            origin: None,
        });
        plugs.plugs.insert(cm.clone(), format!("{pm}:{connector}"));
        if let Some(m) = modules.get_mut(&cm) {
            m.joint = Some(cm.clone());
            m.own = Some(0);
            m.elements.insert(0, without);
            // The link it carries first.
            if let Some(i) = m.links.iter().position(|l| *l == p(&child)) {
                let carried = m.links.remove(i);
                m.links.insert(0, carried);
            }
        }
    }
    // Each module's links, carried first, as elements after its joint.
    for m in modules.values_mut() {
        let first = m.elements.len().min(usize::from(m.joint.is_some()));
        let mut links = Vec::new();
        for l in &m.links {
            let original = &l[prefix.len()..];
            if let Some(n) = link_nodes.get(original) {
                let mut s = String::new();
                write(*n, &rename, "", &mut s);
                links.push(s);
            }
        }
        for (k, s) in links.into_iter().enumerate() {
            m.elements.insert(first + k, s);
        }
    }
    let modules = order.iter().filter_map(|n| modules.remove(n)).collect();
    Ok((modules, plugs))
}

/// Writes `modules` into `dir` (one file each) and `dir/plugs.toml`.
pub fn write_dir(dir: &Path, modules: &[Module], plugs: &Plugs) -> Result<()> {
    let io = |path: PathBuf| move |source| Error::Io { path, source };
    std::fs::create_dir_all(dir).map_err(io(dir.to_path_buf()))?;
    for m in modules {
        let path = dir.join(file_name(&m.name));
        std::fs::write(&path, m.to_xml()).map_err(io(path.clone()))?;
    }
    let path = dir.join("plugs.toml");
    let text = toml::to_string(plugs).map_err(|e| Error::Module {
        module: String::new(),
        file: path.display().to_string(),
        reason: e.to_string(),
    })?;
    std::fs::write(&path, text).map_err(io(path.clone()))
}

/// The robot that the module files of `dir` and its `plugs.toml` form.
pub fn load_dir(dir: &Path) -> Result<Structure> {
    let (modules, plugs) = read_dir(dir)?;
    let file = dir.join("plugs.toml").display().to_string();
    let parsed = plugs_of(&plugs, &file)?;
    if let Some(m) = parsed
        .keys()
        .find(|m| !modules.iter().any(|x| &x.name == *m))
    {
        return Err(bad(
            m,
            &file,
            format!(
                "it has a plug, but no module file in '{}' describes it",
                dir.display()
            ),
        ));
    }
    match modules.iter().find(|m| !parsed.contains_key(&m.name)) {
        Some(b) if b.name != plugs.base => {
            return Err(bad(
                &b.name,
                &b.file,
                format!("it has no plug in {file}, whose base is '{}'", plugs.base),
            ))
        }
        _ => {}
    }
    let (urdf, _) = assemble(&plugs.base, &modules, &parsed)?;
    Structure::from_urdf_str(&urdf).map_err(|e| Error::Module {
        module: String::new(),
        file: dir.display().to_string(),
        reason: format!(
            "the assembled robot: {}",
            e.to_string().replace("<string>: ", "")
        ),
    })
}

/// The plugs of a `plugs.toml`, parsed.
pub fn plugs_of(plugs: &Plugs, file: &str) -> Result<HashMap<String, Plug>> {
    plugs
        .plugs
        .iter()
        .map(|(m, p)| {
            let plug = p.parse::<Plug>().map_err(|reason| bad(m, file, reason))?;
            Ok((m.clone(), plug))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plugs(p: &Plugs) -> HashMap<String, Plug> {
        plugs_of(p, "plugs.toml").unwrap()
    }

    /// Split, written as files, read back and assembled: the same robot,
    /// bit for bit.
    fn round_trip(urdf: &str, prefix: &str) -> (Structure, Structure) {
        let original = Structure::from_urdf_str(urdf).unwrap();
        let (modules, p) = split(urdf, "robot.urdf", prefix).unwrap();
        let dir = std::env::temp_dir().join(format!(
            "dpik-modules-{}-{}",
            std::process::id(),
            prefix.len()
        ));
        write_dir(&dir, &modules, &p).unwrap();
        let (read, p2) = read_dir(&dir).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(p, p2);
        assert_eq!(read.len(), original.dof() + 1);
        let (xml, order) = assemble(original.name(), &read, &plugs(&p2)).unwrap();
        assert_eq!(order[0], p.base);
        (original, Structure::from_urdf_str(&xml).unwrap())
    }

    #[test]
    fn a_robot_split_into_modules_and_assembled_is_the_same_robot() {
        let robot = crate::structure::DEFAULT_ROBOT_URDF;
        let (a, b) = round_trip(robot, "");
        assert_eq!(a.joint_names(), b.joint_names());
        let mut la = a.link_names();
        let mut lb = b.link_names();
        la.sort();
        lb.sort();
        assert_eq!(la, lb);
        let q: Vec<f64> = (0..a.dof()).map(|i| 0.1 * i as f64 - 0.4).collect();
        for l in &la {
            let (x, y) = (a.link_pose(&q, l).unwrap(), b.link_pose(&q, l).unwrap());
            assert_eq!(x.to_homogeneous(), y.to_homogeneous(), "{l}");
        }
        // With a prefix, every name is prefixed.
        let (_, c) = round_trip(robot, "b/");
        assert!(c.joint_names().iter().all(|n| n.starts_with("b/")));
        assert_eq!(c.root_link(), format!("b/{}", a.root_link()));
    }

    fn module(xml: &str, file: &str) -> Module {
        Module::from_str(xml, file).unwrap()
    }

    const BASE: &str = r#"<module name="base"><link name="base"/><connector name="c0" link="base"/><connector name="spare" link="base"><origin xyz="0 0.5 0"/></connector></module>"#;

    fn arm(name: &str) -> String {
        format!(
            r#"<module name="{name}"><joint name="{name}" type="revolute"><origin xyz="0 0 0.1"/><child link="{name}_l"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint><link name="{name}_l"/><connector name="c0" link="{name}_l"/></module>"#
        )
    }

    fn err(modules: &[Module], plugs: &[(&str, &str)]) -> String {
        let p: HashMap<String, Plug> = plugs
            .iter()
            .map(|(m, p)| (m.to_string(), p.parse().unwrap()))
            .collect();
        assemble("r", modules, &p).unwrap_err().to_string()
    }

    #[test]
    fn a_connector_with_an_origin_moves_what_plugs_into_it() {
        let ms = [module(BASE, "base.xml"), module(&arm("a"), "a.xml")];
        let p: HashMap<String, Plug> = [("a".to_string(), "base:spare".parse().unwrap())].into();
        let (xml, _) = assemble("r", &ms, &p).unwrap();
        let s = Structure::from_urdf_str(&xml).unwrap();
        let pose = s.link_pose(&[0.0], "a_l").unwrap();
        assert_eq!(pose.translation.vector.as_slice(), &[0.0, 0.5, 0.1]);
    }

    #[test]
    fn bad_modules_and_plugs_name_the_module_and_the_connector() {
        let base = module(BASE, "base.xml");
        let (a, b) = (module(&arm("a"), "a.xml"), module(&arm("b"), "b.xml"));
        let e = err(&[base.clone(), a.clone()], &[("a", "base:c7")]);
        assert!(e.contains("module 'a' (a.xml): it plugs into base:c7, but module 'base' has no connector 'c7'; its connectors are: c0, spare"), "{e}");
        let e = err(
            &[base.clone(), a.clone(), b.clone()],
            &[("a", "base:c0"), ("b", "base:c0")],
        );
        assert!(
            e.contains("module 'b' (b.xml): it and module 'a' both plug into base:c0"),
            "{e}"
        );
        let e = err(
            &[base.clone(), a.clone(), b.clone()],
            &[("a", "b:c0"), ("b", "a:c0")],
        );
        assert!(
            e.contains("does not hang from the base 'base' (a cycle"),
            "{e}"
        );
        let e = err(&[base.clone(), a.clone()], &[("a", "ghost:c0")]);
        assert!(
            e.contains(
                "module 'a' (a.xml): it plugs into ghost:c0, but no module 'ghost' is there"
            ),
            "{e}"
        );
        let e = err(
            &[base.clone(), a.clone(), module(&arm("a"), "a2.xml")],
            &[("a", "base:c0")],
        );
        assert!(
            e.contains("module 'a' (a2.xml): a module of this name is also in 'a.xml'"),
            "{e}"
        );
        let e = err(&[base.clone(), a.clone()], &[]);
        assert!(e.contains("one base only"), "{e}");
        // The same link in two modules.
        let clash = arm("c").replace("c_l", "a_l");
        let e = err(
            &[base.clone(), a.clone(), module(&clash, "c.xml")],
            &[("a", "base:c0"), ("c", "base:spare")],
        );
        assert!(e.contains("link 'a_l' is also in module 'a'"), "{e}");
        // Bad files.
        for (xml, says) in [
            ("<module name='m'><link name='x'>", "malformed XML"),
            ("<robot name='m'/>", "a module file holds one <module name"),
            (
                r#"<module name="m"><link name="x"/><connector name="c" link="y"/></module>"#,
                "connector 'c' is on link 'y', which is not one of the module's: x",
            ),
            (
                r#"<module name="m"><link name="x"/><gazebo/></module>"#,
                "<gazebo>: a module holds",
            ),
            (
                &arm("m").replace("<child link=\"m_l\"/>", "<child link=\"nowhere\"/>"),
                "module 'm' (m.xml)",
            ),
        ] {
            let e = Module::from_str(xml, "m.xml").unwrap_err().to_string();
            assert!(e.contains(says) && e.contains("m.xml"), "{e}");
        }
    }
}
