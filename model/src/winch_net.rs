//! The winch transformer with hand-written forward and backward passes on flat `f32` buffers.
//!
//! Same network, parameter names and shapes as [`crate::WinchTransformer`] (the candle
//! version, kept as the autograd reference the gradients here are tested against), but one
//! training step allocates nothing: every activation lives in a reused [`Workspace`], the
//! linear layers, matrix products and softmax are [`crate::linalg`]'s (`gemm` with strides
//! instead of transposed copies; the fused SAC update uses the same ones), layer norm and the
//! masks are single fused loops, and the attention only visits the
//! causal half of each score matrix. A decision ([`WinchNet::predict_last`]) computes keys and
//! values for the whole context but everything else for the last position only.

use rand_core::SeedableRng;

use crate::ModelError;
use crate::linalg::{self, matmul as mm};
use crate::winch::{WinchConfig, sinusoid_table};

/// Offsets of a linear layer's weight `[out, in]` and bias `[out]` in the parameter vector.
#[derive(Clone, Copy, Debug)]
struct Lin {
    w: usize,
    b: usize,
    i: usize,
    o: usize,
}

/// Offsets of a layer norm's gain and bias.
#[derive(Clone, Copy, Debug)]
struct Ln {
    g: usize,
    b: usize,
    n: usize,
}

#[derive(Clone, Debug)]
struct Layout {
    embed: Lin,
    q: Lin,
    k: Lin,
    v: Lin,
    out: Lin,
    norm1: Ln,
    norm2: Ln,
    ffn1: Lin,
    ffn2: Lin,
    norm_out: Ln,
    head: Lin,
    /// (name, shape, offset), sorted by name.
    names: Vec<(String, Vec<usize>, usize)>,
    len: usize,
}

impl Layout {
    fn new(cfg: &WinchConfig) -> Self {
        let mut names = Vec::new();
        let mut len = 0usize;
        let mut take = |name: &str, shape: Vec<usize>| {
            let at = len;
            len += shape.iter().product::<usize>();
            names.push((name.to_string(), shape, at));
            at
        };
        let mut lin = |name: &str, i: usize, o: usize| Lin {
            w: take(&format!("{name}.weight"), vec![o, i]),
            b: take(&format!("{name}.bias"), vec![o]),
            i,
            o,
        };
        let w = cfg.width;
        let embed = lin("embed", cfg.input, w);
        let q = lin("attn.q", w, w);
        let k = lin("attn.k", w, w);
        let v = lin("attn.v", w, w);
        let out = lin("attn.out", w, w);
        let ffn1 = lin("ffn.0", w, cfg.ffn);
        let ffn2 = lin("ffn.1", cfg.ffn, w);
        let head = lin("head", w, cfg.output);
        let mut ln = |name: &str| Ln {
            g: take(&format!("{name}.weight"), vec![w]),
            b: take(&format!("{name}.bias"), vec![w]),
            n: w,
        };
        let (norm1, norm2, norm_out) = (ln("norm1"), ln("norm2"), ln("norm_out"));
        names.sort_by(|a, b| a.0.cmp(&b.0));
        Self {
            embed,
            q,
            k,
            v,
            out,
            norm1,
            norm2,
            ffn1,
            ffn2,
            norm_out,
            head,
            names,
            len,
        }
    }

    fn linears(&self) -> [Lin; 8] {
        [
            self.embed, self.q, self.k, self.v, self.out, self.ffn1, self.ffn2, self.head,
        ]
    }
}

