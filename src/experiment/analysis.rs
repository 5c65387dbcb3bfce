//! Reads the experiment's run folders, computes every table, draws every figure and writes the
//! numbers behind them to `data/`.

use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;

use anyhow::Context;
use buoy_sim::controllers::{Controller, GreedyController, MpcController};
use buoy_sim::{Env, EnvConfig, Mode, Observation};
use buoy_winch::Scores;
use serde::{Deserialize, Serialize};

use super::{ENVS, PI1, PI2, Plan, run_dir, winch_dir};
use buoy_learner::saved::SavedPolicy;
use buoy_plot::{self as plot, BoxGroup, Series};
use buoy_winch::collab::CollabPath;

/// Mean and sample standard deviation over seeds.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Stat {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (0 for one value).
    pub sd: f64,
    /// Values.
    pub n: usize,
}

impl Stat {
    /// Of `xs` (non-finite values dropped).
    pub fn of(xs: &[f64]) -> Self {
        let v: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
        let n = v.len();
        if n == 0 {
            return Self {
                mean: f64::NAN,
                sd: f64::NAN,
                n,
            };
        }
        let mean = v.iter().sum::<f64>() / n as f64;
        let sd = if n > 1 {
            (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        } else {
            0.0
        };
        Self { mean, sd, n }
    }
}

/// One training run of the sweep.
#[derive(Clone, Debug, Serialize)]
pub struct RunRow {
    /// Training environment.
    pub env: String,
    /// Bonus weight.
    pub mu: f64,
    /// Seed.
    pub seed: u64,
    /// Mean episode Σ r_base over the first 10 % of the logged training windows.
    pub train_base_first10: f64,
    /// … over the last 10 %.
    pub train_base_last10: f64,
    /// Mean episode Σ r^B over the last 10 %.
    pub train_bonus_last10: f64,
    /// Mean episode Σ r_rope over the last 10 %.
    pub train_rope_last10: f64,
    /// Mean greedy-evaluation Σ r_base (seeded episodes of the training environment) over the
    /// last 30 % of the evaluations.
    pub eval_base_last30: f64,
    /// The best policy's path1 tracking error.
    pub path1: f64,
    /// The best policy's path2 tracking error.
    pub path2: f64,
    /// The last policy's path1 tracking error (no selection on the paths).
    pub final_path1: f64,
    /// The last policy's path2 tracking error.
    pub final_path2: f64,
    /// Environment steps trained.
    pub env_steps: u64,
    /// SAC updates.
    pub updates: u64,
    /// Wall time of the run.
    pub wall_s: f64,
}

/// One setting (env, μ) over its seeds.
#[derive(Clone, Debug, Serialize)]
pub struct SweepRow {
    /// Training environment.
    pub env: String,
    /// Bonus weight.
    pub mu: f64,
    /// See [`RunRow`].
    pub train_base_first10: Stat,
    /// See [`RunRow`].
    pub train_base_last10: Stat,
    /// See [`RunRow`].
    pub train_bonus_last10: Stat,
    /// See [`RunRow`].
    pub train_rope_last10: Stat,
    /// See [`RunRow`].
    pub eval_base_last30: Stat,
    /// See [`RunRow`].
    pub path1: Stat,
    /// See [`RunRow`].
    pub path2: Stat,
    /// See [`RunRow`].
    pub final_path1: Stat,
    /// See [`RunRow`].
    pub final_path2: Stat,
}

/// Interval statistics of one normalised reward component.
#[derive(Clone, Debug, Serialize)]
pub struct Component {
    /// r_base, r^B or r_rope.
    pub name: String,
    /// Interquartile range of the normalised values over the whole run (mean over seeds).
    pub iqr_whole: f64,
    /// … over the last 10 % of the run.
    pub iqr_last10: f64,
    /// Median of the normalised values over the whole run (mean over seeds).
    pub median_whole: f64,
    /// … over the first 10 % of the run.
    pub median_first10: f64,
    /// … over the last 10 %.
    pub median_last10: f64,
    /// Mean raw per-episode sum over the last 10 % (mean over seeds).
    pub raw_last10: f64,
}

/// The reward components of one policy's training runs.
#[derive(Clone, Debug, Serialize)]
pub struct Components {
    /// π₁ or π₂.
    pub policy: String,
    /// Training environment.
    pub env: String,
    /// Bonus weight.
    pub mu: f64,
    /// r_base, r^B, r_rope.
    pub parts: Vec<Component>,
}

/// Tracking errors of one controller on one path.
#[derive(Clone, Debug, Serialize)]
pub struct TrackingRow {
    /// path1 or path2.
    pub path: String,
    /// π₁, π₂, mpc or greedy.
    pub controller: String,
    /// Mean tracking error over the seeds' policies (one value for a scripted controller).
    pub error: Stat,
    /// Per seed.
    pub per_seed: Vec<f64>,
}

/// The distillation report as `buoy distill` writes it (the fields used here).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct DistillView {
    /// Epochs run.
    pub epochs: usize,
    /// The epoch kept.
    pub best_epoch: usize,
    /// (epoch, training loss, validation loss).
    pub curve: Vec<(usize, f64, f64)>,
    /// Training split.
    pub train: Scores,
    /// Validation split.
    pub val: Scores,
    /// Held-out paths.
    pub heldout: BTreeMap<String, Scores>,
    /// Training wall time.
    pub wall_s: f64,
}

