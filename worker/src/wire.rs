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

use capfarm_method::TrialOutput;

const MAGIC: &[u8; 4] = b"CFT1";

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
    fn take<const N: usize>(&mut self) -> Result<[u8; N], String> {
        if self.0.len() < N {
            return Err("trial result: truncated message".into());
        }
        let mut a = [0u8; N];
        a.copy_from_slice(&self.0[..N]);
        self.0 = &self.0[N..];
        Ok(a)
    }
    fn u64(&mut self) -> Result<u64, String> {
        self.take().map(u64::from_le_bytes)
    }
    fn u32s(&mut self) -> Result<Vec<u32>, String> {
        let n = u32::from_le_bytes(self.take()?) as usize;
        if self.0.len() < n.saturating_mul(4) {
            return Err(format!(
                "trial result: array of {n} values does not fit the message"
            ));
        }
        (0..n)
            .map(|_| self.take().map(u32::from_le_bytes))
            .collect()
    }
    fn f32s(&mut self) -> Result<Vec<f32>, String> {
        Ok(self.u32s()?.into_iter().map(f32::from_bits).collect())
    }
}

/// Decodes what [`encode`] wrote; a malformed message is an error.
pub fn decode(bytes: &[u8]) -> Result<TrialOutput, String> {
    let mut r = Reader(bytes);
    if &r.take::<4>()? != MAGIC {
        return Err("trial result: not a capfarm trial result (bad magic)".into());
    }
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
    if !r.0.is_empty() {
        return Err(format!(
            "trial result: {} unexpected bytes at the end",
            r.0.len()
        ));
    }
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
    fn malformed_messages_are_errors() {
        let b = encode(&sample());
        assert!(decode(&b[..b.len() - 1]).is_err());
        let mut extra = b.clone();
        extra.push(0);
        assert!(decode(&extra).is_err());
        assert!(decode(b"XXXX").is_err());
        let mut huge = b[..28].to_vec();
        huge.extend_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode(&huge).is_err());
    }
}
