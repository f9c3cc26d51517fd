//! Stacked LSTM + linear head: batched forward, backward (BPTT) and MSE loss over
//! `matrixmultiply` GEMMs, generic over `f32` (training) and `f64` (gradient checks).
//!
//! # Layout
//! All parameters live in one flat vector ([`Shape::num_params`]). Layer `l` stores
//! `W_l`, a `(in_l + H) × 4H` row-major matrix (rows `0..in_l` multiply the layer input,
//! rows `in_l..` the previous hidden state; column `g·H + u` is gate g ∈ (i, f, g, o) of unit
//! u, PyTorch's order), then the combined bias `b_l` (`4H`). The head stores `W_o` (`H × O`)
//! and `b_o` (`O`).
//!
//! Sequences are time-major and batch-major inside a step: value `[t][b][j]`. The forward pass
//! runs layer by layer over the whole sequence: the input projection of every time step is one
//! GEMM (`[T·B × in] · [in × 4H]`), then each step adds `h_{t−1} · W_h` (`[B × H] · [H × 4H]`).
//! The backward pass mirrors it: per step one GEMM for the recurrent gradient, and the weight
//! gradients of all steps as two large GEMMs.
//!
//! # Masked samples
//! A sample whose input row starts with NaN (the trainer's mark for one the runtime answers
//! `INVALID_INPUT` to — a drive fault, a stale signal) is *held*: every layer's `h` and `c`
//! stay as they were, its output is NaN, and the gradient passes through it unchanged — the
//! runtime's "state untouched" exactly, so holding a sample equals leaving it out of the
//! sequence. A NaN target adds no error.

use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub};

/// The float types the network runs in.
pub trait Scalar:
    Copy
    + Send
    + Sync
    + Default
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + 'static
{
    /// 0.
    const ZERO: Self;
    /// 1.
    const ONE: Self;
    /// NaN.
    const NAN: Self;
    /// Conversion from f64 (rounding for f32).
    fn from_f64(x: f64) -> Self;
    /// Conversion to f64.
    fn to_f64(self) -> f64;
    /// Whether it is NaN.
    fn is_nan(self) -> bool;
    /// eˣ (f32: [`exp_f32`]).
    fn exp(self) -> Self;
    /// tanh x (f32: from [`exp_f32`]).
    fn tanh(self) -> Self;
    /// `C = α·A·B + β·C` with explicit row and column strides (see the module's `gemm`).
    ///
    /// # Safety
    /// Every strided index must lie inside the slices; the module's `gemm` checks that.
    #[allow(clippy::too_many_arguments)]
    unsafe fn gemm_raw(
        m: usize,
        k: usize,
        n: usize,
        a: *const Self,
        rsa: isize,
        csa: isize,
        b: *const Self,
        rsb: isize,
        csb: isize,
        beta: Self,
        c: *mut Self,
        rsc: isize,
        csc: isize,
    );
}

/// eˣ in f32 without a libm call, so that the gate loops vectorise: Cody–Waite range
/// reduction x = n·ln2 + r, |r| ≤ ln2/2, a degree-6 Taylor polynomial for eʳ (relative error
/// below 2·10⁻⁷ on the reduced range), and 2ⁿ built in the exponent bits. Inputs are clamped
/// to [−87, 88] (results stay normal and finite).
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    let x = x.clamp(-87.0, 88.0);
    // Round to nearest by the 1.5·2²³ trick (|x·log2 e| < 2²²), not `round` (a libm call).
    const SHIFTER: f32 = 12_582_912.0;
    let n = (x * LOG2E + SHIFTER) - SHIFTER;
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    p * f32::from_bits(((n as i32 + 127) as u32) << 23)
}

