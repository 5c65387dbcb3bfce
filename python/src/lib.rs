//! `buoy._native`: the simulator (`buoy_sim`) for Python — one environment, a vector of them
//! stepped in one call with the GIL released, and the scripted reference controllers. The
//! Gymnasium classes in `python/buoy/envs.py` wrap these; the arithmetic is the Rust one, so a
//! seed and an action sequence give what `buoy sim rollout` gives, to the last bit.
//!
//! Observations are the policy inputs the Rust actors feed their networks (f32, the length
//! `[env.policy_input]` makes them); the raw Eq. (1) observation comes back as f64 beside them.

use std::sync::Arc;

use std::sync::Mutex;

use buoy_sim::controllers::ControllerKind;
use buoy_sim::{
    ACTION_DIM, Action, ActionSpace, EnvConfig, Mode, OBS_DIM, Observation, PolicyInputs, SimError,
    Step,
};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// The environment config from the JSON of an `[env]` table (what `buoy.env_config` makes of a
/// config file, TOML text or a dict), unknown keys refused, validated; `None` is the
/// specification's defaults, as `buoy sim rollout` without `--config` runs.
fn env_config(json: Option<&str>) -> PyResult<Arc<EnvConfig>> {
    let Some(json) = json else {
        return Ok(Arc::new(EnvConfig::default()));
    };
    let cfg: EnvConfig =
        serde_json::from_str(json).map_err(|e| value_error(format!("[env] config: {e}")))?;
    cfg.validate().map_err(value_error)?;
    Ok(Arc::new(cfg))
}

fn mode(name: &str) -> PyResult<Mode> {
    name.parse::<Mode>().map_err(value_error)
}

/// A discrete action of `space` from an integer, refused outside `0..space.num_actions()`.
fn check_action(space: ActionSpace, a: i64) -> PyResult<Action> {
    let n = space.num_actions().unwrap_or(0);
    u32::try_from(a)
        .ok()
        .filter(|&a| (a as usize) < n)
        .map(Action::Discrete)
        .ok_or_else(|| value_error(format!("action must be in 0..{n}, got {a}")))
}

/// A continuous action from two finite values.
fn check_command(values: &[f64]) -> PyResult<Action> {
    let command: [f64; ACTION_DIM] = values.try_into().map_err(|_| {
        value_error(format!(
            "a continuous action is two numbers (x, y), got {}",
            values.len()
        ))
    })?;
    Action::Continuous(command)
        .check(ActionSpace::Continuous)
        .map_err(value_error)
}

/// One action of `space` from Python: an integer for discrete actions, a pair of floats (a
/// sequence or an array) for continuous ones.
fn action_of(space: ActionSpace, action: &Bound<'_, PyAny>) -> PyResult<Action> {
    match space {
        ActionSpace::Discrete(set) => {
            let a: i64 = action.extract().map_err(|_| {
                value_error(format!(
                    "the environment takes discrete actions: an integer in 0..{}",
                    set.len()
                ))
            })?;
            check_action(space, a)
        }
        ActionSpace::Continuous => {
            let values: Vec<f64> = action.extract().map_err(|_| {
                value_error("the environment takes continuous actions: two numbers (x, y)")
            })?;
            check_command(&values)
        }
    }
}

/// An action as Python sees it: an int, or an (x, y) tuple.
fn action_to_py(py: Python<'_>, a: Action) -> PyResult<Py<PyAny>> {
    Ok(match a {
        Action::Discrete(i) => i.into_pyobject(py)?.into_any().unbind(),
        Action::Continuous([x, y]) => (x, y).into_pyobject(py)?.into_any().unbind(),
    })
}

fn raw_observation(values: &[f64]) -> PyResult<Observation> {
    let obs: Observation = values.try_into().map_err(|_| {
        value_error(format!(
            "an observation has {OBS_DIM} values, got {}",
            values.len()
        ))
    })?;
    if let Some(i) = obs.iter().position(|v| !v.is_finite()) {
        return Err(value_error(format!("observation value {i} is not finite")));
    }
    Ok(obs)
}

