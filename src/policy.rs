//! The autoregressive policy (paper eq. 1): one call of `policy.onnx` per action head,
//! feeding back the one-hot of every action sampled so far.

use tract_onnx::prelude::TractError;

use crate::bundle::HeadSpec;
use crate::graph::Graph;

pub use crate::bundle::{MAX_CLASSES, MAX_HEADS};
pub use crate::config::Draw;

/// How an action is drawn from a head's distribution.
#[derive(Debug, Clone)]
pub enum Sampling {
    /// The most probable class (the default: deterministic; the paper does not say which it
    /// evaluated, and eq. 1 is a distribution: see [`Draw`]).
    Greedy,
    /// A draw from `softmax(logits / temperature)` with a seeded generator.
    Temperature {
        /// Temperature (> 0).
        temperature: f32,
        /// The generator; the same seed gives the same actions.
        rng: fastrand::Rng,
    },
}

impl Sampling {
    /// Temperature sampling seeded with `seed`.
    pub fn temperature(temperature: f32, seed: u64) -> Sampling {
        Sampling::Temperature { temperature, rng: fastrand::Rng::with_seed(seed) }
    }
}

/// One head's outcome.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadOutcome {
    /// Class index sampled.
    pub index: usize,
    /// The value it stands for (e.g. -1, 0, +1).
    pub value: i32,
    /// Probabilities of the classes (`classes` of them valid).
    pub probs: [f32; MAX_CLASSES],
    /// Number of classes of this head.
    pub classes: usize,
}

/// The four actions of one step.
pub type Actions = heapless::Vec<HeadOutcome, MAX_HEADS>;

/// Errors of a policy step.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PolicyError {
    /// tract failed while running `policy.onnx`.
    #[error("policy.onnx failed: {0:#}")]
    Tract(#[from] TractError),
    /// The state vector does not have the manifest's layout.
    #[error("state has {got} values, the bundle's layout has {expected}")]
    StateSize {
        /// Entries in the manifest's state layout.
        expected: usize,
        /// Entries given.
        got: usize,
    },
    /// The graph produced a non-finite logit: no action is sampled from it.
    #[error("policy.onnx produced a non-finite logit for head {head}")]
    NonFinite {
        /// Head index.
        head: usize,
    },
}

/// The policy stage.
#[derive(Debug)]
pub struct Policy {
    graph: Graph,
    heads: heapless::Vec<(usize, usize, [i32; MAX_CLASSES]), MAX_HEADS>,
    state_len: usize,
    sampling: Sampling,
}

/// Raw logits of the heads of the last step (for parity checks), flat.
pub type Logits = heapless::Vec<f32, { MAX_HEADS * MAX_CLASSES }>;

impl Policy {
    /// Wraps `policy.onnx` with the manifest's heads. Panics if a head exceeds the fixed
    /// capacities; `Manifest::parse` refuses such manifests first.
    pub fn new(graph: Graph, heads: &[HeadSpec], state_len: usize, sampling: Sampling) -> Policy {
        let mut table = heapless::Vec::new();
        let mut offset = 0;
        for h in heads {
            let mut values = [0; MAX_CLASSES];
            values[..h.values.len()].copy_from_slice(&h.values);
            table.push((offset, h.values.len(), values)).expect("at most MAX_HEADS heads");
            offset += h.values.len();
        }
        Policy { graph, heads: table, state_len, sampling }
    }

    /// Replaces the sampling rule.
    pub fn set_sampling(&mut self, sampling: Sampling) {
        self.sampling = sampling;
    }

