//! The fused SAC update on the CPU: the same update as the candle-autograd one in
//! [`crate::sac`] (same losses, same order, same optimiser), with the networks' forward and
//! backward passes written out over the parameters where candle stores them.
//!
//! Every activation, gradient and target lives in buffers reused from update to update; the
//! linear layers and the log-softmax are `buoy_model::linalg`'s, which the winch network shares
//! (matrix products to `gemm` with strides, no transposed copies); entropy, the soft value, the critic target and every loss gradient are one pass per row;
//! the backward pass computes only the weight gradients it needs (none for the input); Adam and
//! the Polyak average rewrite each parameter in place ([`crate::kernels`]). What remains is
//! matrix products. Parameters stay candle `Var`s in their `VarMap`s, so publication,
//! checkpoints and evaluation see them as before.

pub mod continuous;

use buoy_model::linalg::{
    linear, linear_backward, linear_input_gradient, log_softmax, relu_backward_in_place,
};
use candle_core::{Result, Var};
use candle_nn::VarMap;

use crate::adam::{Adam, VarStep};
use crate::kernels::with_values;
use crate::sac::threads::UpdateThreads;

fn missing(name: &str) -> candle_core::Error {
    candle_core::Error::Msg(format!("fused update: no variable {name}"))
}

/// One linear layer's parameters: weight `[outputs, inputs]`, bias `[outputs]`.
struct Layer {
    w: Var,
    b: Var,
    inputs: usize,
    outputs: usize,
}

/// An MLP (`buoy_model::Mlp`: input scale, linear layers, ReLU between them) read from a
/// `VarMap` under `prefix`.
pub(crate) struct Net {
    prefix: String,
    scale: Var,
    layers: Vec<Layer>,
}

/// A network's activations for one batch: the scaled input and each layer's output (after the
/// ReLU for hidden layers; the last is the network's output).
#[derive(Default)]
pub(crate) struct Acts {
    rows: usize,
    input: Vec<f32>,
    outs: Vec<Vec<f32>>,
}

impl Acts {
    /// The network's output, `[rows, outputs]`.
    pub(crate) fn output(&self) -> &[f32] {
        self.outs.last().map_or(&[], Vec::as_slice)
    }
}

/// A network's weight and bias gradients, layer by layer, and the backward pass's scratch.
#[derive(Default)]
pub(crate) struct Grads {
    w: Vec<Vec<f32>>,
    b: Vec<Vec<f32>>,
    delta: Vec<f32>,
    back: Vec<f32>,
}

impl Net {
    /// The network under `prefix` (`policy`, `q1`, …) in `vars`.
    pub(crate) fn from_vars(vars: &VarMap, prefix: &str) -> Result<Self> {
        let data = vars
            .data()
            .lock()
            .map_err(|_| candle_core::Error::Msg("variable map lock poisoned".into()))?;
        let get = |name: String| data.get(&name).cloned().ok_or_else(|| missing(&name));
        let scale = get(format!("{prefix}.{}", buoy_model::INPUT_SCALE))?;
        let mut layers = Vec::new();
        while let Some(w) = data.get(&format!("{prefix}.layers.{}.weight", layers.len())) {
            let b = get(format!("{prefix}.layers.{}.bias", layers.len()))?;
            let (outputs, inputs) = w.dims2()?;
            layers.push(Layer {
                w: w.clone(),
                b,
                inputs,
                outputs,
            });
        }
        if layers.is_empty() {
            return Err(missing(&format!("{prefix}.layers.0.weight")));
        }
        Ok(Self {
            prefix: prefix.to_string(),
            scale,
            layers,
        })
    }

    /// Output width.
    pub(crate) fn outputs(&self) -> usize {
        self.layers.last().map_or(0, |l| l.outputs)
    }

