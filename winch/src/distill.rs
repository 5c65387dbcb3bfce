//! A distillation from start to end: the episodes split into training and validation,
//! standardisation fitted on the training rows, epochs of AdamW with early stopping on the
//! validation loss, the best weights saved, and every split and held-out path scored.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use buoy_artifacts::metrics::{Gauges, ScalarLog};
use buoy_dataset::{
    COMMAND_DIM, L_DIM, Rollouts, Standardizer, TOKEN_DIM, U_DIM, Windows, split_episodes,
};
use buoy_plot::{self as plot, Series};
use serde::{Deserialize, Serialize};

use crate::config::DistillConfig;
use crate::model::WinchModel;
use crate::train::{Batch, Scores, WinchTrainer, batch_into, mean_loss, score};
use crate::{WinchError, io};

/// Where a distillation is.
#[derive(Clone, Copy, Debug)]
pub struct Progress {
    /// Current epoch (from 1).
    pub epoch: usize,
    /// Training windows done in this epoch.
    pub windows: usize,
    /// Training windows per epoch.
    pub windows_per_epoch: usize,
    /// Mean training loss of this epoch so far.
    pub train_loss: f64,
    /// The epoch's validation loss, once it has ended.
    pub val_loss: Option<f64>,
}

/// The outcome of a distillation, as `report.json` holds it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct DistillReport {
    /// Epochs run.
    pub epochs: usize,
    /// The epoch whose weights were kept (best validation loss).
    pub best_epoch: usize,
    /// (epoch, mean training loss, validation loss) per epoch.
    pub curve: Vec<(usize, f64, f64)>,
    /// Scores on the training split.
    pub train: Scores,
    /// Scores on the validation split.
    pub val: Scores,
    /// Scores on each held-out source (the unfamiliar paths).
    pub heldout: HashMap<String, Scores>,
    /// Training wall time.
    pub wall_s: f64,
    /// Training windows per second.
    pub windows_per_s: f64,
    /// The saved model.
    pub model_path: PathBuf,
}

impl std::fmt::Display for DistillReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut row = |name: &str, s: &Scores| {
            writeln!(
                f,
                "{name:<10} raw MSE {:.3e} (persistence {:.3e}, linear {:.3e})   std. Δl MSE {:.4} (persistence {:.4}, linear {:.4})",
                s.raw_mse,
                s.persistence_raw_mse,
                s.linear_raw_mse,
                s.dl_mse,
                s.persistence_dl_mse,
                s.linear_dl_mse
            )
        };
        row("train", &self.train)?;
        row("validation", &self.val)?;
        let mut names: Vec<_> = self.heldout.keys().collect();
        names.sort();
        for n in &names {
            row(n, &self.heldout[*n])?;
        }
        // Steps ahead: the standardised change of l_{t+k} − l_t, model / linear / persistence.
        for (name, sc) in [("validation", &self.val)]
            .into_iter()
            .chain(names.iter().map(|n| (n.as_str(), &self.heldout[*n])))
        {
            if sc.ahead.len() > 1 {
                let cells: Vec<String> = sc
                    .ahead
                    .iter()
                    .map(|a| {
                        format!(
                            "k={} {:.3}/{:.3}/{:.3}",
                            a.k, a.dl_mse, a.linear_dl_mse, a.persistence_dl_mse
                        )
                    })
                    .collect();
                writeln!(
                    f,
                    "{name:<10} ahead (model/linear/persistence): {}",
                    cells.join("  ")
                )?;
            }
        }
        write!(
            f,
            "best epoch {} of {}, {:.0} windows/s, model {}",
            self.best_epoch,
            self.epochs,
            self.windows_per_s,
            self.model_path.display()
        )
    }
}