/// The winch section.
#[derive(Clone, Debug, Serialize)]
pub struct Winch {
    /// Transitions in the dataset per source.
    pub rows: BTreeMap<String, u64>,
    /// The distillation.
    pub distill: DistillView,
    /// The collaborative run per path.
    pub collab: Vec<CollabPath>,
}

/// Everything the report states.
#[derive(Clone, Debug, Serialize)]
pub struct Results {
    /// Budget, seeds and the training config.
    pub plan: Plan,
    /// The training settings the report states.
    pub training: Training,
    /// Every training run.
    pub runs: Vec<RunRow>,
    /// Per setting.
    pub sweep: Vec<SweepRow>,
    /// π₁ and π₂'s reward components.
    pub components: Vec<Components>,
    /// Path tracking.
    pub tracking: Vec<TrackingRow>,
    /// The winch.
    pub winch: Winch,
    /// The paper's claims against this run.
    pub claims: Vec<super::report::Claim>,
    /// Figure files, relative to the output folder.
    pub figures: Vec<String>,
    /// Wall seconds of every stage (including those an earlier, interrupted invocation ran).
    pub stage_seconds: BTreeMap<String, f64>,
}

/// The training settings the report states (read from the plan's config).
#[derive(Clone, Debug, Serialize)]
pub struct Training {
    /// Bonus cap of the training reward (None: the paper's uncapped streak).
    pub bonus_cap: Option<u32>,
    /// Learning rate.
    pub lr: f64,
    /// Hidden layers.
    pub hidden: Vec<usize>,
    /// Updates per environment step.
    pub updates_per_step: f64,
    /// Evaluations every this many updates.
    pub eval_every: u64,
}

/// A run's `metrics.csv`: tag → (update, value) in order.
pub struct Metrics {
    tags: HashMap<String, Vec<(u64, f64)>>,
}