    /// Forward pass of `rows` inputs `x` (`[rows, inputs]`) into `acts`. O(rows · weights).
    pub(crate) fn forward(&self, x: &[f32], rows: usize, acts: &mut Acts) -> Result<()> {
        let d = self.layers[0].inputs;
        acts.rows = rows;
        acts.input.clear();
        with_values(self.scale.as_tensor(), |scale| {
            for row in x.chunks_exact(d).take(rows) {
                acts.input.extend(row.iter().zip(scale).map(|(v, s)| v * s));
            }
        })?;
        acts.outs.resize_with(self.layers.len(), Vec::new);
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            let (done, rest) = acts.outs.split_at_mut(i);
            let input = if i == 0 { &acts.input } else { &done[i - 1] };
            let out = &mut rest[0];
            out.clear();
            out.resize(rows * layer.outputs, 0.0);
            let dims = (layer.inputs, layer.outputs);
            with_values(layer.b.as_tensor(), |b| {
                with_values(layer.w.as_tensor(), |w| {
                    linear(input, rows, dims, w, b, out)
                })
            })??;
            if i < last {
                out.iter_mut().for_each(|v| *v = v.max(0.0));
            }
        }
        Ok(())
    }

    /// Backward pass through the rows `range` of the last [`Net::forward`]'s activations from
    /// `d_out` (those rows' ∂loss/∂output, `[range, outputs]`): every layer's weight and bias
    /// gradient, summed over those rows, into `grads`. Two halves' gradients added are the
    /// whole batch's. O(range · weights).
    pub(crate) fn backward_rows(
        &self,
        acts: &Acts,
        range: std::ops::Range<usize>,
        d_out: &[f32],
        grads: &mut Grads,
    ) -> Result<()> {
        let rows = range.len();
        let layers = self.layers.len();
        grads.w.resize_with(layers, Vec::new);
        grads.b.resize_with(layers, Vec::new);
        grads.delta.clear();
        grads.delta.extend_from_slice(d_out);
        for (i, layer) in self.layers.iter().enumerate().rev() {
            let (k, n) = (layer.inputs, layer.outputs);
            let input = if i == 0 {
                &acts.input
            } else {
                &acts.outs[i - 1]
            };
            let input = &input[range.start * k..range.end * k];
            let (dw, db) = (&mut grads.w[i], &mut grads.b[i]);
            dw.resize(n * k, 0.0);
            db.resize(n, 0.0);
            linear_backward(&grads.delta, input, rows, (k, n), dw, db, false);
            if i == 0 {
                break;
            }
            // ∂/∂input = delta · W, through the ReLU that made `input`.
            grads.back.resize(rows * k, 0.0);
            with_values(layer.w.as_tensor(), |w| {
                linear_input_gradient(&grads.delta, rows, (k, n), w, &mut grads.back, false);
            })?;
            relu_backward_in_place(&mut grads.back, input);
            std::mem::swap(&mut grads.delta, &mut grads.back);
        }
        Ok(())
    }
}

/// One network's backward pass over a batch: its activations, its output gradient, and where
/// the gradients of the batch's two halves go ([`backward_in_halves`]).
pub(crate) struct Backward<'a> {
    pub(crate) net: &'a Net,
    pub(crate) acts: &'a Acts,
    pub(crate) d_out: &'a [f32],
    pub(crate) grads: &'a mut Grads,
    pub(crate) half: &'a mut Grads,
}

/// One half's share of a [`Backward`]: the network, its activations, the rows, their output
/// gradient, and where their gradients go.
type HalfPass<'a> = (
    &'a Net,
    &'a Acts,
    std::ops::Range<usize>,
    &'a [f32],
    &'a mut Grads,
);

/// Every network's [`Net::backward_rows`] of `jobs`, the batch's rows in two halves, the first
/// half's gradients into `grads` on one of `pool`'s threads and the second's into `half` on the
/// other (one after the other without a pool). Add `half` into `grads` ([`Grads::add`]) for
/// the whole batch's: the same sums with or without a pool, so a run is reproducible on one
/// thread or two. O(rows · weights).
pub(crate) fn backward_in_halves(
    pool: Option<&UpdateThreads>,
    jobs: Vec<Backward<'_>>,
) -> Result<()> {
    let mut firsts = Vec::with_capacity(jobs.len());
    let mut seconds = Vec::with_capacity(jobs.len());
    for j in jobs {
        let (rows, n) = (j.acts.rows, j.net.outputs());
        let h = rows / 2;
        let (d1, d2) = j.d_out[..rows * n].split_at(h * n);
        firsts.push((j.net, j.acts, 0..h, d1, j.grads));
        seconds.push((j.net, j.acts, h..rows, d2, j.half));
    }
    let run = |part: Vec<HalfPass<'_>>| {
        part.into_iter()
            .try_for_each(|(net, acts, range, d, g)| net.backward_rows(acts, range, d, g))
    };
    let (a, b) = join(pool, || run(firsts), || run(seconds));
    a.and(b)
}

/// A network's gradients from a backward pass in halves: the first half's, then the whole
/// batch's once the second half's (`half`) is added ([`HalfGrads::pieces`]).
#[derive(Default)]
pub(crate) struct HalfGrads {
    pub(crate) grads: Grads,
    pub(crate) half: Grads,
}

impl HalfGrads {
    fn job<'a>(&'a mut self, net: &'a Net, acts: &'a Acts, d_out: &'a [f32]) -> Backward<'a> {
        Backward {
            net,
            acts,
            d_out,
            grads: &mut self.grads,
            half: &mut self.half,
        }
    }