/// Activations of one forward pass, kept for the backward pass, and the backward scratch.
/// Buffers grow to the largest batch seen and are reused.
#[derive(Clone, Debug, Default)]
pub struct Workspace {
    b: usize,
    t: usize,
    x: Vec<f32>,
    keep: Vec<f32>,
    h0: Vec<f32>,
    xhat1: Vec<f32>,
    rstd1: Vec<f32>,
    n1: Vec<f32>,
    q: Vec<f32>,
    k: Vec<f32>,
    v: Vec<f32>,
    p: Vec<f32>,
    ctx: Vec<f32>,
    h1: Vec<f32>,
    xhat2: Vec<f32>,
    rstd2: Vec<f32>,
    n2: Vec<f32>,
    a1: Vec<f32>,
    h2: Vec<f32>,
    xhat3: Vec<f32>,
    rstd3: Vec<f32>,
    n3: Vec<f32>,
    out: Vec<f32>,
    // Backward scratch.
    d1: Vec<f32>,
    d2: Vec<f32>,
    dh: Vec<f32>,
    dq: Vec<f32>,
    dk: Vec<f32>,
    dv: Vec<f32>,
    da1: Vec<f32>,
    dp: Vec<f32>,
}

impl Workspace {
    /// The predictions `[batch, len, output]` of the last forward pass.
    pub fn output(&self) -> &[f32] {
        &self.out
    }
}

/// Σ f(i) over `0..n` with eight independent partial sums, so the loop vectorises (a single
/// running f32 sum cannot be reordered by the compiler).
#[inline(always)]
fn sum8(n: usize, f: impl Fn(usize) -> f32) -> f32 {
    let mut acc = [0.0f32; 8];
    let full = n / 8 * 8;
    for c in (0..full).step_by(8) {
        for (l, a) in acc.iter_mut().enumerate() {
            *a += f(c + l);
        }
    }
    let mut total = acc.iter().sum::<f32>();
    for i in full..n {
        total += f(i);
    }
    total
}

/// The shape of a multi-head attention pass: `b` sequences of `t` positions, `heads` heads
/// of `hd` values each in rows of width `w` (= heads · hd).
#[derive(Clone, Copy, Debug)]
struct Heads {
    b: usize,
    t: usize,
    heads: usize,
    hd: usize,
    w: usize,
}

/// Causal, key-masked scaled dot-product attention: for every sequence and head, the
/// probabilities `probs` (`[b, heads, t, t]`, the causal half filled, padding never attended)
/// and the context `ctx` (`[b, t, w]`) from `q, k, v` (`[b, t, w]`).
fn causal_attention(
    shape: Heads,
    (q, k, v): (&[f32], &[f32], &[f32]),
    keep: &[f32],
    probs_all: &mut [f32],
    ctx: &mut [f32],
) {
    let Heads { b, t, heads, hd, w } = shape;
    let scale = 1.0 / (hd as f32).sqrt();
    for bi in 0..b {
        let keep = &keep[bi * t..(bi + 1) * t];
        for h in 0..heads {
            let base = bi * t * w + h * hd;
            let probs = &mut probs_all[(bi * heads + h) * t * t..(bi * heads + h + 1) * t * t];
            // Scores Q·Kᵀ (the full square; the causal half is used).
            mm(
                (t, t, hd),
                probs,
                t,
                false,
                &q[base..],
                (w, 1),
                &k[base..],
                (1, w),
            );
            for i in 0..t {
                let row = &mut probs[i * t..(i + 1) * t];
                for j in 0..=i {
                    row[j] = if keep[j] != 0.0 {
                        row[j] * scale
                    } else {
                        f32::NEG_INFINITY
                    };
                }
                // Nothing to attend to (a padding position) is no context: a row of zeros.
                linalg::softmax_in_place(&mut row[..=i]);
                row[i + 1..].fill(0.0);
            }
            mm(
                (t, hd, t),
                &mut ctx[base..],
                w,
                false,
                probs,
                (t, 1),
                &v[base..],
                (w, 1),
            );
        }
    }
}

