//! Reading the attributes of a results file whatever string type the
//! writer chose (variable- or fixed-length, ASCII or UTF-8, scalar or 1-D).

use hdf5::types::{FixedAscii, FixedUnicode, TypeDescriptor, VarLenAscii, VarLenUnicode};
use hdf5::{Attribute, Location};

/// The strings an attribute holds (one for a scalar).
pub fn strings(attr: &Attribute) -> hdf5::Result<Vec<String>> {
    let desc = attr.dtype()?.to_descriptor()?;
    let scalar = attr.is_scalar();
    Ok(match desc {
        TypeDescriptor::VarLenUnicode => read::<VarLenUnicode>(attr, scalar)?
            .into_iter()
            .map(|s| s.as_str().to_owned())
            .collect(),
        TypeDescriptor::VarLenAscii => read::<VarLenAscii>(attr, scalar)?
            .into_iter()
            .map(|s| s.as_str().to_owned())
            .collect(),
        TypeDescriptor::FixedAscii(_) => read::<FixedAscii<1024>>(attr, scalar)?
            .into_iter()
            .map(|s| s.as_str().to_owned())
            .collect(),
        TypeDescriptor::FixedUnicode(_) => read::<FixedUnicode<1024>>(attr, scalar)?
            .into_iter()
            .map(|s| s.as_str().to_owned())
            .collect(),
        other => return Err(format!("expected a string, found {other}").into()),
    })
}

fn read<T: hdf5::H5Type>(attr: &Attribute, scalar: bool) -> hdf5::Result<Vec<T>> {
    if scalar {
        Ok(vec![attr.read_scalar::<T>()?])
    } else {
        attr.read_raw::<T>()
    }
}

/// One string attribute of `loc`, or a one-line error naming it.
pub fn string(loc: &Location, name: &str, where_: &str) -> Result<String, String> {
    let attr = loc
        .attr(name)
        .map_err(|_| format!("{where_}: no attribute `{name}`"))?;
    let v = strings(&attr).map_err(|e| format!("{where_}: attribute `{name}`: {e}"))?;
    Ok(v.join(","))
}

/// A list-of-strings attribute: a 1-D string array, or one string whose
/// items are separated by commas or whitespace (a JSON list also parses).
pub fn string_list(loc: &Location, name: &str, where_: &str) -> Result<Vec<String>, String> {
    let attr = loc
        .attr(name)
        .map_err(|_| format!("{where_}: no attribute `{name}`"))?;
    let v = strings(&attr).map_err(|e| format!("{where_}: attribute `{name}`: {e}"))?;
    if v.len() != 1 {
        return Ok(v);
    }
    Ok(v[0]
        .split(|c: char| c == ',' || c.is_whitespace() || "[]\"'".contains(c))
        .filter(|s| !s.is_empty())
        .map(str::to_owned)
        .collect())
}

/// A bit vector attribute (`true_capabilities`): integers, or a string of
/// `0`/`1` characters in capability order.
pub fn bits(loc: &Location, name: &str, where_: &str) -> Result<Vec<u8>, String> {
    let attr = loc
        .attr(name)
        .map_err(|_| format!("{where_}: no attribute `{name}`"))?;
    let bad = |e: hdf5::Error| format!("{where_}: attribute `{name}`: {e}");
    let desc = attr.dtype().and_then(|d| d.to_descriptor()).map_err(bad)?;
    match desc {
        TypeDescriptor::Unsigned(_) | TypeDescriptor::Integer(_) | TypeDescriptor::Boolean => {
            if attr.is_scalar() {
                Ok(vec![attr.read_scalar::<u8>().map_err(bad)?])
            } else {
                attr.read_raw::<u8>().map_err(bad)
            }
        }
        _ => {
            let s = strings(&attr).map_err(bad)?.join("");
            s.chars()
                .filter(|c| !c.is_whitespace() && *c != ',')
                .map(|c| match c {
                    '0' => Ok(0),
                    '1' => Ok(1),
                    _ => Err(format!("{where_}: attribute `{name}` is not bits: {s:?}")),
                })
                .collect()
        }
    }
}