    /// The addition of the second half's gradients into the first's, as (first, second)
    /// pieces of at most [`ADD_PIECE`] values, pushed onto `out`. O(layers + weights / piece).
    fn pieces<'a>(&'a mut self, out: &mut Vec<(&'a mut [f32], &'a [f32])>) {
        let Self { grads, half } = self;
        let mine = grads.w.iter_mut().chain(grads.b.iter_mut());
        let theirs = half.w.iter().chain(half.b.iter());
        for (m, t) in mine.zip(theirs) {
            out.extend(m.chunks_mut(ADD_PIECE).zip(t.chunks(ADD_PIECE)));
        }
    }
}

/// The critics' output gradients and the policy's, as the losses left them, and where their
/// weight gradients go.
pub(crate) struct Backwards<'a> {
    pub(crate) critic_acts: &'a [Acts; 2],
    pub(crate) critic_d_out: &'a [Vec<f32>; 2],
    pub(crate) critic_grads: &'a mut [HalfGrads; 2],
    pub(crate) policy_acts: &'a Acts,
    pub(crate) policy_d_out: &'a [f32],
    pub(crate) policy_grads: &'a mut HalfGrads,
}

/// The last phases of every fused update: every backward pass (both critics', the policy's),
/// the batch's rows in two halves side by side; the halves' gradients added, in pieces shared
/// between the two threads; then every variable's Adam step (a critic's followed by its
/// target's Polyak step) and the temperature's (its loss `alpha_loss` is its own gradient in
/// log α), shared between the threads by size ([`halves`]). O(rows · weights).
pub(crate) fn backward_and_step(
    s: &mut Step<'_>,
    nets: &Nets,
    b: Backwards<'_>,
    alpha_loss: f32,
) -> Result<()> {
    let [g1, g2] = b.critic_grads;
    let jobs = vec![
        g1.job(&nets.critics[0], &b.critic_acts[0], &b.critic_d_out[0]),
        g2.job(&nets.critics[1], &b.critic_acts[1], &b.critic_d_out[1]),
        b.policy_grads
            .job(&nets.policy, b.policy_acts, b.policy_d_out),
    ];
    backward_in_halves(s.pool, jobs)?;
    let Step {
        cfg,
        critic_opt,
        actor_opt,
        alpha_opt,
        pool,
        ..
    } = s;
    let pool = *pool;

    let mut adds = Vec::new();
    for g in [&mut *g1, &mut *g2, &mut *b.policy_grads] {
        g.pieces(&mut adds);
    }
    let add = |part: Vec<(&mut [f32], &[f32])>| {
        for (mine, theirs) in part {
            mine.iter_mut().zip(theirs).for_each(|(m, t)| *m += t);
        }
    };
    let (x, y) = halves(adds, |(mine, _)| mine.len());
    join(pool, || add(x), || add(y));

    let (q, p) = ([&g1.grads, &g2.grads], [&b.policy_grads.grads]);
    let critic_grads = nets.critic_order.views(&q);
    let policy_grads = nets.actor_order.views(&p);
    let targets = nets.critic_order.pairs(&nets.critics, &nets.targets);
    let alpha_grad = [alpha_loss];
    let mut work = Vec::new();
    let critic_steps = critic_opt.steps(&critic_grads)?;
    for ((step, g), target) in critic_steps.into_iter().zip(&critic_grads).zip(targets) {
        if let (Some(step), Some(g)) = (step, g) {
            work.push(VarWork::Step(step, g, target));
        }
    }
    for (c, t) in nets.critics.iter().zip(&nets.targets) {
        work.push(VarWork::Polyak(&c.scale, &t.scale));
    }
    for (step, g) in actor_opt
        .steps(&policy_grads)?
        .into_iter()
        .zip(&policy_grads)
    {
        if let (Some(step), Some(g)) = (step, g) {
            work.push(VarWork::Step(step, g, None));
        }
    }
    if cfg.autotune_alpha {
        for step in alpha_opt.steps(&[Some(&alpha_grad)])?.into_iter().flatten() {
            work.push(VarWork::Step(step, &alpha_grad, None));
        }
    }
    let tau = cfg.tau as f32;
    let run = |part: Vec<VarWork<'_>>| part.into_iter().try_for_each(|w| w.run(tau));
    let (x, y) = halves(work, VarWork::cost);
    let (x, y) = join(pool, || run(x), || run(y));
    x.and(y)
}

/// One variable's share of the step phase ([`backward_and_step`]).
enum VarWork<'a> {
    /// Its Adam step with its gradient, then, for a critic's, the target's Polyak step
    /// (critic, target).
    Step(VarStep<'a>, &'a [f32], Option<(&'a Var, &'a Var)>),
    /// A target's Polyak step alone (critic, target): the input scale, which no optimiser
    /// steps.
    Polyak(&'a Var, &'a Var),
}