macro_rules! scalar {
    ($t:ty, $gemm:path, $exp:expr, $tanh:expr) => {
        impl Scalar for $t {
            const ZERO: Self = 0.0;
            const ONE: Self = 1.0;
            const NAN: Self = <$t>::NAN;
            fn is_nan(self) -> bool {
                <$t>::is_nan(self)
            }
            fn from_f64(x: f64) -> Self {
                x as $t
            }
            fn to_f64(self) -> f64 {
                self as f64
            }
            #[inline(always)]
            fn exp(self) -> Self {
                $exp(self)
            }
            #[inline(always)]
            fn tanh(self) -> Self {
                $tanh(self)
            }
            unsafe fn gemm_raw(
                m: usize,
                k: usize,
                n: usize,
                a: *const Self,
                rsa: isize,
                csa: isize,
                b: *const Self,
                rsb: isize,
                csb: isize,
                beta: Self,
                c: *mut Self,
                rsc: isize,
                csc: isize,
            ) {
                // SAFETY: the caller guarantees the strided extents (checked in `gemm`).
                unsafe { $gemm(m, k, n, 1.0, a, rsa, csa, b, rsb, csb, beta, c, rsc, csc) }
            }
        }
    };
}

// f32 (training): the vectorisable exp; tanh x = 2σ(2x) − 1 (absolute error ~1e-7).
scalar!(f32, matrixmultiply::sgemm, exp_f32, |x: f32| 2.0
    / (1.0 + exp_f32(-2.0 * x))
    - 1.0);
// f64 (gradient checks): libm.
scalar!(f64, matrixmultiply::dgemm, f64::exp, f64::tanh);

/// A strided matrix operand: slice, row stride, column stride.
#[derive(Clone, Copy)]
struct Mat<'a, T> {
    data: &'a [T],
    rs: usize,
    cs: usize,
}

fn extent(rows: usize, cols: usize, rs: usize, cs: usize) -> usize {
    if rows == 0 || cols == 0 {
        0
    } else {
        (rows - 1) * rs + (cols - 1) * cs + 1
    }
}

/// `C[m×n] = A[m×k] · B[k×n] + β·C`, bounds-checked.
#[allow(clippy::too_many_arguments)]
fn gemm<T: Scalar>(
    m: usize,
    k: usize,
    n: usize,
    a: Mat<'_, T>,
    b: Mat<'_, T>,
    beta: T,
    c: &mut [T],
    rsc: usize,
    csc: usize,
) {
    assert!(
        a.data.len() >= extent(m, k, a.rs, a.cs),
        "gemm: A too short"
    );
    assert!(
        b.data.len() >= extent(k, n, b.rs, b.cs),
        "gemm: B too short"
    );
    assert!(c.len() >= extent(m, n, rsc, csc), "gemm: C too short");
    if m == 0 || n == 0 {
        return;
    }
    // SAFETY: the extents were checked above; A and B are shared, C is exclusive.
    unsafe {
        T::gemm_raw(
            m,
            k,
            n,
            a.data.as_ptr(),
            a.rs as isize,
            a.cs as isize,
            b.data.as_ptr(),
            b.rs as isize,
            b.cs as isize,
            beta,
            c.as_mut_ptr(),
            rsc as isize,
            csc as isize,
        )
    }
}

/// Sizes of a network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Shape {
    /// Input signals.
    pub inputs: usize,
    /// Hidden units per layer.
    pub hidden: usize,
    /// Stacked LSTM layers (≥ 1).
    pub layers: usize,
    /// Outputs of the linear head.
    pub outputs: usize,
}

impl Shape {
    /// Inputs of layer `l`.
    pub fn layer_inputs(&self, l: usize) -> usize {
        if l == 0 { self.inputs } else { self.hidden }
    }

    /// Offset of `W_l` in the flat parameters (`b_l` follows it).
    pub fn layer_offset(&self, l: usize) -> usize {
        (0..l)
            .map(|j| (self.layer_inputs(j) + self.hidden + 1) * 4 * self.hidden)
            .sum()
    }

    /// Offset of `W_o` (`b_o` follows it).
    pub fn head_offset(&self) -> usize {
        self.layer_offset(self.layers)
    }

    /// Length of the flat parameter vector.
    pub fn num_params(&self) -> usize {
        self.head_offset() + (self.hidden + 1) * self.outputs
    }