/// One step's facts for `info`, in the order `STEP_FIELDS` names them.
fn step_fields(s: &Step) -> [f64; 13] {
    [
        s.reward.base,
        s.reward.bonus,
        s.reward.rope,
        s.reward.switch,
        s.error(),
        s.lengths.ab,
        s.lengths.bc_a,
        s.lengths.bc_l,
        s.lengths.bc_3d,
        s.lengths.winch_tension,
        s.depth,
        f64::from(s.streak),
        f64::from(s.t),
    ]
}

/// The names of [`step_fields`]' values, as `info` keys.
const STEP_FIELDS: [&str; 13] = [
    "r_base",
    "r_bonus",
    "r_rope",
    "r_switch",
    "tracking_error",
    "l_ab",
    "l_bc_a",
    "l_bc_l",
    "r_bc_len",
    "winch_tension",
    "depth",
    "streak",
    "t",
];

/// What `Env.step` returns: `(obs, reward, terminated, truncated, info)`.
type EnvStep<'py> = (
    Bound<'py, PyArray1<f32>>,
    f64,
    bool,
    bool,
    Bound<'py, PyDict>,
);

/// What `VecEnv.step` returns: `(obs, rewards, terminated, truncated, final_obs, raw_obs,
/// fields)`.
type VecEnvStep<'py> = (
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
);

/// One buoy–winch environment (`buoy_sim::Env`) with its policy-input history.
#[pyclass(module = "buoy._native")]
struct Env {
    cfg: Arc<EnvConfig>,
    mode: Mode,
    env: buoy_sim::Env,
    inputs: PolicyInputs,
    /// The policy input of the observation the next action is chosen on.
    acting: Vec<f32>,
}

impl Env {
    fn write_acting(&mut self) {
        let obs = self.env.observation();
        self.inputs.write(&self.cfg, 0, &obs, 0, &mut self.acting);
    }
}

#[pymethods]
impl Env {
    /// `Env(mode, seed, config=None)`: `mode` one of env1, env2, path1, path2; `config` a
    /// JSON `[env]` table (`buoy.env_config` builds it).
    #[new]
    #[pyo3(signature = (mode, seed=0, config=None))]
    fn new(mode: &str, seed: u64, config: Option<&str>) -> PyResult<Self> {
        let cfg = env_config(config)?;
        let mode = self::mode(mode)?;
        let env = buoy_sim::Env::new(cfg.clone(), mode, seed).map_err(value_error)?;
        let inputs = PolicyInputs::new(&cfg, 1);
        let mut me = Self {
            acting: vec![0.0; inputs.dim()],
            cfg,
            mode,
            env,
            inputs,
        };
        me.write_acting();
        Ok(me)
    }

    /// Values in a policy input.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.inputs.dim()
    }

    /// The action space's name: `discrete` (the paper's five), `discrete9`, `discrete17`,
    /// `discrete33` or `continuous`.
    #[getter]
    fn action_space(&self) -> &'static str {
        self.cfg.action_space.name()
    }

    /// Discrete actions the environments take (0 for continuous ones).
    #[getter]
    fn num_actions(&self) -> usize {
        self.cfg.action_space.num_actions().unwrap_or(0)
    }

    /// Steps in an episode.
    #[getter]
    fn horizon(&self) -> u32 {
        self.cfg.horizon
    }

    /// The environment's whole config as TOML.
    #[getter]
    fn config(&self) -> String {
        self.cfg.to_toml_string()
    }

    /// Starts an episode: with `seed`, exactly `Env::new(config, mode, seed)`'s first episode;
    /// without, the next episode of the current RNG stream. Returns the policy input s_0.
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        match seed {
            Some(seed) => {
                self.env =
                    buoy_sim::Env::new(self.cfg.clone(), self.mode, seed).map_err(value_error)?;
            }
            None => {
                self.env.reset();
            }
        }
        self.inputs.reset(0);
        self.write_acting();
        Ok(PyArray1::from_slice(py, &self.acting))
    }

    /// The raw observation s (Eq. 1, f64) the next action is chosen on.
    fn raw_observation<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.env.observation())
    }

    /// One step with an action of the environment's space (an integer in 0..5, or a pair of
    /// floats taken onto the unit disc): `(obs, reward, terminated, truncated, info)`. `info`
    /// holds the raw observation (`raw_obs`, f64), the reward's parts, the tracking error,
    /// cable lengths, depth, streak and step index. After truncation, `step` fails until
    /// `reset`.
    fn step<'py>(&mut self, py: Python<'py>, action: &Bound<'py, PyAny>) -> PyResult<EnvStep<'py>> {
        let action = action_of(self.cfg.action_space, action)?;
        let step = self.env.step(action).map_err(value_error)?;
        self.inputs.advance(0, &self.acting, action);
        self.inputs
            .write(&self.cfg, 0, &step.obs, step.streak, &mut self.acting);
        let info = PyDict::new(py);
        info.set_item("raw_obs", PyArray1::from_slice(py, &step.obs))?;
        for (k, v) in STEP_FIELDS.iter().zip(step_fields(&step)) {
            info.set_item(*k, v)?;
        }
        Ok((
            PyArray1::from_slice(py, &self.acting),
            step.reward.total,
            step.terminated,
            step.truncated,
            info,
        ))
    }
}

