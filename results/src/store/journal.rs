//! The append-only unit journal `<file>.journal`.
//!
//! ```text
//! header (24 bytes): b"CFJOURN1" | store_id u64 | 0u32 | crc32(previous 20 bytes) u32
//! record:            b"UNIT" | payload_len u64 | crc32(payload_len bytes ‖ payload) u32 | payload
//! payload:           config u64 | trial u64 | n_episodes u64 | n_caps u32 | n_intervals u32
//!                    | returns f32[n_episodes] | steps u32[n_episodes]
//!                    | beliefs f32[n_episodes·n_caps]
//!                    | accuracy, precision, recall, hamming f32[n_intervals] each
//! ```
//! All integers and floats little-endian; floats are stored by their bits, so
//! NaN payloads survive. A record is valid when it is complete and its CRC
//! matches; reading stops at the first invalid record (a torn tail left by a
//! kill), and everything from there on is ignored and truncated away.

use std::fs::File;
use std::io::{self, BufReader, Read};
use std::path::Path;

use super::{StoreError, UnitRecord};

const FILE_MAGIC: &[u8; 8] = b"CFJOURN1";
const REC_MAGIC: &[u8; 4] = b"UNIT";
/// Length of the journal header.
pub(crate) const HEADER_LEN: u64 = 24;
const REC_HEAD: usize = 4 + 8 + 4;
const FIXED_PAYLOAD: usize = 8 + 8 + 8 + 4 + 4;

/// A decoded unit, owned.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Unit {
    pub config: usize,
    pub trial: usize,
    pub n_caps: usize,
    pub returns: Vec<f32>,
    pub steps: Vec<u32>,
    pub beliefs: Vec<f32>,
    pub accuracy: Vec<f32>,
    pub precision: Vec<f32>,
    pub recall: Vec<f32>,
    pub hamming: Vec<f32>,
}

/// The journal header for `store_id`.
pub(crate) fn header(store_id: u64) -> [u8; HEADER_LEN as usize] {
    let mut h = [0u8; HEADER_LEN as usize];
    h[..8].copy_from_slice(FILE_MAGIC);
    h[8..16].copy_from_slice(&store_id.to_le_bytes());
    let c = crc32(&h[..20]);
    h[20..24].copy_from_slice(&c.to_le_bytes());
    h
}

fn parse_header(h: &[u8]) -> Option<u64> {
    if h.len() < HEADER_LEN as usize || &h[..8] != FILE_MAGIC {
        return None;
    }
    let c = u32::from_le_bytes(h[20..24].try_into().ok()?);
    if crc32(&h[..20]) != c {
        return None;
    }
    Some(u64::from_le_bytes(h[8..16].try_into().ok()?))
}

/// Appends the encoded record of `rec` to `out`. `n_caps` is the sweep's.
pub(crate) fn encode(rec: &UnitRecord<'_>, n_caps: usize, out: &mut Vec<u8>) {
    let n = rec.returns.len();
    let ni = rec.accuracy.len();
    let payload_len = FIXED_PAYLOAD + 4 * (2 * n + rec.beliefs.len() + 4 * ni);
    out.reserve(REC_HEAD + payload_len);
    let start = out.len();
    out.extend_from_slice(REC_MAGIC);
    out.extend_from_slice(&(payload_len as u64).to_le_bytes());
    out.extend_from_slice(&[0; 4]); // crc, filled below
    out.extend_from_slice(&(rec.config as u64).to_le_bytes());
    out.extend_from_slice(&(rec.trial as u64).to_le_bytes());
    out.extend_from_slice(&(n as u64).to_le_bytes());
    out.extend_from_slice(&(n_caps as u32).to_le_bytes());
    out.extend_from_slice(&(ni as u32).to_le_bytes());
    put_f32(out, rec.returns);
    for v in rec.steps {
        out.extend_from_slice(&v.to_le_bytes());
    }
    put_f32(out, rec.beliefs);
    put_f32(out, rec.accuracy);
    put_f32(out, rec.precision);
    put_f32(out, rec.recall);
    put_f32(out, rec.hamming);
    debug_assert_eq!(out.len() - start, REC_HEAD + payload_len);
    let c = crc32_parts(&out[start + 4..start + 12], &out[start + REC_HEAD..]);
    out[start + 12..start + 16].copy_from_slice(&c.to_le_bytes());
}