    /// Multiply-accumulates per time step (gates and head, as the runtime counts them).
    pub fn macs_per_step(&self) -> usize {
        let h = self.hidden;
        (0..self.layers)
            .map(|l| 4 * h * (self.layer_inputs(l) + h))
            .sum::<usize>()
            + self.outputs * h
    }

    /// PyTorch's default initialisation: every weight and bias uniform in ±1/√H (the two
    /// PyTorch biases are summed, so the combined bias is the sum of two such draws).
    pub fn init<T: Scalar>(&self, seed: u64) -> Vec<T> {
        let mut rng = pushsense_shared::rng::SplitMix64::new(seed);
        let bound = 1.0 / (self.hidden as f64).sqrt();
        let mut p = vec![T::ZERO; self.num_params()];
        let h4 = 4 * self.hidden;
        for l in 0..self.layers {
            let off = self.layer_offset(l);
            let k = self.layer_inputs(l) + self.hidden;
            for v in &mut p[off..off + k * h4] {
                *v = T::from_f64(rng.uniform_f64(bound));
            }
            for v in &mut p[off + k * h4..off + (k + 1) * h4] {
                *v = T::from_f64(rng.uniform_f64(bound) + rng.uniform_f64(bound));
            }
        }
        for v in &mut p[self.head_offset()..] {
            *v = T::from_f64(rng.uniform_f64(bound));
        }
        p
    }
}

/// Where the head reads the top layer's hidden state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Readout {
    /// Every time step (sequence-to-sequence, streaming mode).
    AllSteps,
    /// Only the last step (window mode).
    LastStep,
}

/// The recurrent state of a batch: per layer `h` and `c`, `[B × H]` each.
#[derive(Debug, Clone, PartialEq)]
pub struct State<T> {
    /// Hidden state per layer.
    pub h: Vec<Vec<T>>,
    /// Cell state per layer.
    pub c: Vec<Vec<T>>,
}

impl<T: Scalar> State<T> {
    /// The zero state of `batch` sequences.
    pub fn zeros(shape: &Shape, batch: usize) -> Self {
        let z = vec![vec![T::ZERO; batch * shape.hidden]; shape.layers];
        State { h: z.clone(), c: z }
    }
}

/// Everything the forward pass keeps for the backward pass.
#[derive(Debug, Clone)]
pub struct Tape<T> {
    steps: usize,
    batch: usize,
    /// Per layer: activated gates `[T][B][4H]`.
    gates: Vec<Vec<T>>,
    /// Per layer: `h` at steps −1..T `[(T+1)][B][H]`.
    h: Vec<Vec<T>>,
    /// Per layer: `c` at steps −1..T.
    c: Vec<Vec<T>>,
    /// Per layer: `tanh(c)` at steps 0..T.
    tc: Vec<Vec<T>>,
    /// Head outputs: `[T][B][O]` or `[B][O]`.
    pub y: Vec<T>,
    readout: Readout,
    /// Held (masked) samples, `[T][B]`; empty when there are none.
    held: Vec<bool>,
    /// The input with held rows zeroed (for the weight gradient), when there are any.
    x_clean: Option<Vec<T>>,
}

impl<T: Scalar> Tape<T> {
    /// The state after the last step (to carry into the next chunk).
    pub fn final_state(&self, shape: &Shape) -> State<T> {
        let n = self.batch * shape.hidden;
        let last = |v: &Vec<T>| v[self.steps * n..(self.steps + 1) * n].to_vec();
        State {
            h: self.h.iter().map(last).collect(),
            c: self.c.iter().map(last).collect(),
        }
    }
}

fn sigmoid<T: Scalar>(x: T) -> T {
    T::ONE / (T::ONE + (-x).exp())
}

