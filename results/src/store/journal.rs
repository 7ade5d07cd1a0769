//! The append-only unit journal `<file>.journal`.
//!
//! ```text
//! header (24 bytes): b"CFJOURN2" | store_id u64 | 0u32 | crc32(previous 20 bytes) u32
//! record:            b"UNIT" | payload_len u64 | crc32(payload_len bytes ‖ payload) u32 | payload
//! payload:           config u64 | trial u64 | n_episodes u64 | n_caps u32 | n_intervals u32
//!                    | 3 × series (return, steps, belief):
//!                        n_chunks u32, then per chunk: len u32 | the chunk's bytes
//!                    | accuracy, precision, recall, hamming f32[n_intervals] each
//! ```
//! The series are the HDF5 chunks as they will be stored (shuffled and
//! deflated, `capfarm_chunk_codec`): a unit is journaled at a tenth of its
//! raw size, and a checkpoint copies the bytes into the file. A journal of
//! another format (e.g. `CFJOURN1` of an older capfarm) reads as having no
//! valid header: its units are run again.
//! All integers and floats little-endian; floats are stored by their bits, so
//! NaN payloads survive. A record is valid when it is complete and its CRC
//! matches; reading stops at the first invalid record (a torn tail left by a
//! kill), and everything from there on is ignored and truncated away.

use std::fs::File;
use std::io::{self, BufReader, Read};
use std::path::Path;

use super::{EncodedUnit, StoreError};
use capfarm_chunk_codec::EncodedSeries;

const FILE_MAGIC: &[u8; 8] = b"CFJOURN2";
const REC_MAGIC: &[u8; 4] = b"UNIT";
/// Length of the journal header.
pub(crate) const HEADER_LEN: u64 = 24;
const REC_HEAD: usize = 4 + 8 + 4;
const FIXED_PAYLOAD: usize = 8 + 8 + 8 + 4 + 4;

/// A decoded record: a unit and the capability count it was written with.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Unit {
    pub n_caps: usize,
    pub unit: EncodedUnit,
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

/// Appends the record of `u` to `out`. `n_caps` is the sweep's.
pub(crate) fn encode(u: &EncodedUnit, n_caps: usize, out: &mut Vec<u8>) {
    let start = out.len();
    out.extend_from_slice(REC_MAGIC);
    out.extend_from_slice(&[0; 8 + 4]); // payload length and crc, filled below
    out.extend_from_slice(&(u.config as u64).to_le_bytes());
    out.extend_from_slice(&(u.trial as u64).to_le_bytes());
    out.extend_from_slice(&(u.series.episodes as u64).to_le_bytes());
    out.extend_from_slice(&(n_caps as u32).to_le_bytes());
    out.extend_from_slice(&(u.accuracy.len() as u32).to_le_bytes());
    for chunks in [&u.series.returns, &u.series.steps, &u.series.beliefs] {
        out.extend_from_slice(&(chunks.len() as u32).to_le_bytes());
        for c in chunks {
            out.extend_from_slice(&(c.len() as u32).to_le_bytes());
            out.extend_from_slice(c);
        }
    }
    for m in [&u.accuracy, &u.precision, &u.recall, &u.hamming] {
        for x in m {
            out.extend_from_slice(&x.to_bits().to_le_bytes());
        }
    }
    let payload_len = (out.len() - start - REC_HEAD) as u64;
    out[start + 4..start + 12].copy_from_slice(&payload_len.to_le_bytes());
    let c = crc32_parts(&out[start + 4..start + 12], &out[start + REC_HEAD..]);
    out[start + 12..start + 16].copy_from_slice(&c.to_le_bytes());
}

/// Reads little-endian fields off the front of a payload.
struct Fields<'a>(&'a [u8]);