/// The standardisation of the tokens and of the length changes l_{t+k} − l_t for every step
/// ahead k = 1 … `horizon` (three statistics each), fitted on the training episodes' rows only
/// (a change is taken within an episode, never across two).
fn fit_standardizers(
    data: &Rollouts,
    train_eps: &[usize],
    horizon: usize,
) -> (Standardizer, Standardizer) {
    let eps = data.episodes();
    let train_rows: Vec<usize> = train_eps
        .iter()
        .flat_map(|&e| eps[e].0..eps[e].0 + eps[e].1)
        .collect();
    let toks: Vec<[f32; TOKEN_DIM]> = train_rows.iter().map(|&r| data.token(r)).collect();
    let tokens = Standardizer::fit(TOKEN_DIM, toks.iter().map(|t| &t[..]));
    let mut delta = Standardizer {
        mean: Vec::with_capacity(L_DIM * horizon),
        std: Vec::with_capacity(L_DIM * horizon),
    };
    for k in 1..=horizon {
        let deltas: Vec<[f32; L_DIM]> = train_rows
            .iter()
            .filter(|&&r| r + k < data.rows() && data.episode[r + k] == data.episode[r])
            .map(|&r| {
                let (a, b) = (data.lengths(r), data.lengths(r + k));
                std::array::from_fn(|j| b[j] - a[j])
            })
            .collect();
        let s = Standardizer::fit(L_DIM, deltas.iter().map(|d| &d[..]));
        delta.mean.extend(s.mean);
        delta.std.extend(s.std);
    }
    (tokens, delta)
}

/// Trains on `train_sets` (their episodes split into training and validation), scores on
/// `heldout`, writes `out/model.safetensors`, `out/report.json`, `out/metrics.csv`, event
/// files and `out/plots/loss.png`, and reports [`Progress`] every 100 steps and after every
/// epoch.
pub fn distill(
    cfg: &DistillConfig,
    train_sets: &[Rollouts],
    heldout: &[Rollouts],
    out: &Path,
    progress: &mut dyn FnMut(Progress),
) -> Result<DistillReport, WinchError> {
    cfg.validate()?;
    let data = merge(train_sets)?;
    let n_eps = data.episodes().len();
    let (train_eps, val_eps) = split_episodes(n_eps, cfg.val_fraction, cfg.seed);
    let mut train_w = Windows::new(&data, &train_eps, cfg.tau);
    let val_w = Windows::new(&data, &val_eps, cfg.tau);
    if train_w.windows.is_empty() {
        return Err(WinchError::NoTrainingData);
    }
    let (tokens, delta) = fit_standardizers(&data, &train_eps, cfg.horizon);
    let mut m = WinchModel::fresh(&cfg.network(), tokens, delta, cfg.tau, cfg.seed)?;
    m.residual = cfg.residual;
    let mut trainer = WinchTrainer::new(m, cfg.lr, cfg.weight_decay)?.with_threads(cfg.threads)?;
    std::fs::create_dir_all(out).map_err(io(out))?;
    let mut log = ScalarLog::open(out, Arc::new(Gauges::default())).map_err(io(out))?;
    let start = Instant::now();
    let (mut best, mut best_epoch, mut best_bytes) = (f64::INFINITY, 0, trainer.model.to_bytes()?);
    let mut curve = Vec::new();
    let mut trained = 0usize;
    let mut step = 0u64;
    for epoch in 1..=cfg.max_epochs {
        train_w.shuffle(cfg.seed.wrapping_add(epoch as u64));
        let take = cfg
            .windows_per_epoch
            .unwrap_or(usize::MAX)
            .min(train_w.windows.len());
        let (mut sum, mut n) = (0.0, 0usize);
        let mut b = Batch::default();
        for chunk in train_w.windows[..take].chunks(cfg.batch_size) {
            batch_into(&data, chunk, &trainer.model, &mut b);
            let l = trainer.step(&b)?;
            sum += f64::from(l);
            n += 1;
            step += 1;
            trained += chunk.len();
            if n % 100 == 0 {
                progress(Progress {
                    epoch,
                    windows: n * cfg.batch_size,
                    windows_per_epoch: take,
                    train_loss: sum / n as f64,
                    val_loss: None,
                });
            }
        }
        let train_loss = sum / n.max(1) as f64;
        let vl = if val_w.windows.is_empty() {
            train_loss
        } else {
            mean_loss(&data, &val_w.windows, &mut trainer.model)?
        };
        curve.push((epoch, train_loss, vl));
        let wall = start.elapsed().as_secs_f64();
        log.write(
            step,
            wall,
            &[("distill/train_loss", train_loss), ("distill/val_loss", vl)],
        )
        .map_err(io(out))?;
        let _ = log.flush();
        progress(Progress {
            epoch,
            windows: take,
            windows_per_epoch: take,
            train_loss,
            val_loss: Some(vl),
        });
        if vl < best {
            best = vl;
            best_epoch = epoch;
            best_bytes = trainer.model.to_bytes()?;
        } else if epoch - best_epoch >= cfg.patience {
            break;
        }
    }
    let wall_s = start.elapsed().as_secs_f64();
    let mut m = WinchModel::from_bytes(&best_bytes)?;
    let model_path = out.join("model.safetensors");
    buoy_base::durable::write_file(&model_path, &best_bytes)?;
    let mut report = DistillReport {
        epochs: curve.len(),
        best_epoch,
        curve,
        train: score(&data, &Windows::new(&data, &train_eps, cfg.tau), &mut m)?,
        val: score(&data, &val_w, &mut m)?,
        heldout: HashMap::new(),
        wall_s,
        windows_per_s: trained as f64 / wall_s.max(1e-9),
        model_path,
    };
    for h in heldout {
        let all: Vec<usize> = (0..h.episodes().len()).collect();
        report.heldout.insert(
            h.meta.source.clone(),
            score(h, &Windows::new(h, &all, cfg.tau), &mut m)?,
        );
    }
    buoy_base::durable::write_file(
        &out.join("report.json"),
        &serde_json::to_vec_pretty(&report)?,
    )?;
    let plots = out.join("plots");
    std::fs::create_dir_all(&plots).map_err(io(&plots))?;
    draw_loss(&report.curve, &plots.join("loss.png"))?;
    Ok(report)
}