/// Runs the network over `x` (`[steps][batch][inputs]`) from `state`.
pub fn forward<T: Scalar>(
    shape: &Shape,
    params: &[T],
    x: &[T],
    steps: usize,
    batch: usize,
    state: &State<T>,
    readout: Readout,
) -> Tape<T> {
    let (hd, h4) = (shape.hidden, 4 * shape.hidden);
    assert_eq!(x.len(), steps * batch * shape.inputs, "forward: x shape");
    assert_eq!(params.len(), shape.num_params(), "forward: params length");
    let bh = batch * hd;
    let n0 = shape.inputs;
    let mut held: Vec<bool> = x.chunks_exact(n0).map(|r| r[0].is_nan()).collect();
    let x_clean = held.contains(&true).then(|| {
        let mut x = x.to_vec();
        for (r, &h) in x.chunks_exact_mut(n0).zip(&held) {
            if h {
                r.fill(T::ZERO);
            }
        }
        x
    });
    if x_clean.is_none() {
        held.clear();
    }
    let x = x_clean.as_deref().unwrap_or(x);
    let mut tape = Tape {
        steps,
        batch,
        gates: Vec::with_capacity(shape.layers),
        h: Vec::with_capacity(shape.layers),
        c: Vec::with_capacity(shape.layers),
        tc: Vec::with_capacity(shape.layers),
        y: Vec::new(),
        readout,
        held: Vec::new(),
        x_clean: None,
    };
    for l in 0..shape.layers {
        let n_in = shape.layer_inputs(l);
        let off = shape.layer_offset(l);
        let w = &params[off..off + (n_in + hd) * h4];
        let bias = &params[off + (n_in + hd) * h4..off + (n_in + hd + 1) * h4];
        let input: &[T] = if l == 0 { x } else { &tape.h[l - 1][bh..] };
        // Pre-activations of every step: bias + input projection.
        let mut pre = Vec::with_capacity(steps * batch * h4);
        for _ in 0..steps * batch {
            pre.extend_from_slice(bias);
        }
        let wx = Mat {
            data: &w[..n_in * h4],
            rs: h4,
            cs: 1,
        };
        let inp = Mat {
            data: input,
            rs: n_in,
            cs: 1,
        };
        gemm(steps * batch, n_in, h4, inp, wx, T::ONE, &mut pre, h4, 1);
        let wh = Mat {
            data: &w[n_in * h4..],
            rs: h4,
            cs: 1,
        };
        let mut h = vec![T::ZERO; (steps + 1) * bh];
        let mut c = vec![T::ZERO; (steps + 1) * bh];
        let mut tc = vec![T::ZERO; steps * bh];
        h[..bh].copy_from_slice(&state.h[l]);
        c[..bh].copy_from_slice(&state.c[l]);
        for t in 0..steps {
            let g = &mut pre[t * batch * h4..(t + 1) * batch * h4];
            let (h_prev, h_next) = h.split_at_mut((t + 1) * bh);
            let h_prev = &h_prev[t * bh..];
            gemm(
                batch,
                hd,
                h4,
                Mat {
                    data: h_prev,
                    rs: hd,
                    cs: 1,
                },
                wh,
                T::ONE,
                g,
                h4,
                1,
            );
            let (c_prev, c_next) = c.split_at_mut((t + 1) * bh);
            let c_prev = &c_prev[t * bh..];
            let tc_t = &mut tc[t * bh..(t + 1) * bh];
            for b in 0..batch {
                if held.get(t * batch + b) == Some(&true) {
                    let k = b * hd..(b + 1) * hd;
                    c_next[k.clone()].copy_from_slice(&c_prev[k.clone()]);
                    h_next[k.clone()].copy_from_slice(&h_prev[k.clone()]);
                    tc_t[k].fill(T::ZERO);
                    continue;
                }
                let gr = &mut g[b * h4..(b + 1) * h4];
                for u in 0..hd {
                    let i = sigmoid(gr[u]);
                    let f = sigmoid(gr[hd + u]);
                    let gg = gr[2 * hd + u].tanh();
                    let o = sigmoid(gr[3 * hd + u]);
                    gr[u] = i;
                    gr[hd + u] = f;
                    gr[2 * hd + u] = gg;
                    gr[3 * hd + u] = o;
                    let k = b * hd + u;
                    let cn = f * c_prev[k] + i * gg;
                    c_next[k] = cn;
                    let t_c = cn.tanh();
                    tc_t[k] = t_c;
                    h_next[k] = o * t_c;
                }
            }
        }
        tape.gates.push(pre);
        tape.h.push(h);
        tape.c.push(c);
        tape.tc.push(tc);
    }
    // Head.
    let top = &tape.h[shape.layers - 1];
    let (rows, hs): (usize, &[T]) = match readout {
        Readout::AllSteps => (steps * batch, &top[bh..]),
        Readout::LastStep => (batch, &top[steps * bh..]),
    };
    let ho = shape.head_offset();
    let (wo, bo) = params[ho..].split_at(hd * shape.outputs);
    let mut y = Vec::with_capacity(rows * shape.outputs);
    for _ in 0..rows {
        y.extend_from_slice(bo);
    }
    gemm(
        rows,
        hd,
        shape.outputs,
        Mat {
            data: hs,
            rs: hd,
            cs: 1,
        },
        Mat {
            data: wo,
            rs: shape.outputs,
            cs: 1,
        },
        T::ONE,
        &mut y,
        shape.outputs,
        1,
    );
    if readout == Readout::AllSteps {
        for (row, &h) in y.chunks_exact_mut(shape.outputs).zip(&held) {
            if h {
                row.fill(T::NAN);
            }
        }
    }
    tape.y = y;
    tape.held = held;
    tape.x_clean = x_clean;
    tape
}