impl VarWork<'_> {
    /// Its cost in passes over a value: an Adam step reads and writes about twice what a
    /// Polyak step does. O(1).
    fn cost(&self) -> usize {
        match self {
            Self::Step(step, _, target) => 2 * step.len() + target.map_or(0, |_| step.len()),
            Self::Polyak(..) => 1,
        }
    }

    /// Does it, with Polyak rate `tau`. O(values).
    fn run(self, tau: f32) -> Result<()> {
        match self {
            Self::Step(step, g, target) => {
                step.apply(g)?;
                match target {
                    Some((critic, target)) => crate::sac::polyak_var(critic, target, tau),
                    None => Ok(()),
                }
            }
            Self::Polyak(critic, target) => crate::sac::polyak_var(critic, target, tau),
        }
    }
}

/// `items` in two lists of about equal total `cost`: the costliest first, each to the list
/// with less so far (ties to the first). Deterministic. O(n log n).
pub(crate) fn halves<T>(items: Vec<T>, cost: impl Fn(&T) -> usize) -> (Vec<T>, Vec<T>) {
    let mut items: Vec<(usize, T)> = items.into_iter().map(|t| (cost(&t), t)).collect();
    items.sort_by_key(|t| std::cmp::Reverse(t.0));
    let (mut x, mut y) = (Vec::new(), Vec::new());
    let (mut cx, mut cy) = (0, 0);
    for (c, t) in items {
        if cx <= cy {
            cx += c;
            x.push(t);
        } else {
            cy += c;
            y.push(t);
        }
    }
    (x, y)
}

/// Values per piece of the halves' addition ([`HalfGrads::pieces`]): small enough that the
/// pieces share out evenly between two threads.
const ADD_PIECE: usize = 8192;

impl Net {
    /// ∂loss/∂x of the last [`Net::forward`]'s input x (before the input scale), from `d_out`
    /// (∂loss/∂output, `[rows, outputs]`), into `out` (`[rows, inputs]`); no weight gradient is
    /// formed. `grads` lends its scratch. O(rows · weights).
    pub(crate) fn input_gradient(
        &self,
        acts: &Acts,
        d_out: &[f32],
        grads: &mut Grads,
        out: &mut Vec<f32>,
    ) -> Result<()> {
        let rows = acts.rows;
        grads.delta.clear();
        grads.delta.extend_from_slice(d_out);
        for (i, layer) in self.layers.iter().enumerate().rev() {
            let (k, n) = (layer.inputs, layer.outputs);
            grads.back.clear();
            grads.back.resize(rows * k, 0.0);
            with_values(layer.w.as_tensor(), |w| {
                linear_input_gradient(&grads.delta, rows, (k, n), w, &mut grads.back, false);
            })?;
            if i > 0 {
                relu_backward_in_place(&mut grads.back, &acts.outs[i - 1]);
            }
            std::mem::swap(&mut grads.delta, &mut grads.back);
        }
        out.clear();
        with_values(self.scale.as_tensor(), |scale| {
            for row in grads.delta.chunks_exact(self.layers[0].inputs) {
                out.extend(row.iter().zip(scale).map(|(g, s)| g * s));
            }
        })?;
        Ok(())
    }
}

/// Where each of an optimiser's variables finds its gradient: (network, layer, is bias).
pub(crate) struct GradOrder(Vec<Option<(usize, usize, bool)>>);

impl GradOrder {
    /// The order of `adam`'s variables over `nets` (a variable of none of them gets none).
    pub(crate) fn new(adam: &Adam, nets: &[&Net]) -> Self {
        let find = |name: &str| {
            nets.iter().enumerate().find_map(|(k, net)| {
                let rest = name.strip_prefix(&net.prefix)?.strip_prefix(".layers.")?;
                let (layer, kind) = rest.split_once('.')?;
                let layer: usize = layer.parse().ok()?;
                (layer < net.layers.len()).then_some((k, layer, kind == "bias"))
            })
        };
        Self(adam.names().map(find).collect())
    }

    /// For each of the optimiser's variables, that variable in `from` and the same one in
    /// `to` (networks of the same shapes, in the same order: the critics and their targets).
    pub(crate) fn pairs<'a>(
        &self,
        from: &'a [Net],
        to: &'a [Net],
    ) -> Vec<Option<(&'a Var, &'a Var)>> {
        self.0
            .iter()
            .map(|slot| {
                slot.map(|(k, layer, bias)| {
                    let (f, t) = (&from[k].layers[layer], &to[k].layers[layer]);
                    if bias { (&f.b, &t.b) } else { (&f.w, &t.w) }
                })
            })
            .collect()
    }

    /// The gradients in the optimiser's order.
    pub(crate) fn views<'a>(&self, grads: &[&'a Grads]) -> Vec<Option<&'a [f32]>> {
        self.0
            .iter()
            .map(|slot| {
                slot.map(|(k, layer, bias)| {
                    let g = grads[k];
                    if bias {
                        g.b[layer].as_slice()
                    } else {
                        g.w[layer].as_slice()
                    }
                })
            })
            .collect()
    }
}

