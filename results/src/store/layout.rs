//! The HDF5 layout (see `docs/results.md`): creating a file and reading its
//! header back (writing units into it: `merge.rs`).

use std::collections::BTreeMap;
use std::fs;
use std::io::Read;
use std::path::Path;

use hdf5::types::VarLenUnicode;
use hdf5::{File, Group, Location};

use super::{ConfigMeta, StoreError, SweepHeader, FACTORS};
use capfarm_chunk_codec::ChunkLayout;

/// Value of the root attribute `capfarm_results_format`.
pub(crate) const FORMAT: u32 = 1;
/// deflate level of the episode-length datasets. Workers compress with
/// zlib-rs; on navigation_q (10 trials) level 2 stores 26.5 MB at 14.5 s of
/// CPU, level 1 39.2 MB at 14.4 s, level 4 26.0 MB at 16.7 s.
const DEFLATE_LEVEL: u8 = 2;

/// The chunk geometry and compression of the episode-length datasets of a
/// file with header `h` (chunks of ~16,384 values, shuffle + deflate).
pub(crate) fn chunk_layout(h: &SweepHeader) -> ChunkLayout {
    ChunkLayout::new(h.episodes, h.capabilities.len(), DEFLATE_LEVEL)
}

/// HDF5's file signature (capfarm writes no user block, so it is at offset 0).
const HDF5_SIGNATURE: [u8; 8] = [0x89, b'H', b'D', b'F', b'\r', b'\n', 0x1a, b'\n'];

/// The names of the per-config datasets, as written.
pub const DATASETS: [&str; 9] = [
    "return",
    "steps",
    "belief",
    "accuracy",
    "precision",
    "recall",
    "hamming",
    "episodes",
    "done",
];

/// Opens (or creates) an HDF5 file the way the store always does:
///
/// * HDF5's own file locking off: the store never writes a file anyone else
///   reads (it writes a private `<file>.tmp` and renames it), its single
///   writer is guarded by `<file>.lock`, and libhdf5 opens files without
///   `O_CLOEXEC`, so a lock taken here would be inherited by any process
///   spawned meanwhile (a worker) and would then block readers;
/// * the descriptor marked close-on-exec right after the open, so such a
///   child does not keep an old version of the file alive either;
/// * strong close: closing the file closes everything in it.
pub(crate) fn h5_file(path: &Path, mode: hdf5::OpenMode) -> hdf5::Result<File> {
    let f = File::with_options()
        .with_fapl(|p| {
            p.fclose_degree(hdf5::file::FileCloseDegree::Strong)
                .file_locking(false)
        })
        .open_as(path, mode)?;
    set_cloexec(path);
    Ok(f)
}