impl Metrics {
    /// Reads `path`.
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        Self::parse(&text).with_context(|| format!("{}", path.display()))
    }

    /// Parses `step,wall_s,tag,value` lines (the first is the header).
    pub fn parse(text: &str) -> anyhow::Result<Self> {
        let mut tags: HashMap<String, Vec<(u64, f64)>> = HashMap::new();
        for (i, line) in text.lines().enumerate().skip(1) {
            if line.trim().is_empty() {
                continue;
            }
            let mut f = line.split(',');
            let (Some(step), Some(_), Some(tag), Some(value)) =
                (f.next(), f.next(), f.next(), f.next())
            else {
                anyhow::bail!("line {}: expected step,wall_s,tag,value", i + 1);
            };
            let step: u64 = step
                .parse()
                .with_context(|| format!("line {}: step `{step}`", i + 1))?;
            let value: f64 = value
                .parse()
                .with_context(|| format!("line {}: value `{value}`", i + 1))?;
            tags.entry(tag.to_string()).or_default().push((step, value));
        }
        Ok(Self { tags })
    }

    /// The points of `tag` (empty when never logged).
    pub fn get(&self, tag: &str) -> &[(u64, f64)] {
        self.tags.get(tag).map_or(&[], Vec::as_slice)
    }

    /// Environment steps at update `u`, interpolated between the logged `progress/env_steps`.
    pub fn env_steps_at(&self, u: u64) -> f64 {
        let p = self.get("progress/env_steps");
        let Some(&(u_last, s_last)) = p.last() else {
            return u as f64;
        };
        let k = p.partition_point(|&(x, _)| x < u);
        if k == 0 {
            let (u0, s0) = p[0];
            return s0 * u as f64 / (u0.max(1) as f64);
        }
        if k >= p.len() {
            return s_last * u as f64 / (u_last.max(1) as f64);
        }
        let ((u0, s0), (u1, s1)) = (p[k - 1], p[k]);
        if u1 == u0 {
            return s1;
        }
        s0 + (s1 - s0) * (u - u0) as f64 / (u1 - u0) as f64
    }
}

use buoy_base::stats::mean;

/// The mean of the first (`tail = false`) or last `frac` of `pts`' values (at least one).
fn part_mean(pts: &[(u64, f64)], frac: f64, tail: bool) -> f64 {
    if pts.is_empty() {
        return f64::NAN;
    }
    let k = ((pts.len() as f64 * frac).ceil() as usize).clamp(1, pts.len());
    let v: Vec<f64> = if tail {
        pts[pts.len() - k..].iter().map(|p| p.1).collect()
    } else {
        pts[..k].iter().map(|p| p.1).collect()
    };
    mean(&v)
}

/// Quantile `q` of sorted `v` (linear between order statistics).
use buoy_base::stats::quantile_sorted as quantile;

/// Trailing moving average over `k` points.
pub fn smooth(pts: &[(f64, f64)], k: usize) -> Vec<(f64, f64)> {
    let k = k.max(1);
    (0..pts.len())
        .map(|i| {
            let lo = (i + 1).saturating_sub(k);
            let w = &pts[lo..=i];
            (
                pts[i].0,
                w.iter().map(|p| p.1).sum::<f64>() / w.len() as f64,
            )
        })
        .collect()
}

/// Min–max normalisation to [0, 1] (a flat series maps to 0.5).
pub fn normalise(v: &[f64]) -> Vec<f64> {
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let span = hi - lo;
    v.iter()
        .map(|x| if span > 1e-12 { (x - lo) / span } else { 0.5 })
        .collect()
}

/// Interquartile range and median of `v`.
fn iqr_median(v: &[f64]) -> (f64, f64) {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    s.sort_by(f64::total_cmp);
    (quantile(&s, 0.75) - quantile(&s, 0.25), quantile(&s, 0.5))
}

/// One seed's component statistics: IQR whole, IQR last 10 %, median whole, median last 10 %,
/// raw mean last 10 %, median first 10 %.
#[derive(Clone, Copy)]
struct Spread([f64; 6]);

/// Loaded training runs, keyed by (env, μ as text, seed).
struct Runs {
    metrics: BTreeMap<(String, String, u64), Metrics>,
}

fn key(env: &str, mu: f64, seed: u64) -> (String, String, u64) {
    (env.to_string(), mu.to_string(), seed)
}

fn read_json(path: &Path) -> anyhow::Result<serde_json::Value> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}", path.display()))
}

