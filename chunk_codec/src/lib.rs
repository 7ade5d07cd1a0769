//! The chunks of a results file's episode series, encoded exactly as
//! HDF5's filter pipeline `shuffle` + `deflate` stores them, so that they
//! can be written with `H5Dwrite_chunk` and read back by any HDF5 reader.
//!
//! Why: compressing ~240 kB of series per navigation unit costs more CPU
//! than anything else the coordinator does; done in the single writer it
//! competes with the workers for the cores (and caps the farm's speed-up),
//! done by each worker it scales with them. The writer then only journals
//! and stores bytes (`docs/results.md`).
//!
//! A series of `episodes` values per trial (`return` f32, `steps` u32) is
//! cut into chunks of [`ChunkLayout::series_chunk`] values; `belief`
//! (`episodes × n_caps` f32) into chunks of [`ChunkLayout::belief_chunk`]
//! episodes. Every chunk is stored whole: the last one, and a trial with
//! fewer episodes than the file has room for, is padded with the dataset's
//! fill value (NaN for floats, 0 for `steps`), as HDF5 itself does.

use flate2::write::ZlibEncoder;
use flate2::Compression;
use serde::{Deserialize, Serialize};
use std::io::Write;

/// Target number of values per chunk of an episode series.
pub const CHUNK_ELEMS: usize = 16_384;

/// The chunk geometry and compression of a results file's episode series.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChunkLayout {
    /// Episodes each trial has room for.
    pub episodes: usize,
    /// Capabilities (values per episode of `belief`).
    pub n_caps: usize,
    /// Episodes per chunk of `return` and `steps`.
    pub series_chunk: usize,
    /// Episodes per chunk of `belief`.
    pub belief_chunk: usize,
    /// deflate level (0–9).
    pub level: u8,
}

/// A unit's episode series, encoded chunk by chunk (see the crate docs).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct EncodedSeries {
    /// Episodes the unit ran (≤ the layout's `episodes`).
    pub episodes: usize,
    /// Chunks of `return`, in order.
    pub returns: Vec<Vec<u8>>,
    /// Chunks of `steps`, in order.
    pub steps: Vec<Vec<u8>>,
    /// Chunks of `belief`, in order.
    pub beliefs: Vec<Vec<u8>>,
}

impl ChunkLayout {
    /// The layout of a file with `episodes` per trial and `n_caps`
    /// capabilities: chunks of about [`CHUNK_ELEMS`] values.
    pub fn new(episodes: usize, n_caps: usize, level: u8) -> Self {
        let e = episodes.max(1);
        ChunkLayout {
            episodes,
            n_caps,
            series_chunk: e.min(CHUNK_ELEMS),
            belief_chunk: e.min((CHUNK_ELEMS / n_caps.max(1)).max(1)),
            level,
        }
    }

    /// Chunks per trial of `return` and `steps`.
    pub fn series_chunks(&self) -> usize {
        self.episodes.div_ceil(self.series_chunk)
    }

    /// Chunks per trial of `belief`.
    pub fn belief_chunks(&self) -> usize {
        self.episodes.div_ceil(self.belief_chunk)
    }

    /// Encodes one unit's series; fails if they do not fit the layout.
    pub fn encode(
        &self,
        returns: &[f32],
        steps: &[u32],
        beliefs: &[f32],
    ) -> Result<EncodedSeries, SeriesMismatch> {
        let n = returns.len();
        if n > self.episodes || steps.len() != n || beliefs.len() != n * self.n_caps {
            return Err(SeriesMismatch {
                returns: n,
                steps: steps.len(),
                beliefs: beliefs.len(),
                episodes: self.episodes,
                n_caps: self.n_caps,
            });
        }
        let bits: Vec<u32> = returns.iter().map(|v| v.to_bits()).collect();
        let belief_bits: Vec<u32> = beliefs.iter().map(|v| v.to_bits()).collect();
        let nan = f32::NAN.to_bits();
        let cut = |values: &[u32], per_chunk: usize, chunks: usize, fill: u32| {
            (0..chunks)
                .map(|c| {
                    let from = (c * per_chunk).min(values.len());
                    let to = ((c + 1) * per_chunk).min(values.len());
                    encode_chunk(&values[from..to], per_chunk, fill, self.level)
                })
                .collect()
        };
        let nb = self.belief_chunk * self.n_caps;
        Ok(EncodedSeries {
            episodes: n,
            returns: cut(&bits, self.series_chunk, self.series_chunks(), nan),
            steps: cut(steps, self.series_chunk, self.series_chunks(), 0),
            beliefs: cut(&belief_bits, nb, self.belief_chunks(), nan),
        })
    }
}

/// A unit's series that do not fit the layout ([`ChunkLayout::encode`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{returns} returns, {steps} steps, {beliefs} beliefs do not fit {episodes} episodes × {n_caps} capabilities")]
pub struct SeriesMismatch {
    /// Returns given.
    pub returns: usize,
    /// Steps given.
    pub steps: usize,
    /// Beliefs given.
    pub beliefs: usize,
    /// Episodes of the layout.
    pub episodes: usize,
    /// Capabilities of the layout.
    pub n_caps: usize,
}

