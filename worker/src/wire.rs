//! The explicit little-endian encoding of a [`TrialOutput`], as results
//! travel from a worker to the coordinator.
//!
//! ```text
//! b"CFT1"
//! env_steps u64, estimator_updates u64, estimated_steps u64
//! 7 arrays, each: len u32, then len values (4 bytes each):
//!   returns f32, steps u32, beliefs f32, accuracy f32, precision f32,
//!   recall f32, hamming f32
//! ```
//! Floats are sent as their bit patterns, so a round trip is bit for bit
//! (NaN payloads included).
//!
//! When the sweep's header gives a chunk layout, a worker encodes the three
//! episode series itself (`capfarm_chunk_codec`) and sends them as the
//! results file's chunks ([`encode_result`], magic `CFT2`): the same as
//! above with `returns`, `steps`, `beliefs` empty, followed by
//! `episodes u64` and, for each of the three series, `n_chunks u32` and per
//! chunk `len u32` + its bytes.

use capfarm_chunk_codec::EncodedSeries;
use capfarm_method::TrialOutput;

/// Why a message is not a trial result.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    /// It does not start with `CFT1` or `CFT2`.
    #[error("trial result: not a capfarm trial result (bad magic)")]
    BadMagic,
    /// It ends inside a field.
    #[error("trial result: truncated message")]
    Truncated,
    /// An array's length runs past the message.
    #[error("trial result: array of {0} values does not fit the message")]
    ArrayTooLong(usize),
    /// A chunk's length runs past the message.
    #[error("trial result: chunk does not fit the message")]
    ChunkTooLong,
    /// More episodes than this machine can index.
    #[error("trial result: too many episodes")]
    TooManyEpisodes,
    /// Bytes left after the last field.
    #[error("trial result: {0} unexpected bytes at the end")]
    TrailingBytes(usize),
}

const MAGIC: &[u8; 4] = b"CFT1";
const MAGIC_SERIES: &[u8; 4] = b"CFT2";

/// A unit's result as it arrives from a worker.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct UnitResult {
    /// The trial's output; when `series` is `Some`, its `returns`, `steps`
    /// and `beliefs` are empty (they are in `series`).
    pub output: TrialOutput,
    /// The episode series as the results file's chunks, if the worker
    /// encoded them.
    pub series: Option<EncodedSeries>,
}

/// Encodes `out`, its episode series as chunks of `series` if given (the
/// series must be those of `out`, already encoded).
pub fn encode_result(out: &TrialOutput, series: Option<&EncodedSeries>) -> Vec<u8> {
    let Some(series) = series else {
        return encode(out);
    };
    let small = TrialOutput {
        returns: Vec::new(),
        steps: Vec::new(),
        beliefs: Vec::new(),
        accuracy: out.accuracy.clone(),
        precision: out.precision.clone(),
        recall: out.recall.clone(),
        hamming: out.hamming.clone(),
        ..*out
    };
    let mut b = encode(&small);
    b[..4].copy_from_slice(MAGIC_SERIES);
    b.extend_from_slice(&(series.episodes as u64).to_le_bytes());
    for chunks in [&series.returns, &series.steps, &series.beliefs] {
        b.extend_from_slice(&(chunks.len() as u32).to_le_bytes());
        for c in chunks {
            b.extend_from_slice(&(c.len() as u32).to_le_bytes());
            b.extend_from_slice(c);
        }
    }
    b
}

/// Decodes what [`encode`] or [`encode_result`] wrote; a malformed message
/// is an error.
pub fn decode_result(bytes: &[u8]) -> Result<UnitResult, WireError> {
    if bytes.get(..4) != Some(MAGIC_SERIES) {
        return Ok(UnitResult {
            output: decode(bytes)?,
            series: None,
        });
    }
    let mut r = Reader(&bytes[4..]);
    let output = decode_body(&mut r)?;
    let episodes = usize::try_from(r.u64()?).map_err(|_| WireError::TooManyEpisodes)?;
    let mut series = EncodedSeries {
        episodes,
        ..Default::default()
    };
    for chunks in [&mut series.returns, &mut series.steps, &mut series.beliefs] {
        let n = u32::from_le_bytes(r.take()?) as usize;
        for _ in 0..n {
            let len = u32::from_le_bytes(r.take()?) as usize;
            if r.0.len() < len {
                return Err(WireError::ChunkTooLong);
            }
            let (c, rest) = r.0.split_at(len);
            chunks.push(c.to_vec());
            r.0 = rest;
        }
    }
    if !r.0.is_empty() {
        return Err(WireError::TrailingBytes(r.0.len()));
    }
    Ok(UnitResult {
        output,
        series: Some(series),
    })
}

/// Encodes `out` (see the module docs).
pub fn encode(out: &TrialOutput) -> Vec<u8> {
    let n = out.returns.len() + out.steps.len() + out.beliefs.len() + 4 * out.accuracy.len();
    let mut b = Vec::with_capacity(4 + 24 + 28 + 4 * n);
    b.extend_from_slice(MAGIC);
    for v in [out.env_steps, out.estimator_updates, out.estimated_steps] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    put_f32(&mut b, &out.returns);
    b.extend_from_slice(&(out.steps.len() as u32).to_le_bytes());
    for v in &out.steps {
        b.extend_from_slice(&v.to_le_bytes());
    }
    for a in [
        &out.beliefs,
        &out.accuracy,
        &out.precision,
        &out.recall,
        &out.hamming,
    ] {
        put_f32(&mut b, a);
    }
    b
}