/// Marks every descriptor of this process that refers to `path` close-on-exec.
fn set_cloexec(path: &Path) {
    #[cfg(target_os = "linux")]
    {
        let Ok(target) = fs::canonicalize(path) else {
            return;
        };
        let Ok(dir) = fs::read_dir("/proc/self/fd") else {
            return;
        };
        for entry in dir.flatten() {
            let Some(fd) = entry
                .file_name()
                .to_str()
                .and_then(|n| n.parse::<i32>().ok())
            else {
                continue;
            };
            if fs::read_link(entry.path()).is_ok_and(|l| l == target) {
                // SAFETY: F_GETFD/F_SETFD on a descriptor number only change its flags.
                unsafe {
                    let flags = libc::fcntl(fd, libc::F_GETFD);
                    if flags >= 0 {
                        libc::fcntl(fd, libc::F_SETFD, flags | libc::FD_CLOEXEC);
                    }
                }
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = path;
}

/// `/configs/0007`.
pub(crate) fn group_name(id: usize) -> String {
    format!("configs/{id:04}")
}

/// Group names of `/configs` in the order of their ids: padded to four
/// digits only, so from id 10000 on a string sort would put `10000`
/// between `1000` and `1001`. A name that is not a number goes last (it
/// is refused when read).
fn by_id(names: &mut [String]) {
    names.sort_by_cached_key(|n| (n.parse::<usize>().unwrap_or(usize::MAX), n.clone()));
}

fn vlu(s: &str, what: &str) -> Result<VarLenUnicode, StoreError> {
    s.parse::<VarLenUnicode>()
        .map_err(|_| StoreError::BadHeader(format!("{what} contains a NUL character")))
}

fn put_str(loc: &Location, name: &str, v: &str) -> Result<(), StoreError> {
    let s = vlu(v, name)?;
    loc.new_attr::<VarLenUnicode>()
        .shape(())
        .create(name)
        .and_then(|a| a.write_scalar(&s))
        .map_err(|e| StoreError::BadHeader(format!("cannot store attribute `{name}`: {e}")))
}

fn put_u64(loc: &Location, name: &str, v: u64) -> hdf5::Result<()> {
    loc.new_attr::<u64>()
        .shape(())
        .create(name)?
        .write_scalar(&v)
}

/// What is wrong with a header's dimensions, if anything: every one of
/// trials, episodes and intervals at least 1, at least one capability.
fn dims_problem(trials: usize, episodes: usize, intervals: usize, caps: usize) -> Option<String> {
    if trials == 0 || episodes == 0 || intervals == 0 {
        return Some(format!(
            "trials ({trials}), episodes ({episodes}) and intervals ({intervals}) must all be at least 1"
        ));
    }
    (caps == 0).then(|| "no capabilities (at least one is needed)".into())
}

/// Checks what the layout needs of a header (when a file is created, and
/// when one is opened: [`read_info`]).
pub(crate) fn validate_header(h: &SweepHeader) -> Result<(), StoreError> {
    let bad = |m: String| Err(StoreError::BadHeader(m));
    if let Some(m) = dims_problem(h.trials, h.episodes, h.intervals, h.capabilities.len()) {
        return bad(m);
    }
    if h.grid_hash.is_empty() {
        return bad("empty grid_hash".into());
    }
    let mut seen = std::collections::BTreeSet::new();
    for c in &h.configs {
        if !seen.insert(c.id) {
            return bad(format!("config id {} appears twice", c.id));
        }
        for (k, _) in &c.params {
            if k.is_empty() || FACTORS.contains(&k.as_str()) || k == PARAMS_ATTR {
                return bad(format!(
                    "config {}: `{k}` cannot name an extra axis (the configuration's attributes are {} and {PARAMS_ATTR})",
                    c.id,
                    FACTORS.join(", ")
                ));
            }
        }
        if c.true_capabilities.len() != h.capabilities.len() {
            return bad(format!(
                "config {} has {} true_capabilities, the sweep has {} capabilities",
                c.id,
                c.true_capabilities.len(),
                h.capabilities.len()
            ));
        }
    }
    Ok(())
}

/// Creates (truncating) the complete, empty results file at `path`.
pub(crate) fn create(path: &Path, h: &SweepHeader, store_id: u64) -> Result<(), StoreError> {
    let h5 = StoreError::h5;
    let f = h5_file(path, hdf5::OpenMode::Create).map_err(h5("create", path))?;
    {
        let root: &Location = &f;
        put_u64(root, "store_id", store_id).map_err(h5("write attributes of", path))?;
        root.new_attr::<u32>()
            .shape(())
            .create("capfarm_results_format")
            .and_then(|a| a.write_scalar(&FORMAT))
            .map_err(h5("write attributes of", path))?;
        put_str(root, "capfarm_version", &h.capfarm_version)?;
        put_str(root, "grid", &h.grid)?;
        put_str(root, "grid_hash", &h.grid_hash)?;
        put_str(root, "grid_toml", &h.grid_toml)?;
        let caps = h
            .capabilities
            .iter()
            .map(|c| vlu(c, "a capability name"))
            .collect::<Result<Vec<_>, _>>()?;
        root.new_attr_builder()
            .with_data(caps.as_slice())
            .create("capabilities")
            .map_err(h5("write attributes of", path))?;
        put_u64(root, "trials", h.trials as u64).map_err(h5("write attributes of", path))?;
        put_u64(root, "episodes", h.episodes as u64).map_err(h5("write attributes of", path))?;
        put_u64(root, "intervals", h.intervals as u64).map_err(h5("write attributes of", path))?;

        let configs = f
            .create_group("configs")
            .map_err(h5("create /configs in", path))?;
        drop(configs);
        for c in &h.configs {
            create_config(&f, h, c, path)?;
        }
    }
    f.close().map_err(h5("close", path))
}

fn create_config(f: &File, h: &SweepHeader, c: &ConfigMeta, p: &Path) -> Result<(), StoreError> {
    let h5 = |op| StoreError::h5(op, p);
    let g = f
        .create_group(&group_name(c.id))
        .map_err(h5("create a config group in"))?;
    let loc: &Location = &g;
    put_str(loc, "task", &c.task)?;
    put_str(loc, "algorithm", &c.algorithm)?;
    put_str(loc, "init_policy", &c.init_policy)?;
    put_str(loc, "estimator", &c.estimator)?;
    put_str(loc, "exploration", &c.exploration)?;
    loc.new_attr_builder()
        .with_data(c.true_capabilities.as_slice())
        .create("true_capabilities")
        .map_err(h5("write attributes of"))?;
    // The extra axes (docs/grids.md): their keys in `params`, each value
    // as a string attribute named by its key.
    if !c.params.is_empty() {
        let names = c
            .params
            .iter()
            .map(|(k, _)| vlu(k, "a parameter name"))
            .collect::<Result<Vec<_>, _>>()?;
        loc.new_attr_builder()
            .with_data(names.as_slice())
            .create(PARAMS_ATTR)
            .map_err(h5("write attributes of"))?;
        for (k, v) in &c.params {
            put_str(loc, k, v)?;
        }
    }

    let (t, e, n, k) = (h.trials, h.episodes, h.capabilities.len(), h.intervals);
    let l = chunk_layout(h);
    let (ce, cb) = (l.series_chunk, l.belief_chunk);
    let mk = |r: hdf5::Result<hdf5::Dataset>| r.map(drop).map_err(h5("create datasets in"));
    mk(g.new_dataset::<f32>()
        .shape([t, e])
        .chunk([1, ce])
        .shuffle()
        .deflate(DEFLATE_LEVEL)
        .fill_value(f32::NAN)
        .create("return"))?;
    mk(g.new_dataset::<u32>()
        .shape([t, e])
        .chunk([1, ce])
        .shuffle()
        .deflate(DEFLATE_LEVEL)
        .fill_value(0u32)
        .create("steps"))?;
    mk(g.new_dataset::<f32>()
        .shape([t, e, n])
        .chunk([1, cb, n])
        .shuffle()
        .deflate(DEFLATE_LEVEL)
        .fill_value(f32::NAN)
        .create("belief"))?;
    for name in ["accuracy", "precision", "recall", "hamming"] {
        mk(g.new_dataset::<f32>()
            .shape([t, k])
            .fill_value(f32::NAN)
            .create(name))?;
    }
    mk(g.new_dataset::<u32>()
        .shape([t])
        .fill_value(0u32)
        .create("episodes"))?;
    mk(g.new_dataset::<u8>()
        .shape([t])
        .fill_value(0u8)
        .create("done"))?;
    Ok(())
}

/// What a results file says about itself.
#[derive(Debug, Clone)]
pub(crate) struct FileInfo {
    pub header: SweepHeader,
    pub store_id: u64,
    /// Config id → `done` flags, one per trial.
    pub done: BTreeMap<usize, Vec<u8>>,
}

/// Opens `path` read-only as a capfarm results file, telling apart "not
/// HDF5", "not capfarm's" and "damaged". Never modifies the file.
pub(crate) fn open_existing(path: &Path) -> Result<File, StoreError> {
    let mut sig = [0u8; 8];
    let n = fs::File::open(path)
        .and_then(|mut f| {
            let mut got = 0;
            while got < 8 {
                match f.read(&mut sig[got..])? {
                    0 => break,
                    k => got += k,
                }
            }
            Ok(got)
        })
        .map_err(StoreError::io("read", path))?;
    if n < 8 || sig != HDF5_SIGNATURE {
        return Err(StoreError::NotHdf5 { path: path.into() });
    }
    let f = h5_file(path, hdf5::OpenMode::Read).map_err(StoreError::h5("open", path))?;
    let root: &Location = &f;
    match root
        .attr("capfarm_results_format")
        .and_then(|a| a.read_scalar::<u32>())
    {
        Ok(FORMAT) => {}
        Ok(v) => {
            return Err(StoreError::NotCapfarm {
                path: path.into(),
                what: format!("results format {v}, this capfarm reads format {FORMAT}"),
            })
        }
        Err(_) => {
            return Err(StoreError::NotCapfarm {
                path: path.into(),
                what: "no `capfarm_results_format` attribute".into(),
            })
        }
    }
    Ok(f)
}

fn get_str(loc: &Location, name: &str, path: &Path) -> Result<String, StoreError> {
    loc.attr(name)
        .and_then(|a| a.read_scalar::<VarLenUnicode>())
        .map(|s| s.as_str().to_owned())
        .map_err(|e| StoreError::Layout {
            path: path.into(),
            what: format!("attribute `{name}`: {e}"),
        })
}

/// The attribute listing a configuration's extra-axis keys.
const PARAMS_ATTR: &str = "params";

/// The extra axes of `/configs/<name>` (none when it has no `params`).
fn read_params(
    loc: &Location,
    name: &str,
    path: &Path,
) -> Result<Vec<(String, String)>, StoreError> {
    let Ok(a) = loc.attr(PARAMS_ATTR) else {
        return Ok(Vec::new());
    };
    let keys = a
        .read_raw::<VarLenUnicode>()
        .map_err(|e| StoreError::Layout {
            path: path.into(),
            what: format!("/configs/{name} attribute `{PARAMS_ATTR}`: {e}"),
        })?;
    keys.iter()
        .map(|k| Ok((k.as_str().to_owned(), get_str(loc, k.as_str(), path)?)))
        .collect()
}

fn get_u64(loc: &Location, name: &str, path: &Path) -> Result<u64, StoreError> {
    loc.attr(name)
        .and_then(|a| a.read_scalar::<u64>())
        .map_err(|e| StoreError::Layout {
            path: path.into(),
            what: format!("attribute `{name}`: {e}"),
        })
}

fn usize_of(v: u64, name: &str, path: &Path) -> Result<usize, StoreError> {
    usize::try_from(v).map_err(|_| StoreError::Layout {
        path: path.into(),
        what: format!("`{name}` = {v} is too large"),
    })
}

/// Reads the header, store id and `done` flags of an open results file, and
/// checks that every dataset has the shape the header implies.
pub(crate) fn read_info(f: &File, path: &Path, with_done: bool) -> Result<FileInfo, StoreError> {
    let layout = |what: String| StoreError::Layout {
        path: path.into(),
        what,
    };
    let root: &Location = f;
    let store_id = get_u64(root, "store_id", path)?;
    let capabilities = root
        .attr("capabilities")
        .and_then(|a| a.read_raw::<VarLenUnicode>())
        .map_err(|e| layout(format!("attribute `capabilities`: {e}")))?
        .iter()
        .map(|s| s.as_str().to_owned())
        .collect::<Vec<_>>();
    let trials = usize_of(get_u64(root, "trials", path)?, "trials", path)?;
    let episodes = usize_of(get_u64(root, "episodes", path)?, "episodes", path)?;
    let intervals = usize_of(get_u64(root, "intervals", path)?, "intervals", path)?;
    let n = capabilities.len();
    // Before the datasets: a shape with a 0 in it would match them.
    if let Some(m) = dims_problem(trials, episodes, intervals, n) {
        return Err(layout(format!("root attributes: {m}")));
    }

    let configs_g = f
        .group("configs")
        .map_err(|e| layout(format!("group /configs: {e}")))?;
    let mut names = configs_g
        .member_names()
        .map_err(|e| layout(format!("group /configs: {e}")))?;
    by_id(&mut names);
    let mut configs = Vec::with_capacity(names.len());
    let mut done = BTreeMap::new();
    for name in names {
        let id: usize = name
            .parse()
            .map_err(|_| layout(format!("/configs/{name} is not a zero-padded config id")))?;
        let g: Group = configs_g
            .group(&name)
            .map_err(|e| layout(format!("/configs/{name}: {e}")))?;
        let loc: &Location = &g;
        let true_capabilities = loc
            .attr("true_capabilities")
            .and_then(|a| a.read_raw::<u8>())
            .map_err(|e| {
                layout(format!(
                    "/configs/{name} attribute `true_capabilities`: {e}"
                ))
            })?;
        configs.push(ConfigMeta {
            id,
            task: get_str(loc, "task", path)?,
            algorithm: get_str(loc, "algorithm", path)?,
            init_policy: get_str(loc, "init_policy", path)?,
            true_capabilities,
            estimator: get_str(loc, "estimator", path)?,
            exploration: get_str(loc, "exploration", path)?,
            params: read_params(loc, &name, path)?,
        });
        let expect: [(&str, Vec<usize>); 9] = [
            ("return", vec![trials, episodes]),
            ("steps", vec![trials, episodes]),
            ("belief", vec![trials, episodes, n]),
            ("accuracy", vec![trials, intervals]),
            ("precision", vec![trials, intervals]),
            ("recall", vec![trials, intervals]),
            ("hamming", vec![trials, intervals]),
            ("episodes", vec![trials]),
            ("done", vec![trials]),
        ];
        for (ds, shape) in expect {
            let d = g
                .dataset(ds)
                .map_err(|e| layout(format!("/configs/{name}/{ds}: {e}")))?;
            if d.shape() != shape {
                return Err(layout(format!(
                    "/configs/{name}/{ds} has shape {:?}, the header implies {:?}",
                    d.shape(),
                    shape
                )));
            }
            if with_done && ds == "done" {
                let v = d
                    .read_raw::<u8>()
                    .map_err(|e| layout(format!("/configs/{name}/done: {e}")))?;
                done.insert(id, v);
            }
        }
    }
    let header = SweepHeader {
        capfarm_version: get_str(root, "capfarm_version", path)?,
        grid: get_str(root, "grid", path)?,
        grid_hash: get_str(root, "grid_hash", path)?,
        grid_toml: get_str(root, "grid_toml", path)?,
        capabilities,
        configs,
        trials,
        episodes,
        intervals,
    };
    // What the store refuses to create, it refuses to read (a configuration
    // whose true capabilities do not match the capabilities, …).
    validate_header(&header).map_err(|e| match e {
        StoreError::BadHeader(m) => layout(format!("header: {m}")),
        e => e,
    })?;
    Ok(FileInfo {
        header,
        store_id,
        done,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn configuration_groups_are_read_in_the_order_of_their_ids() {
        let mut names: Vec<String> = ["1001", "10000", "0999", "1000", "0007", "x"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        by_id(&mut names);
        assert_eq!(names, ["0007", "0999", "1000", "1001", "10000", "x"]);
    }
}
