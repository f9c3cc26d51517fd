//! The data-parallel training step, Adam, and batched prediction.
//!
//! A batch is split into one shard per worker thread; each shard runs forward and backward on
//! its sequences with its own gradient buffer (`std::thread::scope`), and the gradients are
//! summed. The loss is normalised by the whole batch's element count, so the sum of the shard
//! gradients is the gradient of the batch loss.

use serde::{Deserialize, Serialize};

use crate::lstm::{Readout, Shape, State, backward, counted, forward, squared_error};

/// One worker's part of a batch.
#[derive(Debug, Clone)]
pub struct Shard {
    /// Inputs `[steps][batch][inputs]`.
    pub x: Vec<f32>,
    /// Targets `[steps][batch][outputs]` (all steps) or `[batch][outputs]` (last step).
    pub target: Vec<f32>,
    /// Sequences in this shard.
    pub batch: usize,
    /// The state the shard starts from; replaced by its final state.
    pub state: State<f32>,
}

/// Loss and gradient of a batch: returns the sum of squared errors and `count`, the targets
/// that count (not NaN, i.e. not masked), and writes `d(Σ(y − target)² / count)/dθ` into
/// `grad`; each shard's state moves on to its final state.
pub fn loss_and_gradient(
    shape: &Shape,
    params: &[f32],
    shards: &mut [Shard],
    steps: usize,
    readout: Readout,
    grad: &mut [f32],
) -> (f64, usize) {
    let count: usize = shards.iter().map(|s| counted(&s.target)).sum();
    let results: Vec<(f64, Vec<f32>)> = std::thread::scope(|scope| {
        let handles: Vec<_> = shards
            .iter_mut()
            .map(|shard| {
                scope.spawn(move || {
                    let tape = forward(
                        shape,
                        params,
                        &shard.x,
                        steps,
                        shard.batch,
                        &shard.state,
                        readout,
                    );
                    let mut dy = Vec::new();
                    let sse = squared_error(&tape.y, &shard.target, count.max(1), &mut dy);
                    let mut g = vec![0.0; params.len()];
                    backward(shape, params, &shard.x, &tape, &dy, &mut g);
                    shard.state = tape.final_state(shape);
                    (sse, g)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("a training worker panicked"))
            .collect()
    });
    grad.fill(0.0);
    let mut sse = 0.0;
    for (s, g) in results {
        sse += s;
        for (a, b) in grad.iter_mut().zip(&g) {
            *a += b;
        }
    }
    (sse, count)
}

/// Scales `grad` so that its L2 norm is at most `max_norm` (no-op for 0); returns the norm
/// before clipping.
pub fn clip_gradient(grad: &mut [f32], max_norm: f64) -> f64 {
    let norm = grad
        .iter()
        .map(|&g| g as f64 * g as f64)
        .sum::<f64>()
        .sqrt();
    if max_norm > 0.0 && norm > max_norm {
        let s = (max_norm / norm) as f32;
        grad.iter_mut().for_each(|g| *g *= s);
    }
    norm
}

/// Adam (Kingma & Ba 2015) with bias correction, β₁ = 0.9, β₂ = 0.999, ε = 1e-8.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Adam {
    /// Learning rate.
    pub lr: f64,
    /// Steps taken.
    pub t: u64,
    m: Vec<f32>,
    v: Vec<f32>,
}

impl Adam {
    /// Fresh moments for `n` parameters.
    pub fn new(n: usize, lr: f64) -> Self {
        Adam {
            lr,
            t: 0,
            m: vec![0.0; n],
            v: vec![0.0; n],
        }
    }

    /// One update of `params` along `grad`.
    pub fn step(&mut self, params: &mut [f32], grad: &[f32]) {
        const B1: f64 = 0.9;
        const B2: f64 = 0.999;
        const EPS: f32 = 1e-8;
        self.t += 1;
        let c1 = 1.0 - B1.powi(self.t as i32);
        let c2 = 1.0 - B2.powi(self.t as i32);
        let step = (self.lr / c1) as f32;
        let c2_sqrt = c2.sqrt() as f32;
        for (((p, &g), m), v) in params
            .iter_mut()
            .zip(grad)
            .zip(&mut self.m)
            .zip(&mut self.v)
        {
            *m = B1 as f32 * *m + (1.0 - B1 as f32) * g;
            *v = B2 as f32 * *v + (1.0 - B2 as f32) * g * g;
            *p -= step * *m / (v.sqrt() / c2_sqrt + EPS);
        }
    }
}

/// Splits `items` into at most `threads` contiguous, nearly equal, non-empty parts.
pub fn partition<T>(items: &[T], threads: usize) -> Vec<&[T]> {
    let parts = threads.clamp(1, items.len().max(1));
    let base = items.len() / parts;
    let extra = items.len() % parts;
    let mut out = Vec::with_capacity(parts);
    let mut start = 0;
    for p in 0..parts {
        let len = base + usize::from(p < extra);
        if len > 0 {
            out.push(&items[start..start + len]);
        }
        start += len;
    }
    out
}

/// Splits `items` into at most `threads` contiguous parts ([`partition`]), runs `work` on
/// each part in its own scoped thread, and returns the results in part order.
pub fn map_parts<T: Sync, R: Send>(
    items: &[T],
    threads: usize,
    work: impl Fn(&[T]) -> R + Sync,
) -> Vec<R> {
    let work = &work;
    std::thread::scope(|scope| {
        let handles: Vec<_> = partition(items, threads)
            .into_iter()
            .map(|part| scope.spawn(move || work(part)))
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("a worker thread panicked"))
            .collect()
    })
}

/// Packs sequences into a time-major `[steps][batch][n]` array: `seq(b)` gives sequence `b`'s
/// `[steps][n]` values.
pub fn time_major<'a>(
    batch: usize,
    steps: usize,
    n: usize,
    seq: impl Fn(usize) -> &'a [f32],
) -> Vec<f32> {
    let mut x = vec![0.0; steps * batch * n];
    for b in 0..batch {
        let s = seq(b);
        for t in 0..steps {
            x[(t * batch + b) * n..(t * batch + b + 1) * n].copy_from_slice(&s[t * n..(t + 1) * n]);
        }
    }
    x
}