/// The gradients of [`causal_attention`]: from the context's gradient `dctx`, those of
/// `q, k, v`, through the softmax (`dp` is scratch of `[t, t]`).
fn causal_attention_backward(
    shape: Heads,
    (q, k, v): (&[f32], &[f32], &[f32]),
    probs_all: &[f32],
    dctx: &[f32],
    dp: &mut [f32],
    (dq, dk, dv): (&mut [f32], &mut [f32], &mut [f32]),
) {
    let Heads { b, t, heads, hd, w } = shape;
    let scale = 1.0 / (hd as f32).sqrt();
    for bi in 0..b {
        for h in 0..heads {
            let base = bi * t * w + h * hd;
            let probs = &probs_all[(bi * heads + h) * t * t..(bi * heads + h + 1) * t * t];
            // dP = dC·Vᵀ, dV = Pᵀ·dC.
            mm(
                (t, t, hd),
                dp,
                t,
                false,
                &dctx[base..],
                (w, 1),
                &v[base..],
                (1, w),
            );
            mm(
                (t, hd, t),
                &mut dv[base..],
                w,
                false,
                probs,
                (1, t),
                &dctx[base..],
                (w, 1),
            );
            // dS = P ⊙ (dP − Σⱼ P·dP), times the score scale.
            for i in 0..t {
                let (pr, dr) = (&probs[i * t..(i + 1) * t], &mut dp[i * t..(i + 1) * t]);
                let dot = sum8(i + 1, |j| pr[j] * dr[j]);
                for j in 0..=i {
                    dr[j] = pr[j] * (dr[j] - dot) * scale;
                }
                dr[i + 1..].fill(0.0);
            }
            // dQ = dS·K, dK = dSᵀ·Q.
            mm(
                (t, hd, t),
                &mut dq[base..],
                w,
                false,
                dp,
                (t, 1),
                &k[base..],
                (w, 1),
            );
            mm(
                (t, hd, t),
                &mut dk[base..],
                w,
                false,
                dp,
                (1, t),
                &q[base..],
                (w, 1),
            );
        }
    }
}

fn resize(v: &mut Vec<f32>, n: usize) {
    v.resize(n, 0.0);
}

/// Layer norm of each row of `x` into `y`, keeping x̂ and 1/σ for the backward pass.
fn layer_norm(
    x: &[f32],
    rows: usize,
    ln: Ln,
    p: &[f32],
    xhat: &mut [f32],
    rstd: &mut [f32],
    y: &mut [f32],
) {
    let n = ln.n;
    let (g, b) = (&p[ln.g..ln.g + n], &p[ln.b..ln.b + n]);
    for r in 0..rows {
        let row = &x[r * n..(r + 1) * n];
        let mean = sum8(n, |j| row[j]) / n as f32;
        let var = sum8(n, |j| (row[j] - mean) * (row[j] - mean)) / n as f32;
        let s = 1.0 / (var + 1e-5).sqrt();
        rstd[r] = s;
        let (xh, yr) = (&mut xhat[r * n..(r + 1) * n], &mut y[r * n..(r + 1) * n]);
        for j in 0..n {
            let h = (row[j] - mean) * s;
            xh[j] = h;
            yr[j] = h * g[j] + b[j];
        }
    }
}

/// Backward of [`layer_norm`]: adds dL/dx to `dx`, and the gain and bias gradients to `grad`.
#[allow(clippy::too_many_arguments)]
fn layer_norm_backward(
    dy: &[f32],
    xhat: &[f32],
    rstd: &[f32],
    rows: usize,
    ln: Ln,
    p: &[f32],
    grad: &mut [f32],
    dx: &mut [f32],
) {
    let n = ln.n;
    let g = &p[ln.g..ln.g + n];
    for r in 0..rows {
        let (dyr, xh) = (&dy[r * n..(r + 1) * n], &xhat[r * n..(r + 1) * n]);
        let m1 = sum8(n, |j| dyr[j] * g[j]) / n as f32;
        let m2 = sum8(n, |j| dyr[j] * g[j] * xh[j]) / n as f32;
        let s = rstd[r];
        let dxr = &mut dx[r * n..(r + 1) * n];
        for j in 0..n {
            dxr[j] += s * (dyr[j] * g[j] - m1 - xh[j] * m2);
        }
        let (gg, gb) = grad[ln.g..].split_at_mut(ln.b - ln.g);
        for j in 0..n {
            gg[j] += dyr[j] * xh[j];
            gb[j] += dyr[j];
        }
    }
}

/// `y[rows, o] = x[rows, i] · Wᵀ + b` for layer `l` of the parameters `p`.
fn linear(x: &[f32], rows: usize, l: Lin, p: &[f32], y: &mut [f32]) {
    let w = &p[l.w..l.w + l.o * l.i];
    linalg::linear(x, rows, (l.i, l.o), w, &p[l.b..l.b + l.o], y);
}