/// A batch's columns on the host.
pub(crate) struct HostBatch {
    pub(crate) rows: usize,
    pub(crate) obs: Vec<f32>,
    pub(crate) next_obs: Vec<f32>,
    /// Discrete actions (empty for continuous ones).
    pub(crate) actions: Vec<u32>,
    /// Continuous actions, `[rows, d]` (empty for discrete ones).
    pub(crate) continuous: Vec<f32>,
    pub(crate) rewards: Vec<f32>,
    pub(crate) discount: Vec<f32>,
    /// Importance weights (all 1 without).
    pub(crate) weights: Vec<f32>,
    /// A teacher's action for every row (behaviour cloning); empty: none.
    pub(crate) teacher: Vec<u32>,
}

impl HostBatch {
    /// The columns of `b`.
    pub(crate) fn of(b: &crate::SacBatch) -> Result<Self> {
        let flat = |t: &candle_core::Tensor| t.flatten_all()?.to_vec1::<f32>();
        let rows = b.rewards.dim(0)?;
        let (actions, continuous) = match b.actions.dtype() {
            candle_core::DType::U32 => (b.actions.to_vec1::<u32>()?, Vec::new()),
            _ => (Vec::new(), flat(&b.actions)?),
        };
        Ok(Self {
            rows,
            obs: flat(&b.obs)?,
            next_obs: flat(&b.next_obs)?,
            rewards: flat(&b.rewards)?,
            discount: flat(&b.discount)?,
            weights: match &b.weights {
                Some(w) => flat(w)?,
                None => vec![1.0; rows],
            },
            actions,
            continuous,
            teacher: Vec::new(),
        })
    }
}

/// The target side of phase 1: the policy and the target critics at s′, and y.
#[derive(Default)]
struct TargetSide {
    policy: Acts,
    targets: [Acts; 2],
    probs: Vec<f32>,
    log_probs: Vec<f32>,
    y: Vec<f32>,
}

/// The critics' side: their activations at s, gradients and output gradients.
#[derive(Default)]
struct CriticSide {
    acts: [Acts; 2],
    grads: [HalfGrads; 2],
    d_out: [Vec<f32>; 2],
}

impl CriticSide {
    /// Both critics' losses against `y` and their output gradients (into `d_out`), with each
    /// row's TD error. O(rows).
    fn losses(&mut self, b: &HostBatch, actions: usize, y: &[f32]) -> ([f32; 2], Vec<f32>) {
        let mut losses = [0f32; 2];
        let mut td = vec![0f32; b.rows];
        for ((loss, acts), d) in losses.iter_mut().zip(&self.acts).zip(&mut self.d_out) {
            *loss = critic_loss(b, actions, acts.output(), y, d, &mut td);
        }
        (losses, td)
    }
}

/// The actor's side: the policy at s, its gradients, and the critics' values it maximises.
#[derive(Default)]
struct ActorSide {
    acts: Acts,
    grads: HalfGrads,
    probs: Vec<f32>,
    log_probs: Vec<f32>,
    d_logits: Vec<f32>,
    q: Vec<f32>,
}

impl ActorSide {
    /// The actor's loss mean Σ π (α log π − Q) (plus the cloning term with a teacher) and the
    /// policy's entropy, with the loss's gradient in the logits into `d_logits`. The actor
    /// maximises the critics' values before their step, held constant. O(rows · actions).
    fn loss(
        &mut self,
        b: &HostBatch,
        (rows, actions): (usize, usize),
        alpha: f32,
        cfg: &crate::SacConfig,
        critics: &CriticSide,
    ) -> (f32, f32) {
        let q = [critics.acts[0].output(), critics.acts[1].output()];
        actor_values(q, cfg.avg_q_actor, &mut self.q);
        log_softmax(
            self.acts.output(),
            actions,
            &mut self.probs,
            &mut self.log_probs,
        );
        let pi = (&self.probs[..], &self.log_probs[..]);
        let (mut loss, entropy) = actor_loss(rows, actions, alpha, pi, &self.q, &mut self.d_logits);
        if !b.teacher.is_empty() {
            let weight = cfg.bc_weight as f32;
            loss += cloning_loss((rows, actions), weight, pi, &b.teacher, &mut self.d_logits);
        }
        (loss, entropy)
    }
}

/// The networks a fused update reads and writes, as views of the agent's maps, with the
/// optimisers' orders of their gradients: the same for both fused engines.
pub(crate) struct Nets {
    pub(crate) policy: Net,
    pub(crate) critics: [Net; 2],
    pub(crate) targets: [Net; 2],
    pub(crate) critic_order: GradOrder,
    pub(crate) actor_order: GradOrder,
}