fn put_f32(out: &mut Vec<u8>, v: &[f32]) {
    for x in v {
        out.extend_from_slice(&x.to_bits().to_le_bytes());
    }
}

fn decode_payload(p: &[u8]) -> Option<Unit> {
    if p.len() < FIXED_PAYLOAD {
        return None;
    }
    let u64_at = |i: usize| u64::from_le_bytes(p[i..i + 8].try_into().unwrap());
    let u32_at = |i: usize| u32::from_le_bytes(p[i..i + 4].try_into().unwrap());
    let config = usize::try_from(u64_at(0)).ok()?;
    let trial = usize::try_from(u64_at(8)).ok()?;
    let n = usize::try_from(u64_at(16)).ok()?;
    let n_caps = u32_at(24) as usize;
    let ni = u32_at(28) as usize;
    let words = n.checked_mul(2 + n_caps)?.checked_add(ni.checked_mul(4)?)?;
    if p.len() != FIXED_PAYLOAD + words.checked_mul(4)? {
        return None;
    }
    let mut at = FIXED_PAYLOAD;
    let mut take = |k: usize| {
        let s = &p[at..at + 4 * k];
        at += 4 * k;
        s
    };
    let f32s = |s: &[u8]| -> Vec<f32> {
        s.chunks_exact(4)
            .map(|b| f32::from_bits(u32::from_le_bytes(b.try_into().unwrap())))
            .collect()
    };
    let returns = f32s(take(n));
    let steps = take(n)
        .chunks_exact(4)
        .map(|b| u32::from_le_bytes(b.try_into().unwrap()))
        .collect();
    let beliefs = f32s(take(n * n_caps));
    let accuracy = f32s(take(ni));
    let precision = f32s(take(ni));
    let recall = f32s(take(ni));
    let hamming = f32s(take(ni));
    Some(Unit {
        config,
        trial,
        n_caps,
        returns,
        steps,
        beliefs,
        accuracy,
        precision,
        recall,
        hamming,
    })
}

/// What [`scan`] found in a journal.
#[derive(Debug)]
pub(crate) struct Scan {
    /// The store id in the header; `None` if the header is missing or torn.
    pub store_id: Option<u64>,
    /// Length of the valid prefix (header and whole, checksummed records).
    pub valid_len: u64,
    /// Bytes after the valid prefix (a torn record, usually).
    pub torn_bytes: u64,
    /// (config, trial) of each valid record, in journal order.
    pub units: Vec<(usize, usize)>,
}

/// Reads the journal at `path` and calls `f` on each valid record in order,
/// stopping at the first invalid one. `Ok(None)` if there is no journal.
pub(crate) fn read<F>(path: &Path, f: F) -> Result<Option<Scan>, StoreError>
where
    F: FnMut(Unit) -> Result<(), StoreError>,
{
    let file = match File::open(path) {
        Ok(file) => file,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(StoreError::io("read the journal", path)(e)),
    };
    read_from(file, f).map_err(|e| match e {
        ReadError::Io(e) => StoreError::io("read the journal", path)(e),
        ReadError::Store(e) => e,
    })
}

enum ReadError {
    Io(io::Error),
    Store(StoreError),
}

impl From<io::Error> for ReadError {
    fn from(e: io::Error) -> Self {
        ReadError::Io(e)
    }
}

fn read_from<F>(file: File, mut f: F) -> Result<Option<Scan>, ReadError>
where
    F: FnMut(Unit) -> Result<(), StoreError>,
{
    let total = file.metadata()?.len();
    let mut r = BufReader::with_capacity(1 << 20, file);
    let mut head = [0u8; HEADER_LEN as usize];
    let store_id = if total >= HEADER_LEN {
        r.read_exact(&mut head)?;
        parse_header(&head)
    } else {
        None
    };
    let mut scan = Scan {
        store_id,
        valid_len: 0,
        torn_bytes: total,
        units: Vec::new(),
    };
    if store_id.is_none() {
        return Ok(Some(scan));
    }
    let mut pos = HEADER_LEN;
    let mut rec_head = [0u8; REC_HEAD];
    let mut payload = Vec::new();
    loop {
        if total - pos < REC_HEAD as u64 {
            break;
        }
        r.read_exact(&mut rec_head)?;
        if &rec_head[..4] != REC_MAGIC {
            break;
        }
        let len = u64::from_le_bytes(rec_head[4..12].try_into().unwrap());
        if len > total - pos - REC_HEAD as u64 {
            break;
        }
        payload.resize(len as usize, 0);
        r.read_exact(&mut payload)?;
        let c = u32::from_le_bytes(rec_head[12..16].try_into().unwrap());
        if crc32_parts(&rec_head[4..12], &payload) != c {
            break;
        }
        let Some(unit) = decode_payload(&payload) else {
            break;
        };
        pos += REC_HEAD as u64 + len;
        scan.units.push((unit.config, unit.trial));
        f(unit).map_err(ReadError::Store)?;
    }
    scan.valid_len = pos;
    scan.torn_bytes = total - pos;
    Ok(Some(scan))
}