/// Backward of [`linear`]: adds dW = dyᵀ·x and db = Σ dy to `grad`; writes (or adds) dx = dy·W.
#[allow(clippy::too_many_arguments)]
fn linear_backward(
    dy: &[f32],
    x: &[f32],
    rows: usize,
    l: Lin,
    p: &[f32],
    grad: &mut [f32],
    dx: Option<(&mut [f32], bool)>,
) {
    let (gw, gb) = grad[l.w..].split_at_mut(l.b - l.w);
    linalg::linear_backward(dy, x, rows, (l.i, l.o), gw, gb, true);
    if let Some((dx, accumulate)) = dx {
        let w = &p[l.w..l.w + l.o * l.i];
        linalg::linear_input_gradient(dy, rows, (l.i, l.o), w, dx, accumulate);
    }
}

/// The winch transformer's parameters and its forward and backward passes.
#[derive(Clone, Debug)]
pub struct WinchNet {
    cfg: WinchConfig,
    layout: Layout,
    params: Vec<f32>,
    positions: Vec<f32>,
}

impl WinchNet {
    /// A freshly initialised network (candle-nn's linear initialisation: Kaiming-normal
    /// weights, uniform ±1/√fan_in biases; layer norms at gain 1, bias 0), seeded.
    pub fn new(cfg: &WinchConfig, seed: u64) -> Result<Self, ModelError> {
        cfg.validate()?;
        let layout = Layout::new(cfg);
        let mut params = vec![0.0f32; layout.len];
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        for l in layout.linears() {
            let std = (2.0 / l.i as f64).sqrt();
            for w in &mut params[l.w..l.w + l.o * l.i] {
                *w = (std * buoy_base::draw::normal(&mut rng)) as f32;
            }
            let bound = 1.0 / (l.i as f64).sqrt();
            for b in &mut params[l.b..l.b + l.o] {
                *b = ((buoy_base::draw::uniform(&mut rng) * 2.0 - 1.0) * bound) as f32;
            }
        }
        for ln in [layout.norm1, layout.norm2, layout.norm_out] {
            params[ln.g..ln.g + ln.n].fill(1.0);
        }
        Ok(Self {
            positions: sinusoid_table(cfg.max_len, cfg.width),
            cfg: cfg.clone(),
            layout,
            params,
        })
    }

    /// The sizes.
    pub fn config(&self) -> &WinchConfig {
        &self.cfg
    }

    /// All parameters, one flat vector (see [`WinchNet::named`] for the layout).
    pub fn params(&self) -> &[f32] {
        &self.params
    }

