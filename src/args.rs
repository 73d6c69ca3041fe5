//! The `dpik` program's arguments: parsed by hand, so that every mistake is
//! one line naming the argument and what it must be.

use std::path::PathBuf;

/// A mistake in the arguments.
#[derive(Debug)]
pub struct Usage(pub String);

impl std::fmt::Display for Usage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

fn usage<T>(msg: impl Into<String>) -> Result<T, Usage> {
    Err(Usage(msg.into()))
}

/// What runs the ticks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Exec {
    /// The actor runtime over iceoryx2 shared memory.
    Iceoryx2,
    /// The actor runtime over in-process channels.
    InProcess,
    /// The sequential executor.
    Sequential,
}

/// A task as given by `--task LINK:KIND[:VALUES]`.
#[derive(Clone, Debug, PartialEq)]
pub struct TaskArg {
    pub link: String,
    /// "pose", "position" or "orientation".
    pub kind: String,
    /// Target position (m, root frame), if given.
    pub position: Option<[f64; 3]>,
    /// Target orientation `[x, y, z, w]`, if given.
    pub orientation: Option<[f64; 4]>,
}

/// A trajectory as given by `--track LINK:SHAPE:VALUES`.
#[derive(Clone, Debug, PartialEq)]
pub enum TrackArg {
    /// A circle from the link's pose when tracking starts.
    Circle {
        link: String,
        radius: f64,
        frequency: f64,
        axis: [f64; 3],
    },
    /// A straight line to a pose, in `seconds`.
    Line {
        link: String,
        position: [f64; 3],
        orientation: [f64; 4],
        seconds: f64,
    },
}

impl TrackArg {
    /// The link it moves.
    pub fn link(&self) -> &str {
        match self {
            TrackArg::Circle { link, .. } | TrackArg::Line { link, .. } => link,
        }
    }
}

/// Everything `dpik run` (and `dpik demo`, `dpik inspect`) takes.
#[derive(Clone, Debug)]
pub struct RunArgs {
    pub urdf: Option<PathBuf>,
    pub tasks: Vec<TaskArg>,
    pub tracks: Vec<TrackArg>,
    /// Tick period (s).
    pub period: f64,
    /// Most ticks of the reach; ticks of the tracking.
    pub ticks: Option<u64>,
    pub exec: Exec,
    pub mcap: Option<PathBuf>,
    pub damping: f64,
    pub gain: f64,
    pub tol: f64,
    pub tol_rot: f64,
    /// Bounds of the feedback's linear (m/s) and angular (rad/s) speed.
    pub max_speed: f64,
    pub max_rate: f64,
    pub quiet: bool,
}

impl Default for RunArgs {
    fn default() -> RunArgs {
        RunArgs {
            urdf: None,
            tasks: Vec::new(),
            tracks: Vec::new(),
            period: 1e-3,
            ticks: None,
            exec: Exec::Iceoryx2,
            mcap: None,
            damping: 1e-4,
            gain: 50.0,
            tol: 1e-5,
            tol_rot: 1e-4,
            max_speed: 0.5,
            max_rate: 1.0,
            quiet: false,
        }
    }
}

/// The command line.
#[derive(Debug)]
pub enum Command {
    Help,
    Demo(RunArgs),
    Run(RunArgs),
    Inspect(RunArgs),
}

fn numbers(what: &str, text: &str) -> Result<Vec<f64>, Usage> {
    text.split(',')
        .map(|x| {
            let v: f64 = x
                .trim()
                .parse()
                .map_err(|_| Usage(format!("{what}: '{x}' is not a number")))?;
            if v.is_finite() {
                Ok(v)
            } else {
                usage(format!("{what}: {v} is not finite"))
            }
        })
        .collect()
}

fn fixed<const N: usize>(what: &str, v: &[f64]) -> Result<[f64; N], Usage> {
    <[f64; N]>::try_from(v)
        .map_err(|_| Usage(format!("{what}: expected {N} numbers, got {}", v.len())))
}

/// `LINK:KIND[:VALUES]`.
fn task(text: &str) -> Result<TaskArg, Usage> {
    let what = format!("--task {text}");
    let mut parts = text.splitn(3, ':');
    let link = parts.next().unwrap_or_default().to_string();
    let kind = parts.next().unwrap_or("pose").to_string();
    if link.is_empty() {
        return usage(format!("{what}: expected LINK:KIND[:VALUES]"));
    }
    let values = parts.next().map(|v| numbers(&what, v)).transpose()?;
    let mut t = TaskArg {
        link,
        kind: kind.clone(),
        position: None,
        orientation: None,
    };
    match (kind.as_str(), values.as_deref()) {
        ("pose" | "position" | "orientation", None) => {}
        ("pose", Some(v)) => {
            let v: [f64; 7] = fixed(&format!("{what} (x,y,z,qx,qy,qz,qw)"), v)?;
            t.position = Some([v[0], v[1], v[2]]);
            t.orientation = Some([v[3], v[4], v[5], v[6]]);
        }
        ("position", Some(v)) => t.position = Some(fixed(&format!("{what} (x,y,z)"), v)?),
        ("orientation", Some(v)) => {
            t.orientation = Some(fixed(&format!("{what} (qx,qy,qz,qw)"), v)?)
        }
        (other, _) => {
            return usage(format!(
                "{what}: unknown task kind '{other}': use pose, position or orientation"
            ))
        }
    }
    if let Some(q) = t.orientation {
        let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
        if (n - 1.0).abs() > 1e-3 {
            return usage(format!(
                "{what}: the quaternion (qx,qy,qz,qw) has norm {n:.4}, expected 1"
            ));
        }
    }
    Ok(t)
}