// ---- CRC-32 (IEEE 802.3, reflected, as zlib's), slicing by 8 ----

const fn crc_tables() -> [[u32; 256]; 8] {
    let mut t = [[0u32; 256]; 8];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
            k += 1;
        }
        t[0][i] = c;
        i += 1;
    }
    let mut i = 0;
    while i < 256 {
        let mut s = 1;
        while s < 8 {
            let prev = t[s - 1][i];
            t[s][i] = (prev >> 8) ^ t[0][(prev & 0xFF) as usize];
            s += 1;
        }
        i += 1;
    }
    t
}

static CRC: [[u32; 256]; 8] = crc_tables();

fn crc_update(mut c: u32, data: &[u8]) -> u32 {
    let mut chunks = data.chunks_exact(8);
    for b in &mut chunks {
        let lo = c ^ u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        c = CRC[7][(lo & 0xFF) as usize]
            ^ CRC[6][((lo >> 8) & 0xFF) as usize]
            ^ CRC[5][((lo >> 16) & 0xFF) as usize]
            ^ CRC[4][(lo >> 24) as usize]
            ^ CRC[3][b[4] as usize]
            ^ CRC[2][b[5] as usize]
            ^ CRC[1][b[6] as usize]
            ^ CRC[0][b[7] as usize];
    }
    for &b in chunks.remainder() {
        c = CRC[0][((c ^ b as u32) & 0xFF) as usize] ^ (c >> 8);
    }
    c
}

/// CRC-32 of `data`.
pub(crate) fn crc32(data: &[u8]) -> u32 {
    !crc_update(!0, data)
}

fn crc32_parts(a: &[u8], b: &[u8]) -> u32 {
    !crc_update(crc_update(!0, a), b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_matches_the_standard_check_value() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
        let long: Vec<u8> = (0..1000u32).map(|i| (i * 7 + 3) as u8).collect();
        // byte-at-a-time reference
        let mut c = !0u32;
        for &b in &long {
            c ^= b as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    0xEDB8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
        }
        assert_eq!(crc32(&long), !c);
        assert_eq!(crc32_parts(&long[..13], &long[13..]), !c);
    }

    #[test]
    fn record_round_trips_bit_for_bit() {
        let weird_nan = f32::from_bits(0x7fa0_0001);
        let returns = [1.5, weird_nan, -0.0];
        let steps = [3, 0, u32::MAX];
        let beliefs = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6];
        let m = [0.25, 0.5];
        let rec = UnitRecord {
            config: 7,
            trial: 2,
            returns: &returns,
            steps: &steps,
            beliefs: &beliefs,
            accuracy: &m,
            precision: &m,
            recall: &m,
            hamming: &m,
        };
        let mut buf = Vec::new();
        encode(&rec, 2, &mut buf);
        let u = decode_payload(&buf[REC_HEAD..]).unwrap();
        assert_eq!((u.config, u.trial, u.n_caps), (7, 2, 2));
        assert_eq!(u.returns[1].to_bits(), 0x7fa0_0001);
        assert_eq!(u.returns[2].to_bits(), (-0.0f32).to_bits());
        assert_eq!(u.steps, steps);
        assert_eq!(u.beliefs, beliefs);
        assert!(decode_payload(&buf[REC_HEAD..buf.len() - 1]).is_none());
    }

    #[test]
    fn header_round_trips_and_detects_damage() {
        let mut h = header(0xDEAD_BEEF_1234);
        assert_eq!(parse_header(&h), Some(0xDEAD_BEEF_1234));
        h[9] ^= 1;
        assert_eq!(parse_header(&h), None);
    }
}