    /// All parameters, mutable (for the optimiser).
    pub fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }

    /// (name, shape, values) of every parameter, sorted by name; the names and shapes of
    /// [`crate::WinchTransformer`].
    pub fn named(&self) -> Vec<(&str, &[usize], &[f32])> {
        self.split(&self.params)
    }

    /// `flat` (one value per parameter, e.g. a gradient) cut into the named parameters, sorted
    /// by name.
    pub fn split<'a>(&'a self, flat: &'a [f32]) -> Vec<(&'a str, &'a [usize], &'a [f32])> {
        assert_eq!(flat.len(), self.layout.len, "one value per parameter");
        self.layout
            .names
            .iter()
            .map(|(n, s, at)| {
                let len = s.iter().product::<usize>();
                (n.as_str(), s.as_slice(), &flat[*at..at + len])
            })
            .collect()
    }

    /// Sets the parameter `name` (its shape must match).
    pub fn set(&mut self, name: &str, shape: &[usize], values: &[f32]) -> Result<(), ModelError> {
        let (_, s, at) = self
            .layout
            .names
            .iter()
            .find(|(n, _, _)| n == name)
            .ok_or_else(|| ModelError::Shape(format!("no parameter named {name}")))?;
        let len = s.iter().product::<usize>();
        if s.as_slice() != shape || values.len() != len {
            return Err(ModelError::Shape(format!(
                "{name}: shape {shape:?}, expected {s:?}"
            )));
        }
        self.params[*at..at + len].copy_from_slice(values);
        Ok(())
    }

    /// Which parameters weight decay applies to (the linear weights, not biases or norms),
    /// as a mask over [`WinchNet::params`].
    pub fn decay_mask(&self) -> Vec<bool> {
        let mut m = vec![false; self.layout.len];
        for l in self.layout.linears() {
            m[l.w..l.w + l.o * l.i].fill(true);
        }
        m
    }

    fn check(&self, x: &[f32], keep: &[f32], b: usize, t: usize) -> Result<(), ModelError> {
        if t == 0 || t > self.cfg.max_len || b == 0 {
            return Err(ModelError::Shape(format!(
                "input [{b}, {t}] does not fit [batch >= 1, 1..={}]",
                self.cfg.max_len
            )));
        }
        if x.len() != b * t * self.cfg.input || keep.len() != b * t {
            return Err(ModelError::Shape(format!(
                "input of {} values and mask of {} for [{b}, {t}, {}]",
                x.len(),
                keep.len(),
                self.cfg.input
            )));
        }
        Ok(())
    }

    /// Predictions `[b, t, output]` (in `ws.output()`) for tokens `x: [b, t, input]` whose
    /// positions with `keep` = 0 are padding (never attended to). Keeps the activations in
    /// `ws` for [`WinchNet::backward`].
    pub fn forward(
        &self,
        x: &[f32],
        keep: &[f32],
        b: usize,
        t: usize,
        ws: &mut Workspace,
    ) -> Result<(), ModelError> {
        self.check(x, keep, b, t)?;
        let (w, f, o, n) = (self.cfg.width, self.cfg.ffn, self.cfg.output, b * t);
        let (heads, lay, p) = (self.cfg.heads, &self.layout, &self.params);
        let hd = w / heads;
        ws.b = b;
        ws.t = t;
        ws.x.clear();
        ws.x.extend_from_slice(x);
        ws.keep.clear();
        ws.keep.extend_from_slice(keep);
        for buf in [
            &mut ws.h0,
            &mut ws.xhat1,
            &mut ws.n1,
            &mut ws.q,
            &mut ws.k,
            &mut ws.v,
            &mut ws.ctx,
            &mut ws.h1,
            &mut ws.xhat2,
            &mut ws.n2,
            &mut ws.h2,
            &mut ws.xhat3,
            &mut ws.n3,
        ] {
            resize(buf, n * w);
        }
        for buf in [&mut ws.rstd1, &mut ws.rstd2, &mut ws.rstd3] {
            resize(buf, n);
        }
        resize(&mut ws.a1, n * f);
        resize(&mut ws.out, n * o);
        resize(&mut ws.p, b * heads * t * t);
        // Embedding plus position.
        linear(x, n, lay.embed, p, &mut ws.h0);
        for r in 0..n {
            let pos = &self.positions[(r % t) * w..(r % t + 1) * w];
            for (h, e) in ws.h0[r * w..(r + 1) * w].iter_mut().zip(pos) {
                *h += e;
            }
        }
        // Attention, pre-norm.
        layer_norm(
            &ws.h0,
            n,
            lay.norm1,
            p,
            &mut ws.xhat1,
            &mut ws.rstd1,
            &mut ws.n1,
        );
        linear(&ws.n1, n, lay.q, p, &mut ws.q);
        linear(&ws.n1, n, lay.k, p, &mut ws.k);
        linear(&ws.n1, n, lay.v, p, &mut ws.v);
        causal_attention(
            Heads { b, t, heads, hd, w },
            (&ws.q, &ws.k, &ws.v),
            keep,
            &mut ws.p,
            &mut ws.ctx,
        );
        linear(&ws.ctx, n, lay.out, p, &mut ws.h1);
        for (a, h) in ws.h1.iter_mut().zip(&ws.h0) {
            *a += h;
        }
        // Feed-forward, pre-norm.
        layer_norm(
            &ws.h1,
            n,
            lay.norm2,
            p,
            &mut ws.xhat2,
            &mut ws.rstd2,
            &mut ws.n2,
        );
        linear(&ws.n2, n, lay.ffn1, p, &mut ws.a1);
        for a in &mut ws.a1 {
            *a = a.max(0.0);
        }
        linear(&ws.a1, n, lay.ffn2, p, &mut ws.h2);
        for (a, h) in ws.h2.iter_mut().zip(&ws.h1) {
            *a += h;
        }
        layer_norm(
            &ws.h2,
            n,
            lay.norm_out,
            p,
            &mut ws.xhat3,
            &mut ws.rstd3,
            &mut ws.n3,
        );
        linear(&ws.n3, n, lay.head, p, &mut ws.out);
        Ok(())
    }

    /// Adds the gradient of a loss with dL/d(output) = `dout` (`[b, t, output]`, for the last
    /// [`WinchNet::forward`] on `ws`) to `grad` (one value per parameter).
    pub fn backward(
        &self,
        ws: &mut Workspace,
        dout: &[f32],
        grad: &mut [f32],
    ) -> Result<(), ModelError> {
        let (b, t) = (ws.b, ws.t);
        let (w, f, o, n) = (self.cfg.width, self.cfg.ffn, self.cfg.output, b * t);
        let (heads, lay, p) = (self.cfg.heads, &self.layout, &self.params);
        let hd = w / heads;
        if dout.len() != n * o || grad.len() != p.len() || ws.out.len() != n * o {
            return Err(ModelError::Shape(format!(
                "backward: {} output gradients and {} parameter gradients for [{b}, {t}]",
                dout.len(),
                grad.len()
            )));
        }
        for buf in [
            &mut ws.d1, &mut ws.d2, &mut ws.dh, &mut ws.dq, &mut ws.dk, &mut ws.dv,
        ] {
            resize(buf, n * w);
        }
        resize(&mut ws.da1, n * f);
        resize(&mut ws.dp, t * t);
        // Head and final norm: dh = d(h2).
        linear_backward(
            dout,
            &ws.n3,
            n,
            lay.head,
            p,
            grad,
            Some((&mut ws.d1, false)),
        );
        ws.dh.fill(0.0);
        layer_norm_backward(
            &ws.d1,
            &ws.xhat3,
            &ws.rstd3,
            n,
            lay.norm_out,
            p,
            grad,
            &mut ws.dh,
        );
        // Feed-forward: h2 = h1 + ffn2(relu(ffn1(norm2(h1)))).
        linear_backward(
            &ws.dh,
            &ws.a1,
            n,
            lay.ffn2,
            p,
            grad,
            Some((&mut ws.da1, false)),
        );
        linalg::relu_backward_in_place(&mut ws.da1, &ws.a1);
        linear_backward(
            &ws.da1,
            &ws.n2,
            n,
            lay.ffn1,
            p,
            grad,
            Some((&mut ws.d1, false)),
        );
        layer_norm_backward(
            &ws.d1, &ws.xhat2, &ws.rstd2, n, lay.norm2, p, grad, &mut ws.dh,
        );
        // Attention: h1 = h0 + out(ctx).
        linear_backward(
            &ws.dh,
            &ws.ctx,
            n,
            lay.out,
            p,
            grad,
            Some((&mut ws.d1, false)),
        );
        causal_attention_backward(
            Heads { b, t, heads, hd, w },
            (&ws.q, &ws.k, &ws.v),
            &ws.p,
            &ws.d1,
            &mut ws.dp,
            (&mut ws.dq, &mut ws.dk, &mut ws.dv),
        );
        linear_backward(&ws.dq, &ws.n1, n, lay.q, p, grad, Some((&mut ws.d2, false)));
        linear_backward(&ws.dk, &ws.n1, n, lay.k, p, grad, Some((&mut ws.d2, true)));
        linear_backward(&ws.dv, &ws.n1, n, lay.v, p, grad, Some((&mut ws.d2, true)));
        layer_norm_backward(
            &ws.d2, &ws.xhat1, &ws.rstd1, n, lay.norm1, p, grad, &mut ws.dh,
        );
        // Embedding (the positions are fixed).
        linear_backward(&ws.dh, &ws.x, n, lay.embed, p, grad, None);
        Ok(())
    }

    /// The prediction after the last of `t` tokens (`x: [t, input]`, no padding): keys and
    /// values for every position, the rest for the last one only.
    pub fn predict_last(
        &self,
        x: &[f32],
        t: usize,
        ws: &mut Workspace,
    ) -> Result<Vec<f32>, ModelError> {
        let ones = vec![1.0f32; t];
        self.check(x, &ones, 1, t)?;
        let (w, f, o) = (self.cfg.width, self.cfg.ffn, self.cfg.output);
        let (heads, lay, p) = (self.cfg.heads, &self.layout, &self.params);
        let hd = w / heads;
        for buf in [&mut ws.h0, &mut ws.xhat1, &mut ws.n1, &mut ws.k, &mut ws.v] {
            resize(buf, t * w);
        }
        for buf in [
            &mut ws.q,
            &mut ws.ctx,
            &mut ws.h1,
            &mut ws.xhat2,
            &mut ws.n2,
            &mut ws.h2,
            &mut ws.xhat3,
            &mut ws.n3,
        ] {
            resize(buf, w);
        }
        resize(&mut ws.rstd1, t);
        for buf in [&mut ws.rstd2, &mut ws.rstd3] {
            resize(buf, 1);
        }
        resize(&mut ws.a1, f);
        resize(&mut ws.out, o);
        resize(&mut ws.dp, t);
        linear(x, t, lay.embed, p, &mut ws.h0);
        for r in 0..t {
            for (h, e) in ws.h0[r * w..(r + 1) * w]
                .iter_mut()
                .zip(&self.positions[r * w..(r + 1) * w])
            {
                *h += e;
            }
        }
        layer_norm(
            &ws.h0,
            t,
            lay.norm1,
            p,
            &mut ws.xhat1,
            &mut ws.rstd1,
            &mut ws.n1,
        );
        linear(&ws.n1, t, lay.k, p, &mut ws.k);
        linear(&ws.n1, t, lay.v, p, &mut ws.v);
        let last = (t - 1) * w;
        linear(&ws.n1[last..], 1, lay.q, p, &mut ws.q);
        let scale = 1.0 / (hd as f32).sqrt();
        for h in 0..heads {
            let q = &ws.q[h * hd..(h + 1) * hd];
            for j in 0..t {
                let kj = &ws.k[j * w + h * hd..j * w + (h + 1) * hd];
                ws.dp[j] = q.iter().zip(kj).map(|(a, b)| a * b).sum::<f32>() * scale;
            }
            linalg::softmax_in_place(&mut ws.dp[..t]);
            let c = &mut ws.ctx[h * hd..(h + 1) * hd];
            c.fill(0.0);
            for j in 0..t {
                let a = ws.dp[j];
                for (c, v) in c
                    .iter_mut()
                    .zip(&ws.v[j * w + h * hd..j * w + (h + 1) * hd])
                {
                    *c += a * v;
                }
            }
        }
        linear(&ws.ctx, 1, lay.out, p, &mut ws.h1);
        for (a, h) in ws.h1.iter_mut().zip(&ws.h0[last..]) {
            *a += h;
        }
        layer_norm(
            &ws.h1,
            1,
            lay.norm2,
            p,
            &mut ws.xhat2,
            &mut ws.rstd2,
            &mut ws.n2,
        );
        linear(&ws.n2, 1, lay.ffn1, p, &mut ws.a1);
        for a in &mut ws.a1 {
            *a = a.max(0.0);
        }
        linear(&ws.a1, 1, lay.ffn2, p, &mut ws.h2);
        for (a, h) in ws.h2.iter_mut().zip(&ws.h1) {
            *a += h;
        }
        layer_norm(
            &ws.h2,
            1,
            lay.norm_out,
            p,
            &mut ws.xhat3,
            &mut ws.rstd3,
            &mut ws.n3,
        );
        linear(&ws.n3, 1, lay.head, p, &mut ws.out);
        Ok(ws.out.clone())
    }
}
