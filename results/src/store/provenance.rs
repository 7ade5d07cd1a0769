//! Provenance of a results file (`docs/results.md`): the text of every
//! file the sweep's grid was read from (the grid file, the files it
//! includes, the navigation map), so a file says where its numbers came
//! from after the configs changed, and `resume` can rebuild the grid from
//! the file alone. Stored as one JSON string in the root attribute
//! `provenance` (a variable-length string: no size limit of compact
//! attributes), written by a checkpoint like the other extra attributes.

use super::attrs::{self, AttrValue};
use super::error::StoreError;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The root attribute holding the provenance.
pub(crate) const ATTR: &str = "provenance";

/// One source file of a sweep, as it was read.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SourceFile {
    /// What the file was: `grid` (the file named on the command line),
    /// `include` (a file it includes, directly or not) or `map`.
    pub role: String,
    /// Its path as the sweep named it (for `map`: the value of `task.map`,
    /// relative to the grid file's directory).
    pub path: String,
    /// Its whole text.
    pub text: String,
}

/// The source files of a sweep, in the order they were read.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Provenance {
    /// The files.
    pub files: Vec<SourceFile>,
    /// The `--set` overrides given on the command line, as written.
    pub overrides: Vec<String>,
}

impl Provenance {
    /// The file of role `role` (the first, if several).
    pub fn file(&self, role: &str) -> Option<&SourceFile> {
        self.files.iter().find(|f| f.role == role)
    }

    pub(crate) fn to_attr(&self) -> Result<AttrValue, StoreError> {
        let text = serde_json::to_string(self)
            .map_err(|e| StoreError::BadAttribute(format!("`{ATTR}`: {e}")))?;
        if text.contains('\0') {
            return Err(StoreError::BadAttribute(format!(
                "`{ATTR}`: a source file holds a NUL character"
            )));
        }
        Ok(AttrValue::Str(text))
    }
}

/// Reads the provenance of `f`: `None` for a file written before capfarm
/// stored it.
pub(crate) fn read(f: &hdf5::File, path: &Path) -> Result<Option<Provenance>, StoreError> {
    match attrs::read(f, ATTR) {
        None => Ok(None),
        Some(AttrValue::Str(s)) => {
            serde_json::from_str(&s)
                .map(Some)
                .map_err(|e| StoreError::Layout {
                    path: path.into(),
                    what: format!("root attribute `{ATTR}` is not capfarm's provenance JSON: {e}"),
                })
        }
        Some(AttrValue::U64(_)) => Err(StoreError::Layout {
            path: path.into(),
            what: format!("root attribute `{ATTR}` is a number, not provenance JSON"),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::{Provenance, SourceFile};
    use crate::store::test_header::one_config as header;
    use crate::store::{ResultsFile, ResultsStore, StoreError};

    #[test]
    fn provenance_round_trips_and_is_not_an_ordinary_attribute() {
        let dir = std::env::temp_dir().join(format!("capfarm-prov-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let path = dir.join("r.h5");
        let p = Provenance {
            files: vec![
                SourceFile {
                    role: "grid".into(),
                    path: "configs/g.toml".into(),
                    text: "include = \"base/b.toml\"\nname = \"g\"\n".into(),
                },
                SourceFile {
                    role: "map".into(),
                    path: "maps/m.toml".into(),
                    text: "[nodes]\n\u{3c0} = 1\n".into(),
                },
            ],
            overrides: vec!["trials=3".into()],
        };
        let mut s = ResultsStore::open(&path, &header(), false).unwrap();
        s.set_provenance(&p).unwrap();
        assert!(matches!(
            s.set_root_attributes(&[("provenance", crate::store::AttrValue::U64(1))]),
            Err(StoreError::BadAttribute(_))
        ));
        s.finish().unwrap();
        let f = ResultsFile::open(&path).unwrap();
        assert_eq!(f.provenance().unwrap(), Some(p.clone()));
        assert_eq!(
            f.provenance().unwrap().unwrap().file("map").unwrap().path,
            "maps/m.toml"
        );
        drop(f);
        // A file without it reads as `None`.
        let other = dir.join("old.h5");
        ResultsStore::open(&other, &header(), false)
            .unwrap()
            .finish()
            .unwrap();
        assert_eq!(
            ResultsFile::open(&other).unwrap().provenance().unwrap(),
            None
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
