//! Reads the experiment's run folders, computes every table, draws every figure and writes the
//! numbers behind them to `data/`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;

use buoy_base::stats::{mean, quantile_sorted as quantile};
use buoy_learner::metrics::MetricsCsv as Metrics;
use buoy_learner::saved::SavedPolicy;
use buoy_plot::{self as plot, BoxGroup, Series};
use buoy_sim::controllers::ControllerKind;
use buoy_sim::{
    Acting, Action, Agent, EnvConfig, EpisodeRunner, Mode, Observation, Transition, VecEnv,
};
use buoy_winch::collab::CollabPath;

use super::plan::{ENVS, PI1, PI2, Plan, continuous_run_dir, run_dir, winch_dir};
use super::results::*;
use crate::ExperimentError;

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

fn read_json(path: &Path) -> Result<serde_json::Value, ExperimentError> {
    let text = std::fs::read_to_string(path).map_err(crate::io(path))?;
    serde_json::from_str(&text).map_err(|e| bad_file(path, e))
}

fn bad_file(path: &Path, problem: impl std::fmt::Display) -> ExperimentError {
    ExperimentError::BadFile {
        path: path.to_path_buf(),
        problem: problem.to_string(),
    }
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

/// A controller driving one environment, keeping the buoy's and robot's (x, y) per step.
struct Driver<F> {
    act: F,
    trace: Vec<[f64; 4]>,
    error_sum: f64,
}

impl<F> Agent for Driver<F>
where
    F: FnMut(&[f32], &Observation) -> Result<Action, ExperimentError>,
{
    type Error = ExperimentError;

    fn act(&mut self, acting: &Acting<'_>, actions: &mut Vec<Action>) -> Result<(), Self::Error> {
        actions.push((self.act)(acting.obs, &acting.raw[0].0)?);
        Ok(())
    }

    fn observe(&mut self, _env: usize, t: &Transition<'_>) -> Result<(), Self::Error> {
        let s = t.step;
        self.error_sum += s.error();
        self.trace
            .push([s.buoy.p[0], s.buoy.p[1], s.robot.p[0], s.robot.p[1]]);
        Ok(())
    }
}

/// Drives `mode` with `act(policy input, observation)`; the tracking error and the buoy's and
/// robot's (x, y) per step.
fn drive(
    env_cfg: &Arc<EnvConfig>,
    mode: Mode,
    act: impl FnMut(&[f32], &Observation) -> Result<Action, ExperimentError>,
) -> Result<(f64, Vec<[f64; 4]>), ExperimentError> {
    let envs = VecEnv::with_seeds(env_cfg.clone(), &[(mode, 0)], 1)?;
    let mut d = Driver {
        act,
        trace: Vec::new(),
        error_sum: 0.0,
    };
    EpisodeRunner::new(envs).run(&mut d, env_cfg.horizon)?;
    Ok((d.error_sum / d.trace.len().max(1) as f64, d.trace))
}

fn policy_drive(p: &SavedPolicy, mode: Mode) -> Result<(f64, Vec<[f64; 4]>), ExperimentError> {
    drive(&p.env, mode, |obs, _| Ok(p.runner.greedy(obs, 1)?[0]))
}

fn write(path: &Path, text: &str) -> Result<(), ExperimentError> {
    crate::write(path, text.as_bytes())
}

/// Reads every run's metrics and summary.
fn load_runs(plan: &Plan, out: &Path) -> Result<(Vec<RunRow>, Runs), ExperimentError> {
    let mut runs = Runs {
        metrics: BTreeMap::new(),
    };
    let mut rows = Vec::new();
    for env in ENVS {
        for &mu in &plan.mus {
            for &seed in &plan.seeds {
                let dir = run_dir(out, env, mu, seed);
                let m = Metrics::read(&dir.join("metrics.csv"))?;
                let s = buoy_config::TrainSummary::read(&dir.join("summary.json"))
                    .map_err(buoy_config::ConfigError::from)?;
                let selected = s.selected.ok_or_else(|| ExperimentError::BadFile {
                    path: dir.join("summary.json"),
                    problem: "no evaluation: the run has no selected policy".into(),
                })?;
                let last = s.final_eval.unwrap_or(selected);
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
                    path1: selected.path1_error,
                    path2: selected.path2_error,
                    final_path1: last.path1_error,
                    final_path2: last.path2_error,
                    env_steps: s.env_steps,
                    updates: s.updates,
                    wall_s: s.wall_s,
                });
                runs.metrics.insert(key(env, mu, seed), m);
            }
        }
    }
    Ok((rows, runs))
}