/// Per-sample predictions (every output, `[samples][outputs]` per sequence) over whole
/// sequences of `[samples][inputs]` values, all of the same length, from the zero state, in
/// chunks of `chunk` steps; `threads` workers.
pub fn predict_streaming(
    shape: &Shape,
    params: &[f32],
    sequences: &[&[f32]],
    samples: usize,
    threads: usize,
) -> Vec<Vec<f32>> {
    const BATCH: usize = 32;
    const CHUNK: usize = 250;
    map_parts(sequences, threads, |part| {
        let mut out = Vec::with_capacity(part.len());
        for group in part.chunks(BATCH) {
            let b = group.len();
            let mut state = State::zeros(shape, b);
            let mut y = vec![Vec::with_capacity(samples * shape.outputs); b];
            let mut start = 0;
            while start < samples {
                let steps = CHUNK.min(samples - start);
                let n = shape.inputs;
                let x = time_major(b, steps, n, |k| &group[k][start * n..]);
                let tape = forward(shape, params, &x, steps, b, &state, Readout::AllSteps);
                let o = shape.outputs;
                for t in 0..steps {
                    for (k, yk) in y.iter_mut().enumerate() {
                        yk.extend_from_slice(&tape.y[(t * b + k) * o..][..o]);
                    }
                }
                state = tape.final_state(shape);
                start += steps;
            }
            out.extend(y);
        }
        out
    })
    .into_iter()
    .flatten()
    .collect()
}