impl Nets {
    /// The networks of an agent's actor, critic and target maps, in the optimisers' orders.
    pub(crate) fn new(
        [actor_vars, critic_vars, target_vars]: [&VarMap; 3],
        actor_opt: &Adam,
        critic_opt: &Adam,
    ) -> Result<Self> {
        let policy = Net::from_vars(actor_vars, "policy")?;
        let critics = [
            Net::from_vars(critic_vars, "q1")?,
            Net::from_vars(critic_vars, "q2")?,
        ];
        let targets = [
            Net::from_vars(target_vars, "q1")?,
            Net::from_vars(target_vars, "q2")?,
        ];
        Ok(Self {
            critic_order: GradOrder::new(critic_opt, &[&critics[0], &critics[1]]),
            actor_order: GradOrder::new(actor_opt, &[&policy]),
            policy,
            critics,
            targets,
        })
    }
}

/// The fused discrete update's networks and reused buffers.
pub(crate) struct FusedUpdate {
    nets: Nets,
    target_side: TargetSide,
    critic_side: CriticSide,
    actor_side: ActorSide,
}

/// What one fused update (discrete or continuous) changes and reads besides its own buffers.
pub(crate) struct Step<'a> {
    pub(crate) cfg: &'a crate::SacConfig,
    pub(crate) critic_opt: &'a mut Adam,
    pub(crate) actor_opt: &'a mut Adam,
    pub(crate) alpha_opt: &'a mut Adam,
    pub(crate) log_alpha: &'a Var,
    pub(crate) alpha: f32,
    pub(crate) target_entropy: f32,
    pub(crate) pool: Option<&'a UpdateThreads>,
    /// The update's standard normal draws (continuous: `[rows, d]` for a′, then `[rows, d]`
    /// for ã; discrete: none).
    pub(crate) noise: &'a [f32],
}

impl FusedUpdate {
    /// The engine over the networks `nets`.
    pub(crate) fn new(nets: Nets) -> Self {
        Self {
            nets,
            target_side: TargetSide::default(),
            critic_side: CriticSide::default(),
            actor_side: ActorSide::default(),
        }
    }

    /// One update (the phases of [`crate::Sac::update_with_td`], in three: every forward
    /// pass, every backward pass in halves of the batch, the steps; side by side on
    /// `pool` when given); returns its statistics and each row's TD error.
    pub(crate) fn run(
        &mut self,
        s: Step<'_>,
        b: &HostBatch,
    ) -> Result<(crate::UpdateStats, Vec<f32>)> {
        let Self {
            nets,
            target_side,
            critic_side,
            actor_side,
        } = self;
        let Nets {
            policy,
            critics,
            targets,
            ..
        } = &*nets;
        let (rows, actions) = (b.rows, policy.outputs());
        let alpha = s.alpha;

        // Phase 1, every forward pass: the critics and the policy at s | the policy and the
        // target critics at s′, and the target y.
        let (now, y) = join(
            s.pool,
            || -> Result<()> {
                for (net, acts) in critics.iter().zip(critic_side.acts.iter_mut()) {
                    net.forward(&b.obs, rows, acts)?;
                }
                policy.forward(&b.obs, rows, &mut actor_side.acts)
            },
            || -> Result<()> {
                let t = &mut *target_side;
                policy.forward(&b.next_obs, rows, &mut t.policy)?;
                for (net, acts) in targets.iter().zip(t.targets.iter_mut()) {
                    net.forward(&b.next_obs, rows, acts)?;
                }
                log_softmax(t.policy.output(), actions, &mut t.probs, &mut t.log_probs);
                let q = [t.targets[0].output(), t.targets[1].output()];
                soft_targets(b, actions, alpha, (&t.probs, &t.log_probs), q, &mut t.y);
                Ok(())
            },
        );
        now?;
        y?;
        let mut s = s;
        let (critic_losses, td) = critic_side.losses(b, actions, &target_side.y);
        let (policy_loss, entropy) = actor_side.loss(b, (rows, actions), alpha, s.cfg, critic_side);

        // Phases 2 and 3: every backward pass in halves, then the steps. mean Σ π (−α (log π +
        // H̄)) = −α (H̄ − H); its gradient in log α is itself.
        let alpha_loss = -alpha * (s.target_entropy - entropy);
        let c = &mut *critic_side;
        let a = &mut *actor_side;
        let backwards = Backwards {
            critic_acts: &c.acts,
            critic_d_out: &c.d_out,
            critic_grads: &mut c.grads,
            policy_acts: &a.acts,
            policy_d_out: &a.d_logits,
            policy_grads: &mut a.grads,
        };
        backward_and_step(&mut s, nets, backwards, alpha_loss)?;
        let ([q1_loss, q2_loss], td) = (critic_losses, td);
        let alpha_now = s.log_alpha.as_tensor().exp()?.to_scalar::<f32>()?;
        Ok((
            crate::UpdateStats {
                q1_loss,
                q2_loss,
                policy_loss,
                alpha_loss,
                alpha: alpha_now,
                entropy,
                smoothness: 0.0,
            },
            td,
        ))
    }
}