    /// Samples every head in order for localization `f` and robot state `c`. `logits`
    /// receives each head's raw logits.
    pub fn act(&mut self, f: [f32; 2], c: &[f32], logits: &mut Logits) -> Result<Actions, PolicyError> {
        if c.len() != self.state_len {
            return Err(PolicyError::StateSize { expected: self.state_len, got: c.len() });
        }
        self.graph.input_mut(0).copy_from_slice(&f);
        self.graph.input_mut(1).copy_from_slice(c);
        self.graph.input_mut(2).fill(0.0);
        logits.clear();
        let mut actions = Actions::new();
        for head in 0..self.heads.len() {
            let (offset, classes, values) = self.heads[head];
            let out = self.graph.run()?;
            let all = crate::graph::f32_values(&out[0])?;
            let z = &all[offset..offset + classes];
            if z.iter().any(|v| !v.is_finite()) {
                return Err(PolicyError::NonFinite { head });
            }
            // Manifest::parse bounds the heads by MAX_HEADS × MAX_CLASSES: the buffer's size.
            logits.extend_from_slice(z).expect("heads fit Logits by Manifest::parse");
            let probs = softmax(z);
            let index = match &mut self.sampling {
                Sampling::Greedy => argmax(z),
                Sampling::Temperature { temperature, rng } => draw(&tempered(z, *temperature)[..classes], rng.f32()),
            };
            self.graph.input_mut(2)[offset + index] = 1.0;
            actions
                .push(HeadOutcome { index, value: values[index], probs, classes })
                .expect("at most MAX_HEADS heads by Manifest::parse");
        }
        Ok(actions)
    }
}

fn softmax(z: &[f32]) -> [f32; MAX_CLASSES] {
    let m = z.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut p = [0.0; MAX_CLASSES];
    let mut total = 0.0;
    for (pi, zi) in p.iter_mut().zip(z) {
        *pi = (zi - m).exp();
        total += *pi;
    }
    p.iter_mut().for_each(|v| *v /= total);
    p
}

/// `softmax(z / t)`, stable for every positive `t`: the largest logit is subtracted before
/// dividing, so each exponent is ≤ 0 and a tiny `t` sends the others to exactly 0 (greedy
/// in the limit) instead of overflowing to ∞/∞ = NaN, which made the draw fall through to
/// the last, least likely class.
fn tempered(z: &[f32], t: f32) -> [f32; MAX_CLASSES] {
    let m = z.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut p = [0.0; MAX_CLASSES];
    let mut total = 0.0;
    for (pi, zi) in p.iter_mut().zip(z) {
        let e = (zi - m) / t;
        *pi = if e.is_nan() { 0.0 } else { e.exp() };
        total += *pi;
    }
    p.iter_mut().for_each(|v| *v /= total);
    p
}

/// First index of the largest value (ties go to the lower index, as `torch.argmax`).
fn argmax(z: &[f32]) -> usize {
    let mut best = 0;
    for (i, v) in z.iter().enumerate() {
        if *v > z[best] {
            best = i;
        }
    }
    best
}

/// Inverse-CDF draw for a uniform `u` in [0, 1).
fn draw(p: &[f32], u: f32) -> usize {
    let mut acc = 0.0;
    for (i, pi) in p.iter().enumerate() {
        acc += pi;
        if u < acc {
            return i;
        }
    }
    p.len() - 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draw_follows_the_cumulative_distribution() {
        let p = [0.2, 0.5, 0.3];
        assert_eq!(draw(&p, 0.0), 0);
        assert_eq!(draw(&p, 0.19), 0);
        assert_eq!(draw(&p, 0.21), 1);
        assert_eq!(draw(&p, 0.69), 1);
        assert_eq!(draw(&p, 0.71), 2);
        assert_eq!(draw(&p, 0.999_999), 2);
    }

    #[test]
    fn tempered_sampling_is_stable_at_every_positive_temperature() {
        let z = [2.0, 5.0, -1.0];
        for t in [1e-40, 1e-30, 1e-6, 0.01, 1.0, 100.0, 1e30, f32::MAX] {
            let p = tempered(&z, t);
            assert!(p[..3].iter().all(|v| v.is_finite() && *v >= 0.0), "t = {t}: {p:?}");
            assert!((p[..3].iter().sum::<f32>() - 1.0).abs() < 1e-5, "t = {t}: {p:?}");
            assert!(p[1] >= p[0] && p[0] >= p[2], "t = {t}: the order of the logits is kept: {p:?}");
        }
        // A vanishing temperature is greedy: every draw picks the largest logit.
        let p = tempered(&z, 1e-40);
        for u in [0.0, 0.3, 0.999_999] {
            assert_eq!(draw(&p[..3], u), argmax(&z));
        }
    }

    #[test]
    fn argmax_breaks_ties_low_like_torch() {
        assert_eq!(argmax(&[1.0, 3.0, 3.0]), 1);
        assert_eq!(argmax(&[-1.0, -2.0]), 0);
    }
}