/// `n` environments stepped together (`buoy_sim::VecEnv`), reset in the same call when an
/// episode truncates (Gymnasium's same-step autoreset).
#[pyclass(module = "buoy._native")]
struct VecEnv {
    cfg: Arc<EnvConfig>,
    mode: Mode,
    threads: usize,
    envs: buoy_sim::VecEnv,
    inputs: PolicyInputs,
    /// Policy inputs the next actions are chosen on, `[n, dim]`.
    acting: Vec<f32>,
    actions: Vec<Action>,
}

/// What one vector step returns to Python, before it becomes arrays.
struct VecOut {
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    raw_obs: Vec<f64>,
    rewards: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    fields: Vec<f64>,
}

impl VecEnv {
    fn write_acting(&mut self) {
        let dim = self.inputs.dim();
        for (i, (row, (obs, streak))) in self
            .acting
            .chunks_exact_mut(dim)
            .zip(self.envs.acting())
            .enumerate()
        {
            self.inputs.write(&self.cfg, i, obs, *streak, row);
        }
    }

    /// Steps every environment with `self.actions` and builds the policy inputs as the
    /// episode runner does (`buoy_sim::EpisodeRunner::step`). Runs without the GIL.
    fn step_all(&mut self) -> Result<VecOut, SimError> {
        let n = self.envs.len();
        let dim = self.inputs.dim();
        let steps = self.envs.step(&self.actions)?;
        let mut out = VecOut {
            obs: vec![0.0; n * dim],
            final_obs: vec![0.0; n * dim],
            raw_obs: Vec::with_capacity(n * OBS_DIM),
            rewards: Vec::with_capacity(n),
            terminated: Vec::with_capacity(n),
            truncated: Vec::with_capacity(n),
            fields: Vec::with_capacity(n * STEP_FIELDS.len()),
        };
        for (i, vs) in steps.iter().enumerate() {
            let st = &vs.step;
            let row = i * dim..(i + 1) * dim;
            self.inputs
                .advance(i, &self.acting[row.clone()], self.actions[i]);
            self.inputs.write(
                &self.cfg,
                i,
                &st.obs,
                st.streak,
                &mut out.final_obs[row.clone()],
            );
            if let Some(obs) = &vs.reset_obs {
                // A new episode: no past, streak 0 (what `VecEnv::acting` holds after a reset).
                self.inputs.reset(i);
                self.inputs.write(&self.cfg, i, obs, 0, &mut out.obs[row]);
            } else {
                out.obs[row.clone()].copy_from_slice(&out.final_obs[row]);
            }
            out.raw_obs.extend_from_slice(&st.obs);
            out.rewards.push(st.reward.total);
            out.terminated.push(st.terminated);
            out.truncated.push(st.truncated);
            out.fields.extend_from_slice(&step_fields(st));
        }
        self.acting.copy_from_slice(&out.obs);
        Ok(out)
    }
}

fn matrix<'py, T: numpy::Element>(
    py: Python<'py>,
    values: Vec<T>,
    cols: usize,
) -> PyResult<Bound<'py, PyArray2<T>>> {
    let rows = values.len() / cols.max(1);
    values.into_pyarray(py).reshape([rows, cols])
}