/// `LINK:circle:RADIUS,FREQUENCY[,AX,AY,AZ]` or
/// `LINK:line:X,Y,Z,QX,QY,QZ,QW,SECONDS`.
fn track(text: &str) -> Result<TrackArg, Usage> {
    let what = format!("--track {text}");
    let parts: Vec<&str> = text.splitn(3, ':').collect();
    let [link, shape, values] = parts[..] else {
        return usage(format!("{what}: expected LINK:circle:RADIUS,FREQUENCY[,AX,AY,AZ] or LINK:line:X,Y,Z,QX,QY,QZ,QW,SECONDS"));
    };
    let v = numbers(&what, values)?;
    let link = link.to_string();
    match shape {
        "circle" => {
            let (radius, frequency, axis) = match v[..] {
                [r, f] => (r, f, [0.0, 0.0, 1.0]),
                [r, f, x, y, z] => (r, f, [x, y, z]),
                _ => return usage(format!("{what}: expected RADIUS,FREQUENCY[,AX,AY,AZ]")),
            };
            if radius <= 0.0 {
                return usage(format!("{what}: the radius must be > 0 m, got {radius}"));
            }
            if axis.iter().all(|x| *x == 0.0) {
                return usage(format!("{what}: the axis has zero length"));
            }
            Ok(TrackArg::Circle {
                link,
                radius,
                frequency,
                axis,
            })
        }
        "line" => {
            let v: [f64; 8] = fixed(&format!("{what} (x,y,z,qx,qy,qz,qw,seconds)"), &v)?;
            if v[7] <= 0.0 {
                return usage(format!("{what}: the duration must be > 0 s, got {}", v[7]));
            }
            Ok(TrackArg::Line {
                link,
                position: [v[0], v[1], v[2]],
                orientation: [v[3], v[4], v[5], v[6]],
                seconds: v[7],
            })
        }
        other => usage(format!(
            "{what}: unknown trajectory '{other}': use circle or line"
        )),
    }
}

/// `1ms`, `500us`, `0.002s`, `0.002`.
fn period(text: &str) -> Result<f64, Usage> {
    let (number, scale) = if let Some(n) = text.strip_suffix("ms") {
        (n, 1e-3)
    } else if let Some(n) = text.strip_suffix("us") {
        (n, 1e-6)
    } else if let Some(n) = text.strip_suffix('s') {
        (n, 1.0)
    } else {
        (text, 1.0)
    };
    match number.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v * scale),
        _ => usage(format!(
            "--period {text}: expected a positive duration such as 1ms, 500us or 0.002s"
        )),
    }
}

fn positive(flag: &str, text: &str, allow_zero: bool) -> Result<f64, Usage> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && (v > 0.0 || (allow_zero && v == 0.0)) => Ok(v),
        _ => usage(format!(
            "{flag} {text}: expected a number {}",
            if allow_zero { ">= 0" } else { "> 0" }
        )),
    }
}