impl<'a> Fields<'a> {
    fn bytes(&mut self, n: usize) -> Option<&'a [u8]> {
        if self.0.len() < n {
            return None;
        }
        let (a, b) = self.0.split_at(n);
        self.0 = b;
        Some(a)
    }
    fn u32(&mut self) -> Option<u32> {
        Some(u32::from_le_bytes(self.bytes(4)?.try_into().ok()?))
    }
    fn u64(&mut self) -> Option<u64> {
        Some(u64::from_le_bytes(self.bytes(8)?.try_into().ok()?))
    }
    fn chunks(&mut self) -> Option<Vec<Vec<u8>>> {
        let n = self.u32()? as usize;
        let mut v = Vec::with_capacity(n.min(self.0.len() / 4));
        for _ in 0..n {
            let len = self.u32()? as usize;
            v.push(self.bytes(len)?.to_vec());
        }
        Some(v)
    }
    fn f32s(&mut self, n: usize) -> Option<Vec<f32>> {
        let b = self.bytes(n.checked_mul(4)?)?;
        Some(
            b.chunks_exact(4)
                .map(|x| f32::from_bits(u32::from_le_bytes(x.try_into().unwrap())))
                .collect(),
        )
    }
}

fn decode_payload(p: &[u8]) -> Option<Unit> {
    if p.len() < FIXED_PAYLOAD {
        return None;
    }
    let mut f = Fields(p);
    let config = usize::try_from(f.u64()?).ok()?;
    let trial = usize::try_from(f.u64()?).ok()?;
    let episodes = usize::try_from(f.u64()?).ok()?;
    let n_caps = f.u32()? as usize;
    let ni = f.u32()? as usize;
    let series = EncodedSeries {
        episodes,
        returns: f.chunks()?,
        steps: f.chunks()?,
        beliefs: f.chunks()?,
    };
    let unit = EncodedUnit {
        config,
        trial,
        series,
        accuracy: f.f32s(ni)?,
        precision: f.f32s(ni)?,
        recall: f.f32s(ni)?,
        hamming: f.f32s(ni)?,
    };
    f.0.is_empty().then_some(Unit { n_caps, unit })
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
        scan.units.push((unit.unit.config, unit.unit.trial));
        f(unit).map_err(ReadError::Store)?;
    }
    scan.valid_len = pos;
    scan.torn_bytes = total - pos;
    Ok(Some(scan))
}

// ---- CRC-32 (IEEE 802.3, reflected, as zlib's), slicing by 8 ----

/// CRC-32 (IEEE) of `data` (`crc32fast`: SIMD where the CPU has it).
pub(crate) fn crc32(data: &[u8]) -> u32 {
    crc32fast::hash(data)
}

fn crc32_parts(a: &[u8], b: &[u8]) -> u32 {
    let mut h = crc32fast::Hasher::new();
    h.update(a);
    h.update(b);
    h.finalize()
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
        let m = vec![0.25, weird_nan];
        let unit = EncodedUnit {
            config: 7,
            trial: 2,
            series: EncodedSeries {
                episodes: 3,
                returns: vec![vec![1, 2, 3], vec![]],
                steps: vec![vec![9; 300]],
                beliefs: vec![vec![4], vec![5, 6]],
            },
            accuracy: m.clone(),
            precision: m.clone(),
            recall: vec![-0.0, 1.0],
            hamming: m,
        };
        let mut buf = Vec::new();
        encode(&unit, 2, &mut buf);
        let u = decode_payload(&buf[REC_HEAD..]).unwrap();
        assert_eq!(u.n_caps, 2);
        assert_eq!(u.unit.series, unit.series);
        assert_eq!(u.unit.accuracy[1].to_bits(), 0x7fa0_0001);
        assert_eq!(u.unit.recall[0].to_bits(), (-0.0f32).to_bits());
        assert_eq!((u.unit.config, u.unit.trial), (7, 2));
        assert!(decode_payload(&buf[REC_HEAD..buf.len() - 1]).is_none());
        let mut longer = buf[REC_HEAD..].to_vec();
        longer.push(0);
        assert!(decode_payload(&longer).is_none());
    }

    #[test]
    fn header_round_trips_and_detects_damage() {
        let mut h = header(0xDEAD_BEEF_1234);
        assert_eq!(parse_header(&h), Some(0xDEAD_BEEF_1234));
        h[9] ^= 1;
        assert_eq!(parse_header(&h), None);
    }
}