#[pymethods]
impl VecEnv {
    /// `VecEnv(mode, n, seed=0, threads=1, config=None)`: environment i is exactly
    /// `Env(mode, env_seed(seed, i), config)`.
    #[new]
    #[pyo3(signature = (mode, n, seed=0, threads=1, config=None))]
    fn new(
        mode: &str,
        n: usize,
        seed: u64,
        threads: usize,
        config: Option<&str>,
    ) -> PyResult<Self> {
        let cfg = env_config(config)?;
        let mode = self::mode(mode)?;
        if n == 0 {
            return Err(value_error(
                "a vector environment needs at least one environment",
            ));
        }
        let envs =
            buoy_sim::VecEnv::new(cfg.clone(), mode, n, seed, threads).map_err(value_error)?;
        let inputs = PolicyInputs::new(&cfg, n);
        let mut me = Self {
            acting: vec![0.0; n * inputs.dim()],
            actions: vec![cfg.action_space.stay(); n],
            cfg,
            mode,
            threads: threads.max(1),
            envs,
            inputs,
        };
        me.write_acting();
        Ok(me)
    }

    /// Number of environments.
    fn __len__(&self) -> usize {
        self.envs.len()
    }

    /// The action space's name (see `Env.action_space`).
    #[getter]
    fn action_space(&self) -> &'static str {
        self.cfg.action_space.name()
    }

    /// Discrete actions the environments take (0 for continuous ones).
    #[getter]
    fn num_actions(&self) -> usize {
        self.cfg.action_space.num_actions().unwrap_or(0)
    }

    /// Values in a policy input.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.inputs.dim()
    }

    /// Steps in an episode.
    #[getter]
    fn horizon(&self) -> u32 {
        self.cfg.horizon
    }

    /// Rebuilds every environment from `seed` (environment i from `env_seed(seed, i)`), or,
    /// without one, returns the current inputs unchanged. Returns `[n, dim]` policy inputs.
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        if let Some(seed) = seed {
            let n = self.envs.len();
            self.envs = buoy_sim::VecEnv::new(self.cfg.clone(), self.mode, n, seed, self.threads)
                .map_err(value_error)?;
            self.inputs = PolicyInputs::new(&self.cfg, n);
            self.write_acting();
        }
        matrix(py, self.acting.clone(), self.inputs.dim())
    }

    /// Steps all environments (the GIL released) with `actions`: `[n]` int64 for discrete
    /// actions, `[n, 2]` float32 or float64 for continuous ones. Returns `(obs, rewards, terminated,
    /// truncated, final_obs, raw_obs, fields)`: `obs` the inputs to act on next (a truncated
    /// environment's new s_0), `final_obs` every environment's post-step input (the one to
    /// bootstrap from), `raw_obs` `[n, 11]` f64, `fields` `[n, len(STEP_FIELDS)]`.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<VecEnvStep<'py>> {
        let n = self.envs.len();
        let wrong = |got: usize| value_error(SimError::WrongBatch { expected: n, got });
        match self.cfg.action_space {
            space @ ActionSpace::Discrete(_) => {
                let a: PyReadonlyArray1<'py, i64> = actions
                    .extract()
                    .map_err(|_| value_error("discrete actions are a 1-D int64 array"))?;
                let given = a.as_slice().map_err(value_error)?;
                if given.len() != n {
                    return Err(wrong(given.len()));
                }
                for (slot, &a) in self.actions.iter_mut().zip(given) {
                    *slot = check_action(space, a)?;
                }
            }
            ActionSpace::Continuous => {
                // float32 is Gymnasium's convention for a Box; each value widens exactly.
                let (shape, given): (Vec<usize>, Vec<f64>) =
                    if let Ok(a) = actions.extract::<PyReadonlyArray2<'py, f32>>() {
                        let v = a.as_slice().map_err(value_error)?;
                        (
                            a.shape().to_vec(),
                            v.iter().map(|&x| f64::from(x)).collect(),
                        )
                    } else if let Ok(a) = actions.extract::<PyReadonlyArray2<'py, f64>>() {
                        (
                            a.shape().to_vec(),
                            a.as_slice().map_err(value_error)?.to_vec(),
                        )
                    } else {
                        return Err(value_error(
                            "continuous actions are an [n, 2] float32 or float64 array",
                        ));
                    };
                if shape[1] != ACTION_DIM {
                    return Err(value_error(format!(
                        "continuous actions are [n, {ACTION_DIM}], got {shape:?}"
                    )));
                }
                if shape[0] != n {
                    return Err(wrong(shape[0]));
                }
                for (slot, row) in self.actions.iter_mut().zip(given.chunks_exact(ACTION_DIM)) {
                    *slot = check_command(row)?;
                }
            }
        }
        let out = py.detach(|| self.step_all()).map_err(value_error)?;
        let dim = self.inputs.dim();
        Ok((
            matrix(py, out.obs, dim)?,
            out.rewards.into_pyarray(py),
            out.terminated.into_pyarray(py),
            out.truncated.into_pyarray(py),
            matrix(py, out.final_obs, dim)?,
            matrix(py, out.raw_obs, OBS_DIM)?,
            matrix(py, out.fields, STEP_FIELDS.len())?,
        ))
    }
}

