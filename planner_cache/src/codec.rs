//! The compact binary value stored in Redis: a whole candidate list.
//!
//! Layout: `[FORMAT, n, (m_0, e_0), …, (m_{n-1}, e_{n-1})]`, two bytes per
//! plan: `m = kind << 7 | x << 4 | y` (place: `x` slot, `y` colour; swap:
//! `x = a`, `y = b`) and `e` = `L_e` after the move.

use crate::plan::{Move, Plan};

/// Why a value read from the shared tier was not used (it is then
/// recomputed and written back, docs/reliability.md).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RejectedValue {
    /// No bytes at all.
    #[error("empty value")]
    Empty,
    /// A format byte this version does not write.
    #[error("unknown format byte {0}")]
    UnknownFormat(u8),
    /// The format byte and nothing else.
    #[error("truncated value")]
    Truncated,
    /// The plan count does not match the length.
    #[error("length {len} does not hold {n} plans")]
    Length {
        /// The value's length in bytes.
        len: usize,
        /// The plan count it records.
        n: u8,
    },
    /// Well-formed, but not what the planner answers for the query.
    #[error("{stored} plans stored where the planner gives {want} (or different ones)")]
    NotThePlannersAnswer {
        /// Plans in the value.
        stored: usize,
        /// Plans the planner gives.
        want: usize,
    },
}

/// Format byte leading every value.
const FORMAT: u8 = 1;

/// Encodes a candidate list.
pub fn encode(plans: &[Plan]) -> Vec<u8> {
    let mut out = Vec::with_capacity(2 + 2 * plans.len());
    out.push(FORMAT);
    out.push(plans.len() as u8);
    for p in plans {
        let m = match p.mv {
            Move::Place { slot, colour } => (slot & 7) << 4 | (colour & 15),
            Move::Swap { a, b } => 1 << 7 | (a & 7) << 4 | (b & 15),
        };
        out.extend([m, p.l_e_after]);
    }
    out
}

/// Decodes a value; `Err` says why it is not one.
pub fn decode(bytes: &[u8]) -> Result<Vec<Plan>, RejectedValue> {
    let (&format, rest) = bytes.split_first().ok_or(RejectedValue::Empty)?;
    if format != FORMAT {
        return Err(RejectedValue::UnknownFormat(format));
    }
    let (&n, body) = rest.split_first().ok_or(RejectedValue::Truncated)?;
    if body.len() != 2 * n as usize {
        return Err(RejectedValue::Length {
            len: bytes.len(),
            n,
        });
    }
    Ok(body
        .chunks_exact(2)
        .map(|c| {
            let (m, e) = (c[0], c[1]);
            let (x, y) = ((m >> 4) & 7, m & 15);
            let mv = if m >> 7 == 0 {
                Move::Place { slot: x, colour: y }
            } else {
                Move::Swap { a: x, b: y }
            };
            Plan { mv, l_e_after: e }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip() {
        let plans = vec![
            Plan {
                mv: Move::Place { slot: 5, colour: 3 },
                l_e_after: 2,
            },
            Plan {
                mv: Move::Swap { a: 0, b: 5 },
                l_e_after: 2,
            },
        ];
        let bytes = encode(&plans);
        assert_eq!(bytes.len(), 6);
        assert_eq!(decode(&bytes).unwrap(), plans);
    }

    #[test]
    fn garbage_is_rejected_with_the_reason() {
        assert_eq!(decode(b""), Err(RejectedValue::Empty));
        assert_eq!(decode(b"\x02\x00"), Err(RejectedValue::UnknownFormat(2)));
        assert_eq!(decode(b"\x01"), Err(RejectedValue::Truncated));
        assert_eq!(
            decode(b"\x01\x03\x00"),
            Err(RejectedValue::Length { len: 3, n: 3 })
        );
        assert_eq!(
            decode(b"hello world"),
            Err(RejectedValue::UnknownFormat(b'h'))
        );
    }
}