/// One prediction (every output) per window of `len` samples from a zero state, flat
/// `[window][outputs]`; `windows` are `[len][inputs]` slices.
pub fn predict_windows(
    shape: &Shape,
    params: &[f32],
    windows: &[&[f32]],
    len: usize,
    threads: usize,
) -> Vec<f32> {
    const BATCH: usize = 256;
    map_parts(windows, threads, |part| {
        let mut out = Vec::with_capacity(part.len());
        for group in part.chunks(BATCH) {
            let b = group.len();
            let x = time_major(b, len, shape.inputs, |k| group[k]);
            let tape = forward(
                shape,
                params,
                &x,
                len,
                b,
                &State::zeros(shape, b),
                Readout::LastStep,
            );
            out.extend_from_slice(&tape.y);
        }
        out
    })
    .into_iter()
    .flatten()
    .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_sum_to_the_whole_batch_gradient() {
        let shape = Shape {
            inputs: 2,
            hidden: 6,
            layers: 2,
            outputs: 1,
        };
        let params: Vec<f32> = shape.init(3);
        let (steps, batch) = (7, 5);
        let seqs: Vec<Vec<f32>> = (0..batch)
            .map(|b| {
                (0..steps * 2)
                    .map(|k| ((k * 7 + b * 3) as f32 * 0.37).sin())
                    .collect()
            })
            .collect();
        let targets: Vec<f32> = (0..batch).map(|b| b as f32 * 0.2 - 0.4).collect();
        let shard = |range: std::ops::Range<usize>| Shard {
            x: time_major(range.len(), steps, 2, |k| &seqs[range.start + k]),
            target: targets[range.clone()].to_vec(),
            batch: range.len(),
            state: State::zeros(&shape, range.len()),
        };
        let mut whole = [shard(0..batch)];
        let mut g1 = vec![0.0; params.len()];
        let (l1, n1) = loss_and_gradient(
            &shape,
            &params,
            &mut whole,
            steps,
            Readout::LastStep,
            &mut g1,
        );
        let mut split = [shard(0..2), shard(2..batch)];
        let mut g2 = vec![0.0; params.len()];
        let (l2, n2) = loss_and_gradient(
            &shape,
            &params,
            &mut split,
            steps,
            Readout::LastStep,
            &mut g2,
        );
        assert!((l1 - l2).abs() < 1e-5 * l1);
        assert_eq!((n1, n2), (batch, batch));
        for (a, b) in g1.iter().zip(&g2) {
            assert!((a - b).abs() <= 1e-5 * a.abs().max(1e-3), "{a} vs {b}");
        }
        // Window prediction agrees with the training forward pass.
        let refs: Vec<&[f32]> = seqs.iter().map(|s| s.as_slice()).collect();
        let p = predict_windows(&shape, &params, &refs, steps, 2);
        let tape = forward(
            &shape,
            &params,
            &whole[0].x,
            steps,
            batch,
            &State::zeros(&shape, batch),
            Readout::LastStep,
        );
        for (a, b) in p.iter().zip(&tape.y) {
            assert!((a - b).abs() < 1e-6);
        }
    }

    #[test]
    fn adam_minimises_a_quadratic() {
        let mut p = vec![3.0f32, -2.0];
        let mut adam = Adam::new(2, 0.1);
        for _ in 0..500 {
            let g: Vec<f32> = p.iter().map(|&x| 2.0 * x).collect();
            adam.step(&mut p, &g);
        }
        assert!(p.iter().all(|x| x.abs() < 1e-2), "{p:?}");
    }

    #[test]
    fn clipping_bounds_the_norm() {
        let mut g = vec![3.0f32, 4.0];
        assert_eq!(clip_gradient(&mut g, 1.0), 5.0);
        assert!((g[0] - 0.6).abs() < 1e-6 && (g[1] - 0.8).abs() < 1e-6);
    }

    #[test]
    fn partition_covers_everything() {
        let v: Vec<usize> = (0..7).collect();
        let p = partition(&v, 3);
        assert_eq!(p.iter().map(|s| s.len()).collect::<Vec<_>>(), [3, 2, 2]);
        assert_eq!(partition(&v[..1], 4).len(), 1);
    }
}
