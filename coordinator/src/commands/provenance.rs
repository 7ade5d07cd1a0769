//! The source files of a sweep, stored in its results file
//! ([`Provenance`], `docs/results.md`): the grid file, every file it
//! includes, the navigation map, and the `--set` overrides. `resume` reads
//! the map back from the file, so it works from any directory and after
//! the configs changed (the grid hash still guards against a different
//! grid).

use anyhow::{bail, Context, Result};
use capfarm_results::{Provenance, SourceFile};
use std::path::{Component, Path, PathBuf};

/// The provenance of the grid read from `grid_path` with overrides `sets`
/// (`resolved_toml`: the grid as resolved, for the map's path).
pub fn collect(grid_path: &Path, sets: &[String], resolved_toml: &str) -> Result<Provenance> {
    let mut files = Vec::new();
    walk(grid_path, "grid", &mut files, 0)?;
    for map in map_paths(resolved_toml) {
        let dir = grid_path.parent().unwrap_or(Path::new("."));
        let text = std::fs::read_to_string(dir.join(&map))
            .with_context(|| format!("cannot read the map `{}`", dir.join(&map).display()))?;
        files.push(SourceFile {
            role: "map".into(),
            path: map,
            text,
        });
    }
    Ok(Provenance {
        files,
        overrides: sets.to_vec(),
    })
}

/// Every map a resolved grid names: `task.map`, then the values of a
/// `task.map` axis (`[grid] "task.map" = [...]`, docs/grids.md), each once.
fn map_paths(resolved_toml: &str) -> Vec<String> {
    let Ok(t) = resolved_toml.parse::<toml::Table>() else {
        return Vec::new();
    };
    let base = t.get("task").and_then(|x| x.get("map")).into_iter();
    let axis = t
        .get("grid")
        .and_then(|g| g.get("task.map"))
        .and_then(|v| v.as_array())
        .into_iter()
        .flatten();
    let mut maps: Vec<String> = Vec::new();
    for m in base.chain(axis).filter_map(|v| v.as_str()) {
        if !maps.iter().any(|x| x == m) {
            maps.push(m.to_owned());
        }
    }
    maps
}

/// `path` and, depth first in the order listed, the files it includes
/// (the grid loader has already checked the chain: no cycles).
fn walk(path: &Path, role: &str, out: &mut Vec<SourceFile>, depth: usize) -> Result<()> {
    if depth > 32 {
        bail!("{}: includes nest deeper than 32", path.display());
    }
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read grid file `{}`", path.display()))?;
    let includes: Vec<String> = text
        .parse::<toml::Table>()
        .ok()
        .and_then(|t| t.get("include").cloned())
        .map(|v| match v {
            toml::Value::String(s) => vec![s],
            toml::Value::Array(a) => a
                .into_iter()
                .filter_map(|x| x.as_str().map(str::to_owned))
                .collect(),
            _ => Vec::new(),
        })
        .unwrap_or_default();
    out.push(SourceFile {
        role: role.into(),
        path: path.display().to_string(),
        text,
    });
    let dir = path.parent().unwrap_or(Path::new("."));
    for rel in includes {
        walk(&dir.join(rel), "include", out, depth + 1)?;
    }
    Ok(())
}

/// A directory holding the stored map at its relative path, for rebuilding
/// the grid of a results file without the configs it came from; removed
/// on drop. `None` when the file stores no map (or one at a path that
/// leaves the directory).
pub struct StoredMap {
    dir: PathBuf,
}

impl StoredMap {
    /// Writes the maps of `p` (the grid's and those of a `task.map` axis),
    /// if any, under a fresh scratch directory.
    pub fn write(p: &Provenance) -> Result<Option<StoredMap>> {
        let maps: Vec<&SourceFile> = p.files.iter().filter(|f| f.role == "map").collect();
        let inside = |m: &&SourceFile| {
            Path::new(&m.path)
                .components()
                .all(|c| matches!(c, Component::Normal(_) | Component::CurDir))
        };
        if maps.is_empty() || !maps.iter().all(inside) {
            return Ok(None);
        }
        let dir = std::env::temp_dir().join(format!("capfarm-resume-{}", std::process::id()));
        let stored = StoredMap { dir };
        for map in maps {
            let path = stored.dir.join(&map.path);
            if let Some(parent) = path.parent() {
                std::fs::create_dir_all(parent)
                    .with_context(|| format!("cannot create `{}`", parent.display()))?;
            }
            std::fs::write(&path, &map.text)
                .with_context(|| format!("cannot write `{}`", path.display()))?;
        }
        Ok(Some(stored))
    }

    /// The directory to resolve the grid's relative paths from.
    pub fn dir(&self) -> &Path {
        &self.dir
    }
}

impl Drop for StoredMap {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}