fn put_f32(b: &mut Vec<u8>, a: &[f32]) {
    b.extend_from_slice(&(a.len() as u32).to_le_bytes());
    for v in a {
        b.extend_from_slice(&v.to_bits().to_le_bytes());
    }
}

struct Reader<'a>(&'a [u8]);

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> Result<[u8; N], WireError> {
        if self.0.len() < N {
            return Err(WireError::Truncated);
        }
        let mut a = [0u8; N];
        a.copy_from_slice(&self.0[..N]);
        self.0 = &self.0[N..];
        Ok(a)
    }
    fn u64(&mut self) -> Result<u64, WireError> {
        self.take().map(u64::from_le_bytes)
    }
    fn u32s(&mut self) -> Result<Vec<u32>, WireError> {
        let n = u32::from_le_bytes(self.take()?) as usize;
        if self.0.len() < n.saturating_mul(4) {
            return Err(WireError::ArrayTooLong(n));
        }
        (0..n)
            .map(|_| self.take().map(u32::from_le_bytes))
            .collect()
    }
    fn f32s(&mut self) -> Result<Vec<f32>, WireError> {
        Ok(self.u32s()?.into_iter().map(f32::from_bits).collect())
    }
}

/// Decodes what [`encode`] wrote; a malformed message is an error.
pub fn decode(bytes: &[u8]) -> Result<TrialOutput, WireError> {
    let mut r = Reader(bytes);
    if &r.take::<4>()? != MAGIC {
        return Err(WireError::BadMagic);
    }
    let out = decode_body(&mut r)?;
    if !r.0.is_empty() {
        return Err(WireError::TrailingBytes(r.0.len()));
    }
    Ok(out)
}

fn decode_body(r: &mut Reader<'_>) -> Result<TrialOutput, WireError> {
    let (env_steps, estimator_updates, estimated_steps) = (r.u64()?, r.u64()?, r.u64()?);
    let out = TrialOutput {
        returns: r.f32s()?,
        steps: r.u32s()?,
        beliefs: r.f32s()?,
        accuracy: r.f32s()?,
        precision: r.f32s()?,
        recall: r.f32s()?,
        hamming: r.f32s()?,
        env_steps,
        estimator_updates,
        estimated_steps,
    };
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> TrialOutput {
        TrialOutput {
            returns: vec![-1.5, 40.0, f32::from_bits(0x7fc0_1234)],
            steps: vec![500, 17, 3],
            beliefs: vec![0.25, 0.75, 1.0, 0.0, 0.5, 0.5],
            accuracy: vec![0.5, 1.0],
            precision: vec![f32::NAN, 1.0],
            recall: vec![0.0, -0.0],
            hamming: vec![0.5, 0.0],
            env_steps: 520,
            estimator_updates: u64::MAX,
            estimated_steps: 3,
        }
    }

    fn bits(o: &TrialOutput) -> Vec<u32> {
        [
            &o.returns,
            &o.beliefs,
            &o.accuracy,
            &o.precision,
            &o.recall,
            &o.hamming,
        ]
        .iter()
        .flat_map(|a| a.iter().map(|v| v.to_bits()))
        .collect()
    }

    #[test]
    fn round_trip_is_bit_for_bit() {
        let o = sample();
        let d = decode(&encode(&o)).unwrap();
        assert_eq!(bits(&d), bits(&o));
        assert_eq!(
            (
                d.steps.clone(),
                d.env_steps,
                d.estimator_updates,
                d.estimated_steps
            ),
            (o.steps.clone(), 520, u64::MAX, 3)
        );
        let empty = TrialOutput::default();
        assert_eq!(decode(&encode(&empty)).unwrap(), empty);
    }

    #[test]
    fn results_with_encoded_series_round_trip() {
        let o = sample();
        let series = EncodedSeries {
            episodes: 3,
            returns: vec![vec![1, 2], vec![]],
            steps: vec![vec![3; 70]],
            beliefs: vec![vec![4, 5, 6]],
        };
        let b = encode_result(&o, Some(&series));
        let r = decode_result(&b).unwrap();
        assert_eq!(r.series.as_ref(), Some(&series));
        assert!(r.output.returns.is_empty() && r.output.beliefs.is_empty());
        assert_eq!(
            bits(&r.output)[..],
            bits(&o)[o.returns.len() + o.beliefs.len()..]
        );
        assert_eq!(r.output.env_steps, 520);
        assert!(decode_result(&b[..b.len() - 1]).is_err());
        let plain = decode_result(&encode_result(&o, None)).unwrap();
        assert_eq!((bits(&plain.output), plain.series), (bits(&o), None));
    }

    #[test]
    fn malformed_messages_are_errors() {
        let b = encode(&sample());
        // The last array (Hamming loss) now claims more values than follow.
        assert_eq!(
            decode(&b[..b.len() - 1]),
            Err(WireError::ArrayTooLong(sample().hamming.len()))
        );
        assert_eq!(decode(&b[..10]), Err(WireError::Truncated));
        let mut extra = b.clone();
        extra.push(0);
        assert_eq!(decode(&extra), Err(WireError::TrailingBytes(1)));
        assert_eq!(decode(b"XXXX"), Err(WireError::BadMagic));
        let mut huge = b[..28].to_vec();
        huge.extend_from_slice(&u32::MAX.to_le_bytes());
        assert_eq!(
            decode(&huge),
            Err(WireError::ArrayTooLong(u32::MAX as usize))
        );
    }
}
