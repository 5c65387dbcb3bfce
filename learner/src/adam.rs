//! Adam whose state can be saved and restored (candle-nn's optimisers keep theirs private,
//! and a resumed run must continue with the same moments).
//!
//! The update runs on plain `f32` slices, one pass per variable through the one Adam kernel
//! (`buoy_model::adam`), instead of the dozen tensor-sized temporaries a tensor-op formulation
//! allocates per variable.

use buoy_model::adam::AdamStep;
use candle_core::{Result, Tensor, Var};

/// Adam hyperparameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamParams {
    /// Learning rate.
    pub lr: f64,
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Denominator ε.
    pub eps: f64,
    /// Clip the global gradient norm of the group to this, when set.
    pub max_grad_norm: Option<f64>,
}

/// One optimiser over a named group of variables.
pub struct Adam {
    params: AdamParams,
    vars: Vec<(String, Var)>,
    m: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
    step: u64,
}

impl std::fmt::Debug for Adam {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Adam")
            .field("params", &self.params)
            .field("vars", &self.vars.len())
            .field("step", &self.step)
            .finish()
    }
}

/// One variable's share of an [`Adam`] step ([`Adam::steps`]): the steps of different
/// variables touch nothing in common, so they may run side by side.
pub struct VarStep<'a> {
    var: &'a Var,
    m: &'a mut [f32],
    v: &'a mut [f32],
    kernel: AdamStep,
    scale: f32,
}

impl VarStep<'_> {
    /// The variable's values. O(1).
    pub fn len(&self) -> usize {
        self.m.len()
    }

    /// Whether the variable has no values. O(1).
    pub fn is_empty(&self) -> bool {
        self.m.is_empty()
    }

    /// The variable, rewritten in place with gradient `g` (its length, checked by
    /// [`Adam::steps`]). O(len).
    pub fn apply(self, g: &[f32]) -> Result<()> {
        let Self {
            var,
            m,
            v,
            kernel,
            scale,
        } = self;
        crate::kernels::rewrite(var.as_tensor(), |w| kernel.apply_all(w, g, scale, m, v))
    }
}

/// The saved state of an [`Adam`]: moments by variable name and the step count.
#[derive(Clone, Debug, PartialEq)]
pub struct AdamState {
    /// Steps taken.
    pub step: u64,
    /// (name, first moment, second moment) per variable.
    pub moments: Vec<(String, Vec<f32>, Vec<f32>)>,
}

impl Adam {
    /// An optimiser of `vars` (sorted by name, so state files are stable).
    pub fn new(mut vars: Vec<(String, Var)>, params: AdamParams) -> Self {
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        let zeros = |v: &Var| vec![0.0f32; v.elem_count()];
        Self {
            m: vars.iter().map(|(_, v)| zeros(v)).collect(),
            v: vars.iter().map(|(_, v)| zeros(v)).collect(),
            params,
            vars,
            step: 0,
        }
    }

    /// The learning rate of the next step.
    pub fn lr(&self) -> f64 {
        self.params.lr
    }

    /// Sets the learning rate of the next steps (a schedule's).
    pub fn set_lr(&mut self, lr: f64) {
        self.params.lr = lr;
    }