/// Seed-averaged curve of `tag` for (env, μ): (update, mean env steps, mean, sd) at the updates
/// every seed logged.
fn curve(runs: &Runs, plan: &Plan, env: &str, mu: f64, tag: &str) -> Vec<(u64, f64, f64, f64)> {
    let mut by_u: BTreeMap<u64, (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    let mut n = 0;
    for &seed in &plan.seeds {
        let Some(m) = runs.metrics.get(&key(env, mu, seed)) else {
            continue;
        };
        n += 1;
        for &(u, v) in m.get(tag) {
            let e = by_u.entry(u).or_default();
            e.0.push(m.env_steps_at(u));
            e.1.push(v);
        }
    }
    by_u.into_iter()
        .filter(|(_, (_, v))| v.len() == n)
        .map(|(u, (x, v))| {
            let s = Stat::of(&v);
            (u, mean(&x), s.mean, s.sd)
        })
        .collect()
}

fn fig(figures: &mut Vec<String>, name: &str) -> String {
    figures.push(format!("figures/{name}"));
    name.to_string()
}

/// Drives `mode` with `act`; the buoy's and robot's (x, y) per step and the tracking error.
fn drive(
    env_cfg: &Arc<EnvConfig>,
    mode: Mode,
    mut act: impl FnMut(&Observation, u32) -> anyhow::Result<u32>,
) -> anyhow::Result<(f64, Vec<[f64; 4]>)> {
    let mut env = Env::new(env_cfg.clone(), mode, 0)?;
    let mut obs = env.observation();
    let mut streak = 0;
    let mut trace = Vec::new();
    let mut err = 0.0;
    for _ in 0..env_cfg.horizon {
        let a = act(&obs, streak)?;
        let s = env.step(a)?;
        err += s.error();
        trace.push([s.buoy.p[0], s.buoy.p[1], s.robot.p[0], s.robot.p[1]]);
        obs = s.obs;
        streak = s.streak;
    }
    Ok((err / trace.len().max(1) as f64, trace))
}

fn policy_drive(p: &SavedPolicy, mode: Mode) -> anyhow::Result<(f64, Vec<[f64; 4]>)> {
    let mut buf = vec![0.0f32; p.env.policy_obs_dim()];
    drive(&p.env, mode, |obs, streak| {
        buoy_sim::env::write_policy_obs(&p.env, obs, streak, &mut buf);
        Ok(p.runner
            .greedy(&buf, 1)
            .map_err(|e| anyhow::anyhow!("policy: {e}"))?[0])
    })
}

fn write(path: &Path, text: &str) -> anyhow::Result<()> {
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// Computes the results, draws `figures/` and writes `data/` under `out`.
pub fn analyse(plan: &Plan, out: &Path) -> anyhow::Result<Results> {
    let cfg = plan.config()?;
    let figures_dir = out.join("figures");
    let data = out.join("data");
    std::fs::create_dir_all(&figures_dir)
        .and_then(|_| std::fs::create_dir_all(&data))
        .with_context(|| format!("cannot create {}", data.display()))?;
    let mut figures = Vec::new();

    // --- the runs -------------------------------------------------------------------------
    let mut runs = Runs {
        metrics: BTreeMap::new(),
    };
    let mut rows = Vec::new();
    for env in ENVS {
        for &mu in &plan.mus {
            for &seed in &plan.seeds {
                let dir = run_dir(out, env, mu, seed);
                let m = Metrics::read(&dir.join("metrics.csv"))?;
                let s = read_json(&dir.join("summary.json"))?;
                let f = |k: &str| s[k].as_f64().unwrap_or(f64::NAN);
                rows.push(RunRow {
                    env: env.into(),
                    mu,
                    seed,
                    train_base_first10: part_mean(m.get("train/return_base"), 0.1, false),
                    train_base_last10: part_mean(m.get("train/return_base"), 0.1, true),
                    train_bonus_last10: part_mean(m.get("train/return_bonus"), 0.1, true),
                    train_rope_last10: part_mean(m.get("train/return_rope"), 0.1, true),
                    eval_base_last30: part_mean(
                        m.get(&format!("eval/{env}_return_base")),
                        0.3,
                        true,
                    ),
                    path1: f("path1_error"),
                    path2: f("path2_error"),
                    final_path1: s["final_eval"]["path1_error"].as_f64().unwrap_or(f64::NAN),
                    final_path2: s["final_eval"]["path2_error"].as_f64().unwrap_or(f64::NAN),
                    env_steps: s["env_steps"].as_u64().unwrap_or(0),
                    updates: s["updates"].as_u64().unwrap_or(0),
                    wall_s: f("wall_s"),
                });
                runs.metrics.insert(key(env, mu, seed), m);
            }
        }
    }
    let mut sweep = Vec::new();
    for env in ENVS {
        for &mu in &plan.mus {
            let sel: Vec<&RunRow> = rows.iter().filter(|r| r.env == env && r.mu == mu).collect();
            let st =
                |f: fn(&RunRow) -> f64| Stat::of(&sel.iter().map(|r| f(r)).collect::<Vec<_>>());
            sweep.push(SweepRow {
                env: env.into(),
                mu,
                train_base_first10: st(|r| r.train_base_first10),
                train_base_last10: st(|r| r.train_base_last10),
                train_bonus_last10: st(|r| r.train_bonus_last10),
                train_rope_last10: st(|r| r.train_rope_last10),
                eval_base_last30: st(|r| r.eval_base_last30),
                path1: st(|r| r.path1),
                path2: st(|r| r.path2),
                final_path1: st(|r| r.final_path1),
                final_path2: st(|r| r.final_path2),
            });
        }
    }
    let mut csv = String::from(
        "env,mu,seed,train_base_first10,train_base_last10,train_bonus_last10,train_rope_last10,eval_base_last30,path1,path2,env_steps,updates,wall_s,final_path1,final_path2\n",
    );
    for r in &rows {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.env,
            r.mu,
            r.seed,
            r.train_base_first10,
            r.train_base_last10,
            r.train_bonus_last10,
            r.train_rope_last10,
            r.eval_base_last30,
            r.path1,
            r.path2,
            r.env_steps,
            r.updates,
            r.wall_s,
            r.final_path1,
            r.final_path2
        );
    }
    write(&data.join("sweep_runs.csv"), &csv)?;

    // --- Figs. 4–7: r_base against training for each μ ------------------------------------
    let mut csv = String::from("env,split,mu,update,env_steps,r_base_mean,r_base_sd,seeds\n");
    for env in ENVS {
        for (split, smooth_k) in [("train", 5), ("eval", 1)] {
            let tag = if split == "train" {
                "train/return_base".to_string()
            } else {
                format!("eval/{env}_return_base")
            };
            let mut series = Vec::new();
            for &mu in &plan.mus {
                let c = curve(&runs, plan, env, mu, &tag);
                for &(u, x, m, sd) in &c {
                    let _ = writeln!(
                        csv,
                        "{env},{split},{mu},{u},{x},{m},{sd},{}",
                        plan.seeds.len()
                    );
                }
                let pts: Vec<(f64, f64)> = c.iter().map(|p| (p.1, p.2)).collect();
                series.push(Series::new(format!("μ = {mu}"), smooth(&pts, smooth_k)));
            }
            let name = fig(&mut figures, &format!("sweep_{env}_{split}.png"));
            let what = if split == "train" {
                "training episodes, moving average of 5 logs"
            } else {
                "greedy evaluation on seeded episodes"
            };
            plot::lines(
                &figures_dir.join(name),
                &format!("{}: Σ r_base per episode ({what})", env.to_uppercase()),
                "environment steps",
                "Σ r_base (mean over seeds)",
                &series,
            )?;
        }
    }
    write(&data.join("sweep_curves.csv"), &csv)?;

    // --- Figs. 8–11: reward components of π₁ and π₂ ---------------------------------------
    let names = ["r_base", "r^B", "r_rope"];
    let tags = [
        "train/return_base",
        "train/return_bonus",
        "train/return_rope",
    ];
    let mut components = Vec::new();
    let mut csv = String::from(
        "policy,seed,update,env_steps,r_base,r_bonus,r_rope,r_base_norm,r_bonus_norm,r_rope_norm\n",
    );
    for (policy, file, (env, mu)) in [("π₁", "pi1", PI1), ("π₂", "pi2", PI2)] {
        let mut per_part: Vec<Vec<Spread>> = vec![Vec::new(); 3];
        let mut first: Option<(Vec<f64>, Vec<Vec<f64>>)> = None;
        for &seed in &plan.seeds {
            let m = &runs.metrics[&key(env, mu, seed)];
            let raw: Vec<&[(u64, f64)]> = tags.iter().map(|t| m.get(t)).collect();
            let n = raw.iter().map(|r| r.len()).min().unwrap_or(0);
            if n == 0 {
                continue;
            }
            let norm: Vec<Vec<f64>> = raw
                .iter()
                .map(|r| normalise(&r[..n].iter().map(|p| p.1).collect::<Vec<_>>()))
                .collect();
            let x: Vec<f64> = raw[0][..n].iter().map(|p| m.env_steps_at(p.0)).collect();
            for i in 0..n {
                let _ = writeln!(
                    csv,
                    "{policy},{seed},{},{},{},{},{},{},{},{}",
                    raw[0][i].0,
                    x[i],
                    raw[0][i].1,
                    raw[1][i].1,
                    raw[2][i].1,
                    norm[0][i],
                    norm[1][i],
                    norm[2][i]
                );
            }
            let k = ((n as f64 * 0.1).ceil() as usize).clamp(1, n);
            let tail = n - k;
            for j in 0..3 {
                let (iw, mw) = iqr_median(&norm[j]);
                let (il, ml) = iqr_median(&norm[j][tail..]);
                let (_, mf) = iqr_median(&norm[j][..k]);
                let raw_last = mean(&raw[j][tail..n].iter().map(|p| p.1).collect::<Vec<_>>());
                per_part[j].push(Spread([iw, il, mw, ml, raw_last, mf]));
            }
            if first.is_none() {
                first = Some((x, norm));
            }
        }
        let parts = (0..3)
            .map(|j| {
                let col = |k: usize| mean(&per_part[j].iter().map(|t| t.0[k]).collect::<Vec<_>>());
                Component {
                    name: names[j].into(),
                    iqr_whole: col(0),
                    iqr_last10: col(1),
                    median_whole: col(2),
                    median_first10: col(5),
                    median_last10: col(3),
                    raw_last10: col(4),
                }
            })
            .collect();
        components.push(Components {
            policy: policy.into(),
            env: env.into(),
            mu,
            parts,
        });
        let (x, norm) = first.unwrap_or_default();
        let series: Vec<Series> = (0..norm.len())
            .map(|j| {
                let pts: Vec<(f64, f64)> = x.iter().copied().zip(norm[j].iter().copied()).collect();
                Series::new(names[j], smooth(&pts, 5))
            })
            .collect();
        let name = fig(&mut figures, &format!("components_{file}.png"));
        plot::lines(
            &figures_dir.join(name),
            &format!(
                "{policy} ({}, μ = {mu}, seed {}): reward parts normalised to [0, 1]",
                env.to_uppercase(),
                plan.seeds[0]
            ),
            "environment steps",
            "normalised Σ per episode (moving average of 5)",
            &series,
        )?;
        let groups: Vec<BoxGroup> = (0..names.len())
            .map(|j| {
                let v = norm.get(j).map_or(&[][..], Vec::as_slice);
                let tail = v.len() - ((v.len() as f64 * 0.1).ceil() as usize).min(v.len());
                BoxGroup {
                    label: names[j].into(),
                    sets: vec![v.to_vec(), v[tail..].to_vec()],
                }
            })
            .collect();
        let name = fig(&mut figures, &format!("components_box_{file}.png"));
        plot::boxes(
            &figures_dir.join(name),
            &format!("{policy}: interval diagram of the normalised reward parts"),
            "normalised Σ per episode",
            &["whole run", "last 10 %"],
            &groups,
        )?;
    }
    write(&data.join("components.csv"), &csv)?;

    // --- Figs. 12–13: tracking --------------------------------------------------------------
    let env_cfg = Arc::new(cfg.env.clone());
    let mut tracking = Vec::new();
    let mut csv = String::from("path,controller,seed,t,buoy_x,buoy_y,robot_x,robot_y\n");
    // Each seed's π₁ and π₂, loaded once for both paths.
    let mut policies = BTreeMap::new();
    for (policy, (env, mu)) in [("π₁", PI1), ("π₂", PI2)] {
        for &seed in &plan.seeds {
            policies.insert(
                (policy, seed),
                SavedPolicy::load(&run_dir(out, env, mu, seed))?,
            );
        }
    }
    for mode in [Mode::Path1, Mode::Path2] {
        let path = mode.name();
        let mut shown: Vec<(String, Vec<[f64; 4]>)> = Vec::new();
        for policy in ["π₁", "π₂"] {
            let mut errs = Vec::new();
            for &seed in &plan.seeds {
                let (e, trace) = policy_drive(&policies[&(policy, seed)], mode)?;
                errs.push(e);
                for (t, r) in trace.iter().enumerate() {
                    let _ = writeln!(
                        csv,
                        "{path},{policy},{seed},{},{},{},{},{}",
                        t + 1,
                        r[0],
                        r[1],
                        r[2],
                        r[3]
                    );
                }
                if seed == plan.seeds[0] {
                    shown.push((format!("{policy} buoy"), trace));
                }
            }
            tracking.push(TrackingRow {
                path: path.into(),
                controller: policy.into(),
                error: Stat::of(&errs),
                per_seed: errs,
            });
        }
        let scripted: [(&str, Box<dyn Controller>); 2] = [
            ("mpc", Box::new(MpcController::new(&env_cfg, 8))),
            ("greedy", Box::new(GreedyController::new(&env_cfg))),
        ];
        for (name, mut c) in scripted {
            let (e, trace) = drive(&env_cfg, mode, |obs, _| Ok(c.act(obs)))?;
            for (t, r) in trace.iter().enumerate() {
                let _ = writeln!(
                    csv,
                    "{path},{name},0,{},{},{},{},{}",
                    t + 1,
                    r[0],
                    r[1],
                    r[2],
                    r[3]
                );
            }
            if name == "mpc" {
                shown.push(("MPC buoy".into(), trace));
            }
            tracking.push(TrackingRow {
                path: path.into(),
                controller: name.into(),
                error: Stat::of(&[e]),
                per_seed: vec![e],
            });
        }
        for (axis, off) in [("x", 0usize), ("y", 1usize)] {
            let Some((_, robot)) = shown.first() else {
                continue;
            };
            let over = |tr: &[[f64; 4]], j: usize| -> Vec<(f64, f64)> {
                tr.iter()
                    .enumerate()
                    .map(|(t, r)| ((t + 1) as f64, r[j]))
                    .collect()
            };
            let mut series = vec![Series::new("robot", over(robot, 2 + off))];
            for (label, tr) in &shown {
                series.push(Series::new(label.clone(), over(tr, off)));
            }
            let name = fig(&mut figures, &format!("tracking_{path}_{axis}.png"));
            plot::lines(
                &figures_dir.join(name),
                &format!("{path}: {axis} of the robot and of the buoy under each controller"),
                "step",
                axis,
                &series,
            )?;
        }
    }
    write(&data.join("tracking.csv"), &csv)?;

    // --- 5.2: the winch ---------------------------------------------------------------------
    let w = winch_dir(out);
    let ds = read_json(&w.join("dataset").join("dataset.json"))?;
    let rows_by_source: BTreeMap<String, u64> = ds["sources"]
        .as_object()
        .into_iter()
        .flatten()
        .map(|(k, v)| (k.clone(), v["rows"].as_u64().unwrap_or(0)))
        .collect();
    let distill: DistillView =
        serde_json::from_value(read_json(&w.join("model").join("report.json"))?)
            .context("winch/model/report.json")?;
    let collab_v = read_json(&w.join("collab.json"))?;
    let collab: Vec<CollabPath> =
        serde_json::from_value(collab_v["collaborative"]["paths"].clone())
            .context("winch/collab.json: collaborative.paths")?;
    let name = fig(&mut figures, "winch_loss.png");
    buoy_winch::collab::draw_loss(&distill.curve, &figures_dir.join(name))?;
    for path in ["path1", "path2"] {
        for kind in ["tracking", "lengths"] {
            let f = format!("winch/{path}_{kind}.png");
            if figures_dir.join(&f).is_file() {
                figures.push(format!("figures/{f}"));
            }
        }
    }
    let mut csv = String::from("epoch,train_loss,val_loss\n");
    for (e, t, v) in &distill.curve {
        let _ = writeln!(csv, "{e},{t},{v}");
    }
    write(&data.join("winch_loss.csv"), &csv)?;

    let training = Training {
        bonus_cap: cfg.env.bonus_cap,
        lr: cfg.sac.lr,
        hidden: cfg.sac.hidden.clone(),
        updates_per_step: cfg.train.updates_per_step,
        eval_every: cfg.learner.eval_every,
    };
    let mut results = Results {
        plan: plan.clone(),
        training,
        runs: rows,
        sweep,
        components,
        tracking,
        winch: Winch {
            rows: rows_by_source,
            distill,
            collab,
        },
        claims: Vec::new(),
        figures,
        stage_seconds: BTreeMap::new(),
    };
    results.claims = super::report::claims(&results);
    Ok(results)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_map_updates_to_env_steps_and_average_the_requested_part() {
        let m = Metrics::parse(
            "step,wall_s,tag,value\n\
             100,1.0,progress/env_steps,3000\n\
             100,1.0,train/return_base,-10\n\
             200,2.0,progress/env_steps,5000\n\
             200,2.0,train/return_base,-6\n\
             250,2.5,eval/env1_return_base,-4\n",
        )
        .expect("parse");
        assert_eq!(m.env_steps_at(100), 3000.0);
        assert_eq!(m.env_steps_at(150), 4000.0);
        assert_eq!(
            m.env_steps_at(250),
            6250.0,
            "past the last log: proportional"
        );
        assert_eq!(m.env_steps_at(50), 1500.0);
        assert_eq!(part_mean(m.get("train/return_base"), 0.1, true), -6.0);
        assert_eq!(part_mean(m.get("train/return_base"), 0.1, false), -10.0);
        assert_eq!(part_mean(m.get("train/return_base"), 1.0, true), -8.0);
        assert!(part_mean(m.get("missing"), 0.1, true).is_nan());
        assert!(Metrics::parse("h\n1,2,tag\n").is_err());
        assert!(Metrics::parse("h\nx,2,tag,1\n").is_err());
    }

    #[test]
    fn normalising_smoothing_and_spread() {
        assert_eq!(normalise(&[2.0, 4.0, 3.0]), vec![0.0, 1.0, 0.5]);
        assert_eq!(normalise(&[1.0, 1.0]), vec![0.5, 0.5]);
        let s = smooth(&[(0.0, 1.0), (1.0, 3.0), (2.0, 5.0)], 2);
        assert_eq!(s, vec![(0.0, 1.0), (1.0, 2.0), (2.0, 4.0)]);
        let (iqr, med) = iqr_median(&[0.0, 1.0, 2.0, 3.0, 4.0]);
        assert_eq!((iqr, med), (2.0, 2.0));
        let st = Stat::of(&[1.0, 3.0, f64::NAN]);
        assert_eq!((st.mean, st.n), (2.0, 2));
        assert!((st.sd - 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(Stat::of(&[5.0]).sd, 0.0);
    }
}