/// Parses the arguments after the program name.
pub fn parse(args: &[String]) -> Result<Command, Usage> {
    let mut it = args.iter().map(String::as_str).peekable();
    let command = match it.peek().copied() {
        None => return Ok(Command::Demo(RunArgs::default())),
        Some("--help" | "-h" | "help") => return Ok(Command::Help),
        Some("demo") | Some("run") | Some("inspect") => it.next().unwrap_or_default(),
        Some(flag) if flag.starts_with("--") => "demo",
        Some(other) => {
            return usage(format!(
                "unknown command '{other}': use demo, run or inspect (see dpik --help)"
            ))
        }
    };
    let mut a = RunArgs::default();
    while let Some(arg) = it.next() {
        let mut value = |flag: &str| {
            it.next()
                .ok_or_else(|| Usage(format!("{flag} needs a value (see dpik --help)")))
        };
        match arg {
            "--task" => a.tasks.push(task(value(arg)?)?),
            "--track" => a.tracks.push(track(value(arg)?)?),
            "--period" => a.period = period(value(arg)?)?,
            "--ticks" => {
                let v = value(arg)?;
                a.ticks =
                    Some(v.parse().ok().filter(|n| *n > 0).ok_or_else(|| {
                        Usage(format!("--ticks {v}: expected a whole number > 0"))
                    })?)
            }
            "--transport" => {
                a.exec = match value(arg)? {
                    "iceoryx2" => Exec::Iceoryx2,
                    "inproc" => Exec::InProcess,
                    "sequential" => Exec::Sequential,
                    other => {
                        return usage(format!(
                            "--transport {other}: use iceoryx2, inproc or sequential"
                        ))
                    }
                }
            }
            "--mcap" => a.mcap = Some(PathBuf::from(value(arg)?)),
            "--damping" => a.damping = positive(arg, value(arg)?, true)?,
            "--gain" => a.gain = positive(arg, value(arg)?, false)?,
            "--tol" => a.tol = positive(arg, value(arg)?, false)?,
            "--tol-rot" => a.tol_rot = positive(arg, value(arg)?, false)?,
            "--max-speed" => a.max_speed = positive(arg, value(arg)?, false)?,
            "--max-rate" => a.max_rate = positive(arg, value(arg)?, false)?,
            "--quiet" | "-q" => a.quiet = true,
            "--help" | "-h" => return Ok(Command::Help),
            flag if flag.starts_with('-') => {
                return usage(format!("unknown option '{flag}' (see dpik --help)"))
            }
            file if a.urdf.is_none() && command != "demo" => a.urdf = Some(PathBuf::from(file)),
            extra => return usage(format!("unexpected argument '{extra}' (see dpik --help)")),
        }
    }
    match command {
        "demo" => {
            if !a.tasks.is_empty() || !a.tracks.is_empty() {
                return usage("demo takes no --task or --track: use dpik run ROBOT.urdf");
            }
            Ok(Command::Demo(a))
        }
        "inspect" if a.urdf.is_none() => {
            usage("inspect needs a URDF file: dpik inspect ROBOT.urdf")
        }
        "inspect" => Ok(Command::Inspect(a)),
        _ if a.urdf.is_none() => {
            usage("run needs a URDF file: dpik run ROBOT.urdf --task LINK:pose:x,y,z,qx,qy,qz,qw")
        }
        _ if a.tasks.is_empty() && a.tracks.is_empty() => {
            usage("run needs at least one --task with a target, or a --track")
        }
        _ => Ok(Command::Run(a)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(s: &str) -> Vec<String> {
        s.split_whitespace().map(String::from).collect()
    }

    #[test]
    fn a_run_line_parses() {
        let Command::Run(a) = parse(&args(
            "run r.urdf --task hand:pose:0.1,0.2,0.3,0,0,0,1 --task foot:position \
             --track foot:circle:0.1,0.5 --period 2ms --ticks 300 --transport inproc --mcap o.mcap",
        ))
        .unwrap() else {
            panic!("not a run")
        };
        assert_eq!(a.urdf, Some(PathBuf::from("r.urdf")));
        assert_eq!(a.tasks[0].position, Some([0.1, 0.2, 0.3]));
        assert_eq!(a.tasks[0].orientation, Some([0.0, 0.0, 0.0, 1.0]));
        assert_eq!(a.tasks[1].kind, "position");
        assert_eq!(a.tracks[0].link(), "foot");
        assert!((a.period - 2e-3).abs() < 1e-15);
        assert_eq!((a.ticks, a.exec), (Some(300), Exec::InProcess));
    }

    #[test]
    fn mistakes_are_one_line_naming_the_argument() {
        for (line, want) in [
            (
                "run r.urdf --task hand:pose:1,2",
                "expected 7 numbers, got 2",
            ),
            ("run r.urdf --task hand:speed", "unknown task kind 'speed'"),
            (
                "run r.urdf --task hand:pose:0,0,0,0,0,0,2",
                "has norm 2.0000",
            ),
            (
                "run r.urdf --task hand:position:a,b,c",
                "'a' is not a number",
            ),
            ("run r.urdf --task h:pose --period fast", "--period fast"),
            ("run r.urdf --task h:pose --ticks -3", "--ticks -3"),
            (
                "run r.urdf --task h:pose --transport udp",
                "--transport udp",
            ),
            (
                "run r.urdf --task h:pose --frobnicate",
                "unknown option '--frobnicate'",
            ),
            ("run r.urdf", "at least one --task"),
            ("run --task h:pose", "run needs a URDF file"),
            ("inspect", "inspect needs a URDF file"),
            ("fly", "unknown command 'fly'"),
            (
                "run r.urdf --track h:square:1",
                "unknown trajectory 'square'",
            ),
            ("run r.urdf --track h:circle:-1,1", "radius must be > 0"),
            (
                "run r.urdf --track h:circle:0.1,1,0,0,0",
                "axis has zero length",
            ),
            ("run r.urdf --task h:pose --mcap", "--mcap needs a value"),
        ] {
            let e = parse(&args(line)).unwrap_err().0;
            assert!(e.contains(want) && !e.contains('\n'), "{line}: {e}");
        }
    }
}
