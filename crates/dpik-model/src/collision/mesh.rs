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
        // `package:///P/…` (an empty authority, as some URDFs write it) is
        // `package://P/…`.
        let rest = rest.trim_start_matches('/');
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

/// The vertices of the mesh at `path` (STL, binary or ASCII; OBJ;
/// COLLADA, its nodes' transforms and unit applied — by mesh-loader), each
/// scaled by `scale` per axis, or why not.
pub(crate) fn vertices(path: &Path, scale: [f64; 3]) -> Result<Vec<[f64; 3]>, String> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    if !matches!(ext.as_str(), "stl" | "obj" | "dae") {
        return Err(format!(
            "mesh {} is a '.{ext}' file; dpik reads STL, OBJ and COLLADA (.dae) meshes (convert \
             it, or give the link a primitive <collision>)",
            path.display()
        ));
    }
    let cannot = |e: std::io::Error| format!("cannot read mesh {}: {e}", path.display());
    let loader = mesh_loader::Loader::default();
    let scene = if ext == "stl" {
        let mut bytes = std::fs::read(path).map_err(cannot)?;
        // A binary STL whose 80-byte header begins "solid" (some exporters
        // write one) is told from an ASCII one by its size: 84 bytes and 50
        // a triangle.
        if let Some(count) = bytes.get(80..84) {
            let count = u32::from_le_bytes([count[0], count[1], count[2], count[3]]) as usize;
            if bytes.starts_with(b"solid")
                && count.checked_mul(50).and_then(|n| n.checked_add(84)) == Some(bytes.len())
            {
                bytes[..5].copy_from_slice(b"     ");
            }
        }
        loader.load_stl_from_slice(&bytes, path).map_err(cannot)?
    } else {
        loader.load(path).map_err(cannot)?
    };
    let points: Vec<[f64; 3]> = (scene.meshes.iter())
        .flat_map(|m| m.vertices.iter())
        .map(|v| {
            [
                f64::from(v[0]) * scale[0],
                f64::from(v[1]) * scale[1],
                f64::from(v[2]) * scale[2],
            ]
        })
        .collect();
    if points.is_empty() {
        return Err(format!("mesh {} has no vertices", path.display()));
    }
    Ok(points)
}