/// The values the actor maximises: the critics' mean (`avg_q_actor`) or their minimum.
fn actor_values([q1, q2]: [&[f32]; 2], average: bool, q: &mut Vec<f32>) {
    q.clear();
    if average {
        q.extend(q1.iter().zip(q2).map(|(a, b)| 0.5 * (a + b)));
    } else {
        q.extend(q1.iter().zip(q2).map(|(a, b)| a.min(*b)));
    }
}

/// The soft TD targets y = r + γⁿ Σ π (min(Q̄₁, Q̄₂) − α log π) (V(s′) exact over the actions),
/// from the policy's probabilities and log-probabilities at s′ and the target critics' values.
fn soft_targets(
    b: &HostBatch,
    actions: usize,
    alpha: f32,
    (probs, log_probs): (&[f32], &[f32]),
    [t1, t2]: [&[f32]; 2],
    y: &mut Vec<f32>,
) {
    y.clear();
    for r in 0..b.rows {
        let v: f32 = (r * actions..(r + 1) * actions)
            .map(|i| probs[i] * (t1[i].min(t2[i]) - alpha * log_probs[i]))
            .sum();
        y.push(b.rewards[r] + b.discount[r] * v);
    }
}

/// One critic's loss ½ · mean w (Q(s, a) − y)², its gradient in the critic's outputs (`d`) and
/// each row's largest |TD error| so far (`td`).
fn critic_loss(
    b: &HostBatch,
    actions: usize,
    q: &[f32],
    y: &[f32],
    d: &mut Vec<f32>,
    td: &mut [f32],
) -> f32 {
    let rows = b.rows;
    d.clear();
    d.resize(rows * actions, 0.0);
    let mut loss = 0f32;
    for r in 0..rows {
        let i = r * actions + b.actions[r] as usize;
        let e = q[i] - y[r];
        loss += b.weights[r] * e * e;
        // ∂(½ · mean w e²)/∂Q(s, a) = w e / B, on the taken action only.
        d[i] = b.weights[r] * e / rows as f32;
        td[r] = td[r].max(e.abs());
    }
    loss * 0.5 / rows as f32
}

/// The actor's loss mean Σ π (α log π − Q) and the policy's entropy, with the loss's gradient
/// in the logits written to `d_logits`.
fn actor_loss(
    rows: usize,
    actions: usize,
    alpha: f32,
    (probs, log_probs): (&[f32], &[f32]),
    q: &[f32],
    d_logits: &mut Vec<f32>,
) -> (f32, f32) {
    d_logits.clear();
    let (mut loss, mut entropy) = (0f32, 0f32);
    for r in 0..rows {
        let at = r * actions..(r + 1) * actions;
        // Row loss ḡ = Σ π g with g = α log π − Q; ∂ḡ/∂z_j = π_j (g_j − ḡ) (the log π term's
        // own derivative sums to zero).
        let g = |i: usize| alpha * log_probs[i] - q[i];
        let mean_g: f32 = at.clone().map(|i| probs[i] * g(i)).sum();
        loss += mean_g;
        entropy -= at.clone().map(|i| probs[i] * log_probs[i]).sum::<f32>();
        for i in at {
            d_logits.push(probs[i] * (g(i) - mean_g) / rows as f32);
        }
    }
    (loss / rows as f32, entropy / rows as f32)
}

/// The behaviour-cloning term λ · mean −log π(a*_r | s_r) towards the teacher's actions `a*`,
/// its gradient in the logits, λ (π − 1[a*]) / rows, added to `d_logits`; returns its value.
fn cloning_loss(
    (rows, actions): (usize, usize),
    weight: f32,
    (probs, log_probs): (&[f32], &[f32]),
    teacher: &[u32],
    d_logits: &mut [f32],
) -> f32 {
    let mut loss = 0f32;
    for (r, &a) in teacher.iter().enumerate().take(rows) {
        let a = (a as usize).min(actions - 1);
        loss -= log_probs[r * actions + a];
        for j in 0..actions {
            let target = if j == a { 1.0 } else { 0.0 };
            d_logits[r * actions + j] += weight * (probs[r * actions + j] - target) / rows as f32;
        }
    }
    weight * loss / rows as f32
}