    /// The variables' names, in the order [`Adam::apply`] takes their gradients.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.vars.iter().map(|(n, _)| n.as_str())
    }

    /// Backpropagates `loss` and takes one step on every variable it reaches.
    pub fn backward_step(&mut self, loss: &Tensor) -> Result<()> {
        let flat = self.gradients(loss)?;
        self.apply_owned(&flat)
    }

    /// Backpropagates `loss` and returns its gradient in each of the optimiser's variables
    /// ([`Adam::names`] order; `None` where it does not reach), changing nothing: reading the
    /// variables only, so another thread may read them meanwhile.
    pub fn gradients(&self, loss: &Tensor) -> Result<Vec<Option<Vec<f32>>>> {
        let grads = loss.backward()?;
        let mut flat: Vec<Option<Vec<f32>>> = Vec::with_capacity(self.vars.len());
        for (_, var) in &self.vars {
            flat.push(match grads.get(var.as_tensor()) {
                Some(g) => Some(g.flatten_all()?.to_vec1::<f32>()?),
                None => None,
            });
        }
        Ok(flat)
    }

    /// [`Adam::apply`] of gradients [`Adam::gradients`] returned.
    pub fn apply_owned(&mut self, grads: &[Option<Vec<f32>>]) -> Result<()> {
        let views: Vec<Option<&[f32]>> = grads.iter().map(Option::as_deref).collect();
        self.apply(&views)
    }

    /// One step with the gradients `grads` (one per variable in [`Adam::names`] order; `None`
    /// leaves that variable and its moments as they are), clipped together to
    /// `max_grad_norm` when set. Each variable is rewritten in place in one fused pass over
    /// weight, gradient and moments. O(parameters).
    pub fn apply(&mut self, grads: &[Option<&[f32]>]) -> Result<()> {
        let steps = self.steps(grads)?;
        for (step, g) in steps.into_iter().zip(grads) {
            if let (Some(step), Some(g)) = (step, g) {
                step.apply(g)?;
            }
        }
        Ok(())
    }

    /// [`Adam::apply`] split by variable, to be applied on any thread: the step count advances
    /// and the gradients' scale (their global norm clipped to `max_grad_norm`) is fixed here;
    /// each [`VarStep`] (`None` where `grads` has none) then steps its own variable with its
    /// gradient. O(parameters) with clipping, O(variables) without.
    pub fn steps(&mut self, grads: &[Option<&[f32]>]) -> Result<Vec<Option<VarStep<'_>>>> {
        if grads.len() != self.vars.len() {
            return Err(candle_core::Error::Msg(format!(
                "adam: {} gradients for {} variables",
                grads.len(),
                self.vars.len()
            )));
        }
        for ((name, _), (g, m)) in self.vars.iter().zip(grads.iter().zip(&self.m)) {
            if let Some(g) = g
                && g.len() != m.len()
            {
                return Err(candle_core::Error::Msg(format!(
                    "adam: gradient of {name} has {} values, the variable {}",
                    g.len(),
                    m.len()
                )));
            }
        }
        let mut scale = 1.0f64;
        if let Some(max) = self.params.max_grad_norm {
            let sq: f64 = grads
                .iter()
                .flatten()
                .flat_map(|g| g.iter())
                .map(|&x| f64::from(x) * f64::from(x))
                .sum();
            let norm = sq.sqrt();
            if norm > max {
                scale = max / (norm + 1e-12);
            }
        }
        self.step += 1;
        let p = self.params;
        let kernel = AdamStep::new(p.lr, (p.beta1, p.beta2), p.eps, self.step);
        let scale = scale as f32;
        let slots = self
            .vars
            .iter()
            .zip(self.m.iter_mut().zip(self.v.iter_mut()));
        Ok(slots
            .zip(grads)
            .map(|(((_, var), (m, v)), g)| {
                g.map(|_| VarStep {
                    var,
                    m,
                    v,
                    kernel,
                    scale,
                })
            })
            .collect())
    }

    /// The state to save.
    pub fn state(&self) -> AdamState {
        AdamState {
            step: self.step,
            moments: self
                .vars
                .iter()
                .zip(self.m.iter().zip(&self.v))
                .map(|((n, _), (m, v))| (n.clone(), m.clone(), v.clone()))
                .collect(),
        }
    }

    /// Restores a saved state; every variable must be present with the right size, and
    /// nothing changes unless all are.
    pub fn load_state(&mut self, state: &AdamState) -> Result<()> {
        let mut m = Vec::with_capacity(self.vars.len());
        let mut v = Vec::with_capacity(self.vars.len());
        for (name, var) in &self.vars {
            let (_, sm, sv) = state
                .moments
                .iter()
                .find(|(n, _, _)| n == name)
                .ok_or_else(|| candle_core::Error::Msg(format!("optimiser state lacks {name}")))?;
            if sm.len() != var.elem_count() || sv.len() != var.elem_count() {
                return Err(candle_core::Error::Msg(format!(
                    "optimiser state of {name} has the wrong size"
                )));
            }
            m.push(sm.clone());
            v.push(sv.clone());
        }
        self.m = m;
        self.v = v;
        self.step = state.step;
        Ok(())
    }
}