/// Sum of squared errors of `y` against `target`, and `dL/dy` for the loss
/// `Σ (y − target)² / count` written into `dy`; a NaN target (a masked sample) adds nothing.
pub fn squared_error<T: Scalar>(y: &[T], target: &[T], count: usize, dy: &mut Vec<T>) -> f64 {
    assert_eq!(y.len(), target.len(), "squared_error: lengths");
    let scale = T::from_f64(2.0 / count as f64);
    dy.clear();
    let mut sum = 0.0;
    for (&a, &b) in y.iter().zip(target) {
        let d = if b.is_nan() { T::ZERO } else { a - b };
        sum += (d * d).to_f64();
        dy.push(scale * d);
    }
    sum
}

/// Targets that count in [`squared_error`] (not NaN).
pub fn counted<T: Scalar>(target: &[T]) -> usize {
    target.iter().filter(|v| !v.is_nan()).count()
}

/// Adds the gradient of the loss to `grad` (same layout as the parameters), given `dy`
/// (`dL/dy`, shaped like [`Tape::y`]). Gradients do not flow into the initial state
/// (truncated BPTT).
pub fn backward<T: Scalar>(
    shape: &Shape,
    params: &[T],
    x: &[T],
    tape: &Tape<T>,
    dy: &[T],
    grad: &mut [T],
) {
    let (hd, h4) = (shape.hidden, 4 * shape.hidden);
    let (steps, batch) = (tape.steps, tape.batch);
    let bh = batch * hd;
    let x = tape.x_clean.as_deref().unwrap_or(x);
    let held = |t: usize, b: usize| tape.held.get(t * batch + b) == Some(&true);
    assert_eq!(dy.len(), tape.y.len(), "backward: dy shape");
    assert_eq!(grad.len(), params.len(), "backward: grad length");
    let top = &tape.h[shape.layers - 1];
    let (rows, hs, first_row) = match tape.readout {
        Readout::AllSteps => (steps * batch, &top[bh..], 0),
        Readout::LastStep => (batch, &top[steps * bh..], (steps - 1) * batch),
    };
    let ho = shape.head_offset();
    let wo = &params[ho..ho + hd * shape.outputs];
    {
        let (gwo, gbo) = grad[ho..].split_at_mut(hd * shape.outputs);
        // dW_o += H^T · dY.
        gemm(
            hd,
            rows,
            shape.outputs,
            Mat {
                data: hs,
                rs: 1,
                cs: hd,
            },
            Mat {
                data: dy,
                rs: shape.outputs,
                cs: 1,
            },
            T::ONE,
            gwo,
            shape.outputs,
            1,
        );
        for r in dy.chunks_exact(shape.outputs) {
            for (g, &d) in gbo.iter_mut().zip(r) {
                *g += d;
            }
        }
    }
    // dL/dh of the top layer at every step.
    let mut dh_seq = vec![T::ZERO; steps * bh];
    gemm(
        rows,
        shape.outputs,
        hd,
        Mat {
            data: dy,
            rs: shape.outputs,
            cs: 1,
        },
        Mat {
            data: wo,
            rs: 1,
            cs: shape.outputs,
        },
        T::ZERO,
        &mut dh_seq[first_row * hd..],
        hd,
        1,
    );
    let mut da = vec![T::ZERO; steps * batch * h4];
    let mut dh_rec = vec![T::ZERO; bh];
    let mut dh_held = vec![T::ZERO; bh];
    let mut dc = vec![T::ZERO; bh];
    for l in (0..shape.layers).rev() {
        let n_in = shape.layer_inputs(l);
        let off = shape.layer_offset(l);
        let w = &params[off..off + (n_in + hd) * h4];
        let (gates, c, tc) = (&tape.gates[l], &tape.c[l], &tape.tc[l]);
        dh_rec.fill(T::ZERO);
        dc.fill(T::ZERO);
        let wh_t = Mat {
            data: &w[n_in * h4..],
            rs: 1,
            cs: h4,
        };
        for t in (0..steps).rev() {
            let g = &gates[t * batch * h4..(t + 1) * batch * h4];
            let da_t = &mut da[t * batch * h4..(t + 1) * batch * h4];
            let c_prev = &c[t * bh..(t + 1) * bh];
            let tc_t = &tc[t * bh..(t + 1) * bh];
            let dh_t = &dh_seq[t * bh..(t + 1) * bh];
            for b in 0..batch {
                let dr = &mut da_t[b * h4..(b + 1) * h4];
                if held(t, b) {
                    // h and c pass through unchanged: so do their gradients (dc as it is).
                    dr.fill(T::ZERO);
                    for k in b * hd..(b + 1) * hd {
                        dh_held[k] = dh_t[k] + dh_rec[k];
                    }
                    continue;
                }
                let gr = &g[b * h4..(b + 1) * h4];
                for u in 0..hd {
                    let k = b * hd + u;
                    let (i, f, gg, o) = (gr[u], gr[hd + u], gr[2 * hd + u], gr[3 * hd + u]);
                    let dh = dh_t[k] + dh_rec[k];
                    let t_c = tc_t[k];
                    let d_o = dh * t_c;
                    let dcell = dc[k] + dh * o * (T::ONE - t_c * t_c);
                    dr[u] = dcell * gg * i * (T::ONE - i);
                    dr[hd + u] = dcell * c_prev[k] * f * (T::ONE - f);
                    dr[2 * hd + u] = dcell * i * (T::ONE - gg * gg);
                    dr[3 * hd + u] = d_o * o * (T::ONE - o);
                    dc[k] = dcell * f;
                }
            }
            if t > 0 {
                // dh_{t−1} from the recurrence: dA_t · W_hᵀ.
                gemm(
                    batch,
                    h4,
                    hd,
                    Mat {
                        data: da_t,
                        rs: h4,
                        cs: 1,
                    },
                    wh_t,
                    T::ZERO,
                    &mut dh_rec,
                    hd,
                    1,
                );
                for b in (0..batch).filter(|&b| held(t, b)) {
                    let k = b * hd..(b + 1) * hd;
                    dh_rec[k.clone()].copy_from_slice(&dh_held[k]);
                }
            }
        }
        let input: &[T] = if l == 0 { x } else { &tape.h[l - 1][bh..] };
        let (gw, gb) = grad[off..off + (n_in + hd + 1) * h4].split_at_mut((n_in + hd) * h4);
        let (gwx, gwh) = gw.split_at_mut(n_in * h4);
        let dam = Mat {
            data: &da,
            rs: h4,
            cs: 1,
        };
        // dW_x += Xᵀ · dA, dW_h += H_prevᵀ · dA.
        gemm(
            n_in,
            steps * batch,
            h4,
            Mat {
                data: input,
                rs: 1,
                cs: n_in,
            },
            dam,
            T::ONE,
            gwx,
            h4,
            1,
        );
        gemm(
            hd,
            steps * batch,
            h4,
            Mat {
                data: &tape.h[l][..steps * bh],
                rs: 1,
                cs: hd,
            },
            dam,
            T::ONE,
            gwh,
            h4,
            1,
        );
        for r in da.chunks_exact(h4) {
            for (g, &d) in gb.iter_mut().zip(r) {
                *g += d;
            }
        }
        if l > 0 {
            // dL/dh of the layer below: dA · W_xᵀ.
            gemm(
                steps * batch,
                h4,
                n_in,
                dam,
                Mat {
                    data: &w[..n_in * h4],
                    rs: 1,
                    cs: h4,
                },
                T::ZERO,
                &mut dh_seq,
                hd,
                1,
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    /// Loss `Σ(y − target)²/count` of the whole forward pass.
    #[allow(clippy::too_many_arguments)]
    fn loss(
        shape: &Shape,
        p: &[f64],
        x: &[f64],
        target: &[f64],
        steps: usize,
        batch: usize,
        s0: &State<f64>,
        readout: Readout,
    ) -> f64 {
        let tape = forward(shape, p, x, steps, batch, s0, readout);
        let mut dy = Vec::new();
        squared_error(&tape.y, target, counted(target), &mut dy) / counted(target) as f64
    }

    /// Central differences against the analytic gradient, every parameter, both readouts,
    /// from a non-zero initial state (the gradient must not flow into it, but the forward
    /// pass must use it).
    #[test]
    fn gradient_matches_finite_differences() {
        for (layers, readout, held) in [
            (1, Readout::LastStep, false),
            (2, Readout::AllSteps, false),
            (3, Readout::LastStep, false),
            (2, Readout::AllSteps, true),
            (2, Readout::LastStep, true),
        ] {
            let shape = Shape {
                inputs: 3,
                hidden: 4,
                layers,
                outputs: 2,
            };
            let (steps, batch) = (5, 3);
            let mut seed = 7 + layers as u64;
            let p: Vec<f64> = shape.init(11);
            let mut x: Vec<f64> = (0..steps * batch * 3).map(|_| lcg(&mut seed)).collect();
            let rows = if readout == Readout::AllSteps {
                steps * batch
            } else {
                batch
            };
            let mut target: Vec<f64> = (0..rows * 2).map(|_| lcg(&mut seed)).collect();
            if held {
                // Masked samples: (t 1, b 0), (t 2, b 0), (t 3, b 2), the last step of b 1.
                for (t, b) in [(1, 0), (2, 0), (3, 2), (4, 1)] {
                    x[(t * batch + b) * 3..][..3].fill(f64::NAN);
                    if readout == Readout::AllSteps {
                        target[(t * batch + b) * 2..][..2].fill(f64::NAN);
                    }
                }
            }
            let mut s0 = State::zeros(&shape, batch);
            for v in s0.h.iter_mut().chain(s0.c.iter_mut()).flatten() {
                *v = 0.5 * lcg(&mut seed);
            }
            let tape = forward(&shape, &p, &x, steps, batch, &s0, readout);
            let mut dy = Vec::new();
            squared_error(&tape.y, &target, counted(&target), &mut dy);
            let mut grad = vec![0.0; p.len()];
            backward(&shape, &p, &x, &tape, &dy, &mut grad);
            let eps = 1e-6;
            let mut worst: f64 = 0.0;
            for j in 0..p.len() {
                let mut q = p.clone();
                q[j] += eps;
                let up = loss(&shape, &q, &x, &target, steps, batch, &s0, readout);
                q[j] -= 2.0 * eps;
                let down = loss(&shape, &q, &x, &target, steps, batch, &s0, readout);
                let fd = (up - down) / (2.0 * eps);
                // Relative error, floored so that O(1e-11) central-difference noise on
                // near-zero gradients does not dominate.
                let err = (fd - grad[j]).abs() / (fd.abs() + grad[j].abs()).max(1e-4);
                worst = worst.max(err);
            }
            eprintln!("layers {layers} {readout:?} held {held}: worst relative error {worst:.2e}");
            assert!(
                worst < 1e-5,
                "layers {layers} {readout:?} held {held}: worst relative error {worst}"
            );
        }
    }

    #[test]
    fn fast_exp_and_tanh_are_accurate() {
        let mut worst_exp: f64 = 0.0;
        let mut worst_tanh: f64 = 0.0;
        for k in -20_000..=20_000 {
            let x = k as f32 * 0.004; // [-80, 80]
            let e = exp_f32(x) as f64;
            worst_exp = worst_exp.max((e - (x as f64).exp()).abs() / (x as f64).exp());
            let t = Scalar::tanh(x) as f64;
            worst_tanh = worst_tanh.max((t - (x as f64).tanh()).abs());
        }
        assert!(worst_exp < 5e-7, "exp relative error {worst_exp}");
        assert!(worst_tanh < 5e-7, "tanh absolute error {worst_tanh}");
        assert_eq!(Scalar::tanh(100.0f32), 1.0);
        assert_eq!(Scalar::tanh(-100.0f32), -1.0);
        assert!(exp_f32(-1000.0) > 0.0 && exp_f32(1000.0).is_finite());
    }

    #[test]
    fn state_carries_between_chunks() {
        // Two chunks with carried state equal one pass over the whole sequence.
        let shape = Shape {
            inputs: 2,
            hidden: 5,
            layers: 2,
            outputs: 1,
        };
        let (steps, batch) = (8, 2);
        let mut seed = 3;
        let p: Vec<f64> = shape.init(5);
        let x: Vec<f64> = (0..steps * batch * 2).map(|_| lcg(&mut seed)).collect();
        let s0 = State::zeros(&shape, batch);
        let whole = forward(&shape, &p, &x, steps, batch, &s0, Readout::AllSteps);
        let half = steps / 2 * batch * 2;
        let a = forward(
            &shape,
            &p,
            &x[..half],
            steps / 2,
            batch,
            &s0,
            Readout::AllSteps,
        );
        let b = forward(
            &shape,
            &p,
            &x[half..],
            steps / 2,
            batch,
            &a.final_state(&shape),
            Readout::AllSteps,
        );
        let joined: Vec<f64> = a.y.iter().chain(&b.y).copied().collect();
        for (u, v) in whole.y.iter().zip(&joined) {
            assert!((u - v).abs() < 1e-12);
        }
        assert_eq!(whole.final_state(&shape), b.final_state(&shape));
    }

    #[test]
    fn a_masked_sample_holds_the_state_as_if_it_were_not_there() {
        let shape = Shape {
            inputs: 2,
            hidden: 5,
            layers: 2,
            outputs: 1,
        };
        let steps = 9;
        let mut seed = 5;
        let p: Vec<f64> = shape.init(2);
        let x: Vec<f64> = (0..steps * 2).map(|_| lcg(&mut seed)).collect();
        let masked = [3, 4, 7];
        let mut with_nan = x.clone();
        for &t in &masked {
            with_nan[t * 2..][..2].fill(f64::NAN);
        }
        let kept: Vec<f64> = (0..steps)
            .filter(|t| !masked.contains(t))
            .flat_map(|t| x[t * 2..][..2].to_vec())
            .collect();
        let s0 = State::zeros(&shape, 1);
        let held = forward(&shape, &p, &with_nan, steps, 1, &s0, Readout::AllSteps);
        let short = forward(&shape, &p, &kept, steps - 3, 1, &s0, Readout::AllSteps);
        let answered: Vec<f64> = held.y.iter().copied().filter(|y| !y.is_nan()).collect();
        assert_eq!(answered, short.y);
        assert!(masked.iter().all(|&t| held.y[t].is_nan()));
        assert_eq!(held.final_state(&shape), short.final_state(&shape));
    }
}