/// The training sets (`env1`, `env2`) and held-out paths (`path1`, `path2`) of a
/// `buoy collect` folder, as many as it has; at least one training set is required.
pub fn read_dataset(dir: &Path) -> Result<(Vec<Rollouts>, Vec<Rollouts>), WinchError> {
    let read = |names: [&str; 2]| -> Result<Vec<Rollouts>, WinchError> {
        let mut sets = Vec::new();
        for name in names {
            let p = dir.join(format!("{name}.safetensors"));
            if p.exists() {
                sets.push(Rollouts::read(&p)?);
            }
        }
        Ok(sets)
    };
    let train = read(["env1", "env2"])?;
    if train.is_empty() {
        return Err(WinchError::NoTrainingFiles {
            dir: dir.to_path_buf(),
        });
    }
    Ok((train, read(["path1", "path2"])?))
}

/// The default output folder: `winch/` beside the dataset folder.
pub fn default_out(dataset: &Path) -> PathBuf {
    dataset
        .parent()
        .map_or_else(|| PathBuf::from("winch"), |p| p.join("winch"))
}

/// Concatenates rollouts, renumbering episodes so they stay distinct.
fn merge(sets: &[Rollouts]) -> Result<Rollouts, WinchError> {
    let first = sets.first().ok_or(WinchError::NoTrainingData)?;
    let mut all = Rollouts::new(first.meta.clone());
    let mut base = 0i32;
    for s in sets {
        let n_eps = s.episodes().len() as i32;
        let eps = s.episodes();
        for (k, &(start, len)) in eps.iter().enumerate() {
            for r in start..start + len {
                all.u.extend_from_slice(&s.u[r * U_DIM..(r + 1) * U_DIM]);
                all.l.extend_from_slice(&s.l[r * L_DIM..(r + 1) * L_DIM]);
                all.action.push(s.action[r]);
                all.command
                    .extend_from_slice(&s.command[r * COMMAND_DIM..(r + 1) * COMMAND_DIM]);
                all.episode.push(base + k as i32);
                all.step.push(s.step[r]);
            }
        }
        base += n_eps;
    }
    all.validate()?;
    Ok(all)
}