/// One chunk of 4-byte values: `values` padded with `fill` to `len`,
/// shuffled (HDF5's shuffle filter: all first bytes, then all second
/// bytes, …) and zlib-compressed (HDF5's deflate filter).
pub fn encode_chunk(values: &[u32], len: usize, fill: u32, level: u8) -> Vec<u8> {
    debug_assert!(values.len() <= len);
    let mut shuffled = vec![0u8; 4 * len];
    let (b0, rest) = shuffled.split_at_mut(len);
    let (b1, rest) = rest.split_at_mut(len);
    let (b2, b3) = rest.split_at_mut(len);
    let padded = values
        .iter()
        .copied()
        .chain(std::iter::repeat(fill))
        .take(len);
    for (i, v) in padded.enumerate() {
        let [x0, x1, x2, x3] = v.to_le_bytes();
        b0[i] = x0;
        b1[i] = x1;
        b2[i] = x2;
        b3[i] = x3;
    }
    let mut z = ZlibEncoder::new(Vec::with_capacity(len / 2), Compression::new(level as u32));
    z.write_all(&shuffled)
        .and_then(|()| z.finish())
        .expect("compressing into memory cannot fail")
}

/// Decodes a chunk of `len` 4-byte values (the inverse of
/// [`encode_chunk`]); for tests and checks.
pub fn decode_chunk(bytes: &[u8], len: usize) -> Result<Vec<u32>, String> {
    use std::io::Read;
    let mut shuffled = Vec::with_capacity(4 * len);
    flate2::read::ZlibDecoder::new(bytes)
        .read_to_end(&mut shuffled)
        .map_err(|e| format!("chunk does not decompress: {e}"))?;
    if shuffled.len() != 4 * len {
        return Err(format!(
            "chunk holds {} bytes, expected {}",
            shuffled.len(),
            4 * len
        ));
    }
    Ok((0..len)
        .map(|i| {
            u32::from_le_bytes([
                shuffled[i],
                shuffled[len + i],
                shuffled[2 * len + i],
                shuffled[3 * len + i],
            ])
        })
        .collect())
}

/// Decodes a series' chunks of `len` values each ([`decode_chunk`]), in
/// order, into one run of values (padding included); for checks.
pub fn decode_chunks(chunks: &[Vec<u8>], len: usize) -> Result<Vec<u32>, String> {
    let mut values = Vec::with_capacity(chunks.len() * len);
    for c in chunks {
        values.extend(decode_chunk(c, len)?);
    }
    Ok(values)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_round_trip_with_padding() {
        let l = ChunkLayout::new(40_000, 2, 1);
        assert_eq!((l.series_chunk, l.belief_chunk), (16_384, 8_192));
        assert_eq!((l.series_chunks(), l.belief_chunks()), (3, 5));
        let n = 30_001; // fewer episodes than the layout holds
        let returns: Vec<f32> = (0..n).map(|i| (i as f32).sin() * 40.0).collect();
        let steps: Vec<u32> = (0..n as u32).map(|i| i % 500).collect();
        let beliefs: Vec<f32> = (0..2 * n).map(|i| 1.0 / (1 + i) as f32).collect();
        let e = l.encode(&returns, &steps, &beliefs).unwrap();
        assert_eq!(e.episodes, n);
        let back: Vec<u32> = e
            .returns
            .iter()
            .flat_map(|c| decode_chunk(c, l.series_chunk).unwrap())
            .collect();
        assert_eq!(back.len(), 3 * 16_384);
        assert!(back[..n]
            .iter()
            .zip(&returns)
            .all(|(b, r)| *b == r.to_bits()));
        assert!(back[n..].iter().all(|b| f32::from_bits(*b).is_nan()));
        let s: Vec<u32> = e
            .steps
            .iter()
            .flat_map(|c| decode_chunk(c, l.series_chunk).unwrap())
            .collect();
        assert_eq!(&s[..n], &steps[..]);
        assert!(s[n..].iter().all(|&v| v == 0));
        let b: Vec<u32> = e
            .beliefs
            .iter()
            .flat_map(|c| decode_chunk(c, 2 * l.belief_chunk).unwrap())
            .collect();
        assert!(b[..2 * n]
            .iter()
            .zip(&beliefs)
            .all(|(x, y)| *x == y.to_bits()));
        assert!(l.encode(&returns, &steps[1..], &beliefs).is_err());
    }

    #[test]
    fn shuffle_puts_equal_bytes_together() {
        let c = encode_chunk(&[0x0403_0201, 0x0807_0605], 2, 0, 0);
        // Level 0 stores: after the 2-byte zlib header and the 5-byte
        // stored-block header, the shuffled bytes appear as they are.
        assert_eq!(&c[7..15], &[1, 5, 2, 6, 3, 7, 4, 8]);
        assert_eq!(decode_chunk(&c, 2).unwrap(), [0x0403_0201, 0x0807_0605]);
        assert!(decode_chunk(&c, 3).is_err());
    }
}