/// `a` and `b`, side by side on `pool`'s two threads, or one after the other without it.
pub(crate) fn join<A, B, RA, RB>(pool: Option<&UpdateThreads>, a: A, b: B) -> (RA, RB)
where
    A: FnOnce() -> RA + Send,
    B: FnOnce() -> RB + Send,
    RA: Send,
    RB: Send,
{
    match pool {
        Some(pool) => pool.join(a, b),
        None => (a(), b()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    impl Grads {
        /// Adds `other`'s weight and bias gradients into these (the same network's). O(weights).
        fn add(&mut self, other: &Grads) {
            let pairs = self
                .w
                .iter_mut()
                .zip(&other.w)
                .chain(self.b.iter_mut().zip(&other.b));
            for (mine, theirs) in pairs {
                mine.iter_mut().zip(theirs).for_each(|(m, t)| *m += t);
            }
        }
    }

    #[test]
    fn halves_gives_the_costliest_first_to_the_lighter_list() {
        // 5 | 4, then 3 to the 4 (7), 3 to the 5 (8), 1 to the 7 (8).
        let (x, y) = halves(vec![3, 1, 5, 3, 4], |&c| c);
        assert_eq!((x, y), (vec![5, 3], vec![4, 3, 1]));
        let (x, y) = halves(Vec::<usize>::new(), |&c| c);
        assert!(x.is_empty() && y.is_empty());
    }

    #[test]
    fn the_cloning_term_is_the_teachers_negative_log_likelihood_and_its_gradient_pi_minus_one_hot()
    {
        // Two rows of two actions: π = (0.25, 0.75) and (0.5, 0.5); the teacher says 0 and 1.
        let probs = [0.25f32, 0.75, 0.5, 0.5];
        let log_probs: Vec<f32> = probs.iter().map(|p| p.ln()).collect();
        let mut d = vec![0.1f32; 4];
        let loss = cloning_loss((2, 2), 2.0, (&probs, &log_probs), &[0, 1], &mut d);
        // λ · mean(−ln 0.25, −ln 0.5) = 2 · (1.386294 + 0.693147) / 2
        assert!((loss - 2.079442).abs() < 1e-5, "{loss}");
        // 0.1 + λ (π − 1[a*]) / rows
        let want = [0.1 - 0.75, 0.1 + 0.75, 0.1 + 0.5, 0.1 - 0.5];
        for (g, w) in d.iter().zip(want) {
            assert!((g - w).abs() < 1e-6, "{d:?}");
        }
    }
    use buoy_model::{MlpConfig, PolicyNet};
    use candle_core::{DType, Device, Tensor};
    use candle_nn::VarBuilder;

    fn close(a: &[f32], b: &[f32], tol: f32) {
        assert_eq!(a.len(), b.len());
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!((x - y).abs() <= tol * (1.0 + y.abs()), "{i}: {x} vs {y}");
        }
    }

    #[test]
    fn forward_and_backward_match_candle_autograd() {
        let vars = VarMap::new();
        let cfg = MlpConfig {
            input: 7,
            hidden: vec![16, 12],
            output: 5,
        };
        let policy = PolicyNet::new(
            &cfg,
            VarBuilder::from_varmap(&vars, DType::F32, &Device::Cpu),
        )
        .expect("net");
        buoy_model::set_input_scale(&vars, &[1.0, 2.0, 0.5, 1.0, 1.0, 3.0, 1.0]).expect("scale");
        let rows = 9;
        let x: Vec<f32> = (0..rows * 7).map(|i| ((i as f32) * 0.37).sin()).collect();
        // A loss with a gradient on every output: Σ c ⊙ out, c fixed.
        let c: Vec<f32> = (0..rows * 5).map(|i| ((i as f32) * 0.71).cos()).collect();
        let xt = Tensor::from_slice(&x, (rows, 7), &Device::Cpu).expect("x");
        let ct = Tensor::from_slice(&c, (rows, 5), &Device::Cpu).expect("c");
        let out = policy.logits(&xt).expect("forward");
        let loss = (&out * &ct).expect("mul").sum_all().expect("sum");
        let grads = loss.backward().expect("backward");

        let net = Net::from_vars(&vars, "policy").expect("fused net");
        assert_eq!(net.outputs(), 5);
        let mut acts = Acts::default();
        net.forward(&x, rows, &mut acts).expect("fused forward");
        close(
            acts.output(),
            &out.flatten_all().and_then(|t| t.to_vec1()).expect("out"),
            1e-5,
        );
        // The two halves' sum (4 rows and 5) is the whole batch's gradient.
        let (mut g, mut half) = (Grads::default(), Grads::default());
        let job = Backward {
            net: &net,
            acts: &acts,
            d_out: &c,
            grads: &mut g,
            half: &mut half,
        };
        backward_in_halves(None, vec![job]).expect("fused backward");
        g.add(&half);
        let data = vars.data().lock().expect("vars");
        for layer in 0..3 {
            for (kind, mine) in [("weight", &g.w[layer]), ("bias", &g.b[layer])] {
                let var = &data[&format!("policy.layers.{layer}.{kind}")];
                let want = grads
                    .get(var.as_tensor())
                    .expect("candle gradient")
                    .flatten_all()
                    .and_then(|t| t.to_vec1::<f32>())
                    .expect("values");
                close(mine, &want, 1e-4);
            }
        }
    }
}