/// Draws the distillation's training and validation loss per epoch (the paper's Fig. 14).
pub fn draw_loss(curve: &[(usize, f64, f64)], path: &Path) -> Result<(), WinchError> {
    let pts = |k: usize| -> Vec<(f64, f64)> {
        curve
            .iter()
            .map(|c| (c.0 as f64, if k == 0 { c.1 } else { c.2 }))
            .collect()
    };
    Ok(plot::lines(
        path,
        "winch transformer: loss (standardised Δl MSE)",
        "epoch",
        "loss",
        &[
            Series::new("training", pts(0)),
            Series::new("validation", pts(1)),
        ],
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use buoy_dataset::Meta;
    use buoy_model::WinchConfig;

    /// Episodes whose lengths follow l_{t+1} = l_t + 0.05·u_0(t): predictable from the token,
    /// invisible to persistence.
    fn synthetic(episodes: usize, source: &str) -> Rollouts {
        let mut r = Rollouts::new(Meta {
            source: source.into(),
            env_config: String::new(),
            policy_checkpoint: String::new(),
            policy_version: 1,
            seed: 0,
        });
        for e in 0..episodes {
            let mut l = [1.0f64, 2.0, 3.0];
            for t in 0..20 {
                let drive = ((e * 7 + t * 3) as f64 * 0.7).sin();
                let u: [f64; 12] =
                    std::array::from_fn(|i| if i == 0 { drive } else { 0.1 * i as f64 });
                let a = (t > 0).then_some((buoy_sim::Action::Discrete(1), [0.0, 1.0]));
                r.push(&u, &l, a, e as i32, t as i32);
                for v in &mut l {
                    *v += 0.05 * drive;
                }
            }
        }
        r
    }

    #[test]
    fn distillation_learns_what_persistence_cannot_and_saves_a_loadable_model() {
        let out = std::env::temp_dir().join(format!("buoy-distill-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        let cfg = DistillConfig {
            tau: 8,
            batch_size: 16,
            lr: 3e-3,
            max_epochs: 25,
            patience: 25,
            model: WinchConfig {
                max_len: 8,
                ..WinchConfig::default()
            },
            ..DistillConfig::default()
        };
        let report = distill(
            &cfg,
            &[synthetic(30, "env2")],
            &[synthetic(2, "path1")],
            &out,
            &mut |_| {},
        )
        .expect("distill");
        let first = report.curve[0].1;
        let last = report.curve.last().map_or(f64::NAN, |c| c.1);
        assert!(last < first * 0.5, "training loss {first} -> {last}");
        let held = &report.heldout["path1"];
        assert!(held.dl_mse < 0.5 * held.persistence_dl_mse, "{held:?}");
        assert!(held.raw_mse < held.persistence_raw_mse, "{held:?}");
        // The saved model reloads and predicts what the report scored.
        let mut m = WinchModel::from_bytes(&std::fs::read(&report.model_path).expect("read"))
            .expect("load");
        let data = synthetic(1, "x");
        let hist: Vec<[f32; TOKEN_DIM]> = (0..5).map(|r| data.token(r)).collect();
        let next = m.predict_next(&hist).expect("predict");
        let truth = data.lengths(5);
        for j in 0..L_DIM {
            assert!((next[j] - truth[j]).abs() < 0.05, "{next:?} vs {truth:?}");
        }
        assert!(out.join("metrics.csv").is_file());
        // report.json is read back as the report (collab draws its loss curve from it).
        let text = std::fs::read_to_string(out.join("report.json")).expect("report.json");
        let back: DistillReport = serde_json::from_str(&text).expect("a DistillReport");
        assert_eq!(back.curve.len(), back.epochs);
        let _ = std::fs::remove_dir_all(&out);
    }
}
