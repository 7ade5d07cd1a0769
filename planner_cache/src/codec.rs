//! The compact binary value stored in Redis: a whole candidate list.
//!
//! Layout: `[FORMAT, n, (m_0, e_0), …, (m_{n-1}, e_{n-1})]`, two bytes per
//! plan: `m = kind << 7 | x << 4 | y` (place: `x` slot, `y` colour; swap:
//! `x = a`, `y = b`) and `e` = `L_e` after the move.

use crate::plan::{Move, Plan};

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
pub fn decode(bytes: &[u8]) -> Result<Vec<Plan>, String> {
    let (&format, rest) = bytes.split_first().ok_or("empty value")?;
    if format != FORMAT {
        return Err(format!("unknown format byte {format}"));
    }
    let (&n, body) = rest.split_first().ok_or("truncated value")?;
    if body.len() != 2 * n as usize {
        return Err(format!("length {} does not hold {n} plans", bytes.len()));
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
    fn garbage_is_rejected() {
        assert!(decode(b"").is_err());
        assert!(decode(b"\x02\x00").is_err());
        assert!(decode(b"\x01\x03\x00").is_err());
        assert!(decode(b"hello world").is_err());
    }
}
