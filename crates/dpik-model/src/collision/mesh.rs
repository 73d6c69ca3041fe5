//! Mesh files named by a URDF: their paths resolved as ROS tools resolve
//! them, their vertices read (STL, OBJ), scaled.

use std::path::{Path, PathBuf};

/// The file a URDF's mesh `filename` names, for a URDF read from `urdf`
/// (`None`: a string, which has no folder):
///
/// - `package://P/rest`: `D/P/rest` for each folder `D` of
///   `ROS_PACKAGE_PATH` (or `D/rest` where `D` is itself named `P`), then
///   `D/share/P/rest` for each prefix of `AMENT_PREFIX_PATH`, then, from
///   the URDF's folder up to the file system's root, each ancestor `A`
///   named `P` (`A/rest`) or holding a folder `P` (`A/P/rest`): the first
///   that exists;
/// - `file://PATH`: `PATH`;
/// - anything else: relative to the URDF's folder (or absolute).
///
/// Fails naming where it looked.
pub(crate) fn resolve(filename: &str, urdf: Option<&Path>) -> Result<PathBuf, String> {
    let folder = urdf.and_then(Path::parent).map(|p| {
        if p.as_os_str().is_empty() {
            Path::new(".")
        } else {
            p
        }
    });
    if let Some(rest) = filename.strip_prefix("package://") {
        let (package, rest) = rest.split_once('/').unwrap_or((rest, ""));
        if package.is_empty() {
            return Err(format!("mesh '{filename}' names no package"));
        }
        let mut tried: Vec<PathBuf> = Vec::new();
        let env_dirs = |var: &str| -> Vec<PathBuf> {
            std::env::var_os(var)
                .map(|v| {
                    std::env::split_paths(&v)
                        .filter(|p| !p.as_os_str().is_empty())
                        .collect()
                })
                .unwrap_or_default()
        };
        for d in env_dirs("ROS_PACKAGE_PATH") {
            if d.file_name().is_some_and(|n| n == package) {
                tried.push(d.join(rest));
            }
            tried.push(d.join(package).join(rest));
        }
        for d in env_dirs("AMENT_PREFIX_PATH") {
            tried.push(d.join("share").join(package).join(rest));
        }
        if let Some(folder) = folder {
            let start = folder
                .canonicalize()
                .unwrap_or_else(|_| folder.to_path_buf());
            for a in start.ancestors() {
                if a.file_name().is_some_and(|n| n == package) {
                    tried.push(a.join(rest));
                }
                tried.push(a.join(package).join(rest));
            }
        }
        return match tried.iter().find(|p| p.is_file()) {
            Some(p) => Ok(p.clone()),
            None if tried.is_empty() => Err(format!(
                "mesh '{filename}': package '{package}' cannot be found: the URDF was not read from a \
                 file and neither ROS_PACKAGE_PATH nor AMENT_PREFIX_PATH is set"
            )),
            None => Err(format!(
                "mesh '{filename}': no file at any of {} places package '{package}' may be \
                 (ROS_PACKAGE_PATH, AMENT_PREFIX_PATH, the URDF's folder and its ancestors), \
                 first {}",
                tried.len(),
                tried[0].display()
            )),
        };
    }
    let path = Path::new(filename.strip_prefix("file://").unwrap_or(filename));
    let path = if path.is_absolute() {
        path.to_path_buf()
    } else {
        match folder {
            Some(f) => f.join(path),
            None => {
                return Err(format!(
                    "mesh '{filename}' is relative and the URDF was not read from a file"
                ))
            }
        }
    };
    if path.is_file() {
        Ok(path)
    } else {
        Err(format!("mesh '{filename}': no file {}", path.display()))
    }
}

/// The vertices of the mesh at `path` (STL, binary or ASCII; OBJ, every
/// object in it), each scaled by `scale` per axis, or why not.
pub(crate) fn vertices(path: &Path, scale: [f64; 3]) -> Result<Vec<[f64; 3]>, String> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let scaled = |p: [f64; 3]| [p[0] * scale[0], p[1] * scale[1], p[2] * scale[2]];
    let points: Vec<[f64; 3]> = match ext.as_str() {
        "stl" => {
            let mut file = std::fs::File::open(path)
                .map_err(|e| format!("cannot read mesh {}: {e}", path.display()))?;
            let mesh = stl_io::read_stl(&mut file)
                .map_err(|e| format!("mesh {} is not a readable STL file: {e}", path.display()))?;
            mesh.vertices
                .iter()
                .map(|v| scaled([f64::from(v[0]), f64::from(v[1]), f64::from(v[2])]))
                .collect()
        }
        "obj" => {
            let (models, _) = tobj::load_obj(path, &tobj::LoadOptions::default())
                .map_err(|e| format!("mesh {} is not a readable OBJ file: {e}", path.display()))?;
            models
                .iter()
                .flat_map(|m| m.mesh.positions.chunks_exact(3))
                .map(|c| scaled([f64::from(c[0]), f64::from(c[1]), f64::from(c[2])]))
                .collect()
        }
        other => {
            return Err(format!(
                "mesh {} is a '.{other}' file; dpik reads STL and OBJ meshes (convert it, or give \
                 the link a primitive <collision>)",
                path.display()
            ))
        }
    };
    if points.is_empty() {
        return Err(format!("mesh {} has no vertices", path.display()));
    }
    Ok(points)
}