/// A scripted reference controller (`buoy_sim::controllers`): `greedy`, `mpc` (exhaustive
/// receding-horizon search over `horizon` steps), `random` (seeded), and for continuous
/// actions `mpc9`, `mpc17`, `mpc33` (finer grids) and `cem` (sampling MPC), acting on raw
/// observations in the action space of `config`.
#[pyclass(module = "buoy._native")]
struct Controller {
    /// A controller keeps state (the random one's stream); Python may share the object
    /// between threads.
    inner: Mutex<Box<dyn buoy_sim::controllers::Controller>>,
    name: String,
}

#[pymethods]
impl Controller {
    /// `Controller(kind, horizon=None, seed=0, config=None)`; `horizon` defaults to the
    /// planner's own (8 for `mpc`, 3 for the grids, 2 for `cem`).
    #[new]
    #[pyo3(signature = (kind, horizon=None, seed=0, config=None))]
    fn new(kind: &str, horizon: Option<usize>, seed: u64, config: Option<&str>) -> PyResult<Self> {
        let cfg = env_config(config)?;
        let kind: ControllerKind = kind.parse().map_err(value_error)?;
        let max = if kind == ControllerKind::Cem { 20 } else { 12 };
        let horizon = horizon.unwrap_or(kind.default_horizon());
        if kind.plans() && !(1..=max).contains(&horizon) {
            return Err(value_error(format!(
                "the {} horizon must be in 1..={max}, got {horizon}",
                kind.name()
            )));
        }
        let inner = kind.build(&cfg, seed, Some(horizon)).map_err(value_error)?;
        let name = if kind.plans() {
            format!("{}-h{horizon}", kind.name())
        } else {
            kind.name().to_string()
        };
        Ok(Self {
            inner: Mutex::new(inner),
            name,
        })
    }

    /// The controller's name (`greedy`, `random`, `mpc-h<H>`, `cem-h<H>`, …).
    #[getter]
    fn name(&self) -> &str {
        &self.name
    }

    /// The action for raw observation `obs` (11 finite values, `info["raw_obs"]`): an int, or
    /// an (x, y) tuple for continuous actions.
    fn act(&self, py: Python<'_>, obs: Vec<f64>) -> PyResult<Py<PyAny>> {
        let obs = raw_observation(&obs)?;
        let inner = &self.inner;
        let a = py
            .detach(|| {
                inner
                    .lock()
                    .map(|mut c| c.act(&obs))
                    .map_err(|_| "a controller panicked earlier".to_string())
            })
            .map_err(value_error)?;
        action_to_py(py, a)
    }
}

/// The seed environment `index` of a vector seeded with `seed` uses.
#[pyfunction]
fn env_seed(seed: u64, index: usize) -> u64 {
    buoy_sim::VecEnv::env_seed(seed, index)
}

/// The Python module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Env>()?;
    m.add_class::<VecEnv>()?;
    m.add_class::<Controller>()?;
    m.add_function(wrap_pyfunction!(env_seed, m)?)?;
    m.add("STEP_FIELDS", STEP_FIELDS.to_vec())?;
    m.add("NUM_ACTIONS", buoy_sim::action::PAPER.len())?;
    m.add("ACTION_DIM", ACTION_DIM)?;
    m.add("RAW_OBS_DIM", OBS_DIM)?;
    Ok(())
}