/// Per setting, the mean ± sd over seeds; every run's row to `data/sweep_runs.csv`.
fn sweep_table(
    plan: &Plan,
    rows: &[RunRow],
    data: &Path,
) -> Result<Vec<SweepRow>, ExperimentError> {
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
    for r in rows {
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

    Ok(sweep)
}

/// Figs. 4–7: r_base against training for each μ; the curves to `data/sweep_curves.csv`.
fn sweep_figures(
    plan: &Plan,
    runs: &Runs,
    figures_dir: &Path,
    data: &Path,
    figures: &mut Vec<String>,
) -> Result<(), ExperimentError> {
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
                let c = curve(runs, plan, env, mu, &tag);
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
            let name = fig(figures, &format!("sweep_{env}_{split}.png"));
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

    Ok(())
}

/// One policy's reward-part figures: the normalised parts against training (Fig. 8) and
/// their box plots, whole run against the last 10 % (Figs. 9–11).
fn component_figures(
    (policy, file, env, mu, seed0): (&str, &str, &str, f64, u64),
    x: &[f64],
    norm: &[Vec<f64>],
    figures_dir: &Path,
    figures: &mut Vec<String>,
) -> Result<(), ExperimentError> {
    let names = ["r_base", "r^B", "r_rope"];
    let series: Vec<Series> = (0..norm.len())
        .map(|j| {
            let pts: Vec<(f64, f64)> = x.iter().copied().zip(norm[j].iter().copied()).collect();
            Series::new(names[j], smooth(&pts, 5))
        })
        .collect();
    let name = fig(figures, &format!("components_{file}.png"));
    plot::lines(
        &figures_dir.join(name),
        &format!(
            "{policy} ({}, μ = {mu}, seed {}): reward parts normalised to [0, 1]",
            env.to_uppercase(),
            seed0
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
    let name = fig(figures, &format!("components_box_{file}.png"));
    plot::boxes(
        &figures_dir.join(name),
        &format!("{policy}: interval diagram of the normalised reward parts"),
        "normalised Σ per episode",
        &["whole run", "last 10 %"],
        &groups,
    )?;
    Ok(())
}

/// Figs. 8–11: the reward components of π₁ and π₂; to `data/components.csv`.
fn components(
    plan: &Plan,
    runs: &Runs,
    figures_dir: &Path,
    data: &Path,
    figures: &mut Vec<String>,
) -> Result<Vec<Components>, ExperimentError> {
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
        let seed0 = plan.seeds[0];
        component_figures(
            (policy, file, env, mu, seed0),
            &x,
            &norm,
            figures_dir,
            figures,
        )?;
    }
    write(&data.join("components.csv"), &csv)?;

    Ok(components)
}

/// Each seed's π₁, π₂ and continuous π₂, loaded once for both paths.
fn tracked_policies(
    plan: &Plan,
    out: &Path,
) -> Result<BTreeMap<(&'static str, u64), SavedPolicy>, ExperimentError> {
    let mut policies = BTreeMap::new();
    for &seed in &plan.seeds {
        for (policy, dir) in [
            ("π₁", run_dir(out, PI1.0, PI1.1, seed)),
            ("π₂", run_dir(out, PI2.0, PI2.1, seed)),
            ("continuous π₂", continuous_run_dir(out, seed)),
        ] {
            policies.insert((policy, seed), SavedPolicy::load(&dir)?);
        }
    }
    Ok(policies)
}

/// The scripted controllers beside the policies in Figs. 12–13 and their table.
pub(crate) const SCRIPTED: [ControllerKind; 3] = [
    ControllerKind::Mpc,
    ControllerKind::Greedy,
    ControllerKind::Cem,
];

/// Figs. 12–13: π₁, π₂, the continuous π₂, MPC, greedy and CEM over the disc on path1 and
/// path2; to `data/tracking.csv`.
fn tracking(
    plan: &Plan,
    out: &Path,
    env: &EnvConfig,
    figures_dir: &Path,
    data: &Path,
    figures: &mut Vec<String>,
) -> Result<Vec<TrackingRow>, ExperimentError> {
    let mut tracking = Vec::new();
    let mut csv = String::from("path,controller,seed,t,buoy_x,buoy_y,robot_x,robot_y\n");
    let policies = tracked_policies(plan, out)?;
    for mode in [Mode::Path1, Mode::Path2] {
        let path = mode.name();
        let mut shown: Vec<(String, Vec<[f64; 4]>)> = Vec::new();
        for policy in ["π₁", "π₂", "continuous π₂"] {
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
        // The scripted controllers each in the action space they act in (CEM over the disc).
        for kind in SCRIPTED {
            let cfg = Arc::new(kind.config(env));
            let mut c = kind.build(&cfg, 1, None)?;
            let name = kind.name();
            let (e, trace) = drive(&cfg, mode, |_, obs| Ok(c.act(obs)))?;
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
            let name = fig(figures, &format!("tracking_{path}_{axis}.png"));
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

    Ok(tracking)
}

/// Section 5.2: the winch stages' dataset, distillation and collaborative run; the loss
/// figure (Fig. 14) and `data/winch_loss.csv`.
fn winch(
    out: &Path,
    figures_dir: &Path,
    data: &Path,
    figures: &mut Vec<String>,
) -> Result<Winch, ExperimentError> {
    let w = winch_dir(out);
    let ds = read_json(&w.join("dataset").join("dataset.json"))?;
    let rows_by_source: BTreeMap<String, u64> = ds["sources"]
        .as_object()
        .into_iter()
        .flatten()
        .map(|(k, v)| (k.clone(), v["rows"].as_u64().unwrap_or(0)))
        .collect();
    let report_json = w.join("model").join("report.json");
    let distill: DistillView =
        serde_json::from_value(read_json(&report_json)?).map_err(|e| bad_file(&report_json, e))?;
    let collab_paths = |file: &str| -> Result<Vec<CollabPath>, ExperimentError> {
        let path = w.join(file);
        let v = read_json(&path)?;
        serde_json::from_value(v["collaborative"]["paths"].clone())
            .map_err(|e| bad_file(&path, format!("collaborative.paths: {e}")))
    };
    let collab = collab_paths("collab.json")?;
    let collab_current = collab_paths("collab-current.json")?;
    let name = fig(figures, "winch_loss.png");
    buoy_winch::distill::draw_loss(&distill.curve, &figures_dir.join(name))?;
    for dir in ["winch", "winch-current"] {
        for path in ["path1", "path2"] {
            for kind in ["tracking", "lengths", "tension", "payout"] {
                let f = format!("{dir}/{path}_{kind}.png");
                if figures_dir.join(&f).is_file() {
                    figures.push(format!("figures/{f}"));
                }
            }
        }
    }
    let mut csv = String::from("epoch,train_loss,val_loss\n");
    for (e, t, v) in &distill.curve {
        let _ = writeln!(csv, "{e},{t},{v}");
    }
    write(&data.join("winch_loss.csv"), &csv)?;

    Ok(Winch {
        rows: rows_by_source,
        distill,
        collab,
        current_speed: super::plan::CLOSED_LOOP_CURRENT,
        collab_current,
    })
}

/// Computes the results, draws `figures/` and writes `data/` under `out`.
pub fn analyse(plan: &Plan, out: &Path) -> Result<Results, ExperimentError> {
    let cfg = plan.config()?;
    let figures_dir = out.join("figures");
    let data = out.join("data");
    std::fs::create_dir_all(&figures_dir)
        .and_then(|_| std::fs::create_dir_all(&data))
        .map_err(crate::io(&data))?;
    let mut figures = Vec::new();
    let (rows, runs) = load_runs(plan, out)?;
    let sweep = sweep_table(plan, &rows, &data)?;
    sweep_figures(plan, &runs, &figures_dir, &data, &mut figures)?;
    let components = components(plan, &runs, &figures_dir, &data, &mut figures)?;
    let tracking = tracking(plan, out, &cfg.env, &figures_dir, &data, &mut figures)?;
    let winch = winch(out, &figures_dir, &data, &mut figures)?;
    let training = Training {
        bonus_cap: cfg.env.bonus_cap,
        lr: cfg.sac.lr,
        hidden: cfg.sac.hidden.clone(),
        updates_per_step: cfg.train.updates_per_step,
        eval_every: cfg.learner.eval_every,
    };
    let results = Results {
        plan: plan.clone(),
        training,
        runs: rows,
        sweep,
        components,
        tracking,
        winch,
        claims: Vec::new(),
        figures,
        stage_seconds: BTreeMap::new(),
    };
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
