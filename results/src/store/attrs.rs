//! Extra root attributes of a results file, set by the sweep (e.g. the
//! plan-cache statistics `plan_cache_*`), written only by a checkpoint so
//! they reach the file in the same atomic replacement as the units.

use super::error::StoreError;
use hdf5::types::VarLenUnicode;
use hdf5::{File, Location};

/// The value of an extra root attribute.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AttrValue {
    /// An unsigned 64-bit integer scalar.
    U64(u64),
    /// A UTF-8 string scalar.
    Str(String),
}

/// Root attributes the store itself owns; [`check_name`] refuses them.
const RESERVED: &[&str] = &[
    "store_id",
    "capfarm_results_format",
    "capfarm_version",
    "grid",
    "grid_hash",
    "grid_toml",
    "capabilities",
    "trials",
    "episodes",
    "intervals",
    super::provenance::ATTR,
];

/// Refuses names the store owns, empty names and names HDF5 cannot hold.
pub(crate) fn check_name(name: &str) -> Result<(), StoreError> {
    let bad = |why: &str| Err(StoreError::BadAttribute(format!("`{name}` {why}")));
    if name.is_empty() {
        return bad("is not an attribute name");
    }
    if name.contains('\0') || name.contains('/') {
        return bad("contains `/` or a NUL character");
    }
    if RESERVED.contains(&name) {
        return bad("is written by the results store itself");
    }
    Ok(())
}

/// Writes (replacing) `attrs` on the root of `f`.
pub(crate) fn write(f: &File, attrs: &[(String, AttrValue)]) -> Result<(), hdf5::Error> {
    let root: &Location = f;
    for (name, value) in attrs {
        if root.attr(name).is_ok() {
            root.delete_attr(name)?;
        }
        match value {
            AttrValue::U64(v) => root
                .new_attr::<u64>()
                .shape(())
                .create(name.as_str())?
                .write_scalar(v)?,
            AttrValue::Str(s) => {
                let v: VarLenUnicode = s.parse().map_err(|_| {
                    hdf5::Error::from(format!("attribute `{name}` holds a NUL character"))
                })?;
                root.new_attr::<VarLenUnicode>()
                    .shape(())
                    .create(name.as_str())?
                    .write_scalar(&v)?
            }
        }
    }
    Ok(())
}

/// Reads root attribute `name` of `f` as a u64 or a string; `None` when
/// absent or of another type.
pub(crate) fn read(f: &File, name: &str) -> Option<AttrValue> {
    let root: &Location = f;
    let a = root.attr(name).ok()?;
    if let Ok(v) = a.read_scalar::<u64>() {
        return Some(AttrValue::U64(v));
    }
    a.read_scalar::<VarLenUnicode>()
        .ok()
        .map(|s| AttrValue::Str(s.as_str().to_string()))
}

#[cfg(test)]
mod tests {
    use super::AttrValue;
    use crate::store::test_header::one_config as header;
    use crate::store::{ResultsFile, ResultsStore, StoreError};

    #[test]
    fn root_attributes_reach_the_file_at_finish_and_can_be_replaced() {
        let dir = std::env::temp_dir().join(format!("capfarm-attrs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let path = dir.join("r.h5");
        let mut s = ResultsStore::open(&path, &header(), false).unwrap();
        s.set_root_attributes(&[
            ("plan_cache", AttrValue::Str("memory".into())),
            ("plan_cache_misses", AttrValue::U64(7)),
        ])
        .unwrap();
        assert!(matches!(
            s.set_root_attributes(&[("grid", AttrValue::U64(1))]),
            Err(StoreError::BadAttribute(_))
        ));
        assert!(s
            .set_root_attributes(&[("x", AttrValue::Str("a\0b".into()))])
            .is_err());
        // Not in the file before a checkpoint.
        assert_eq!(
            ResultsFile::open(&path)
                .unwrap()
                .root_attribute("plan_cache_misses"),
            None
        );
        s.finish().unwrap();
        let f = ResultsFile::open(&path).unwrap();
        assert_eq!(
            f.root_attribute("plan_cache_misses"),
            Some(AttrValue::U64(7))
        );
        assert_eq!(
            f.root_attribute("plan_cache"),
            Some(AttrValue::Str("memory".into()))
        );
        drop(f);
        let mut s = ResultsStore::open(&path, &header(), false).unwrap();
        s.set_root_attributes(&[("plan_cache_misses", AttrValue::U64(9))])
            .unwrap();
        s.finish().unwrap();
        let f = ResultsFile::open(&path).unwrap();
        assert_eq!(
            f.root_attribute("plan_cache_misses"),
            Some(AttrValue::U64(9))
        );
        assert_eq!(f.header().grid, "g", "the header is intact");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
