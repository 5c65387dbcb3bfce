//! The soak (`buoy soak`): the processes of `buoy cluster local` (replay shards, a learner,
//! actors), every link between them through a [`crate::proxy::Link`], under a nemesis that
//! draws overlapping faults from a seed for a set time: SIGKILL and restart of any role (the
//! learner's newest checkpoint sometimes corrupted first), SIGSTOP then SIGCONT, and a link
//! slowed, dropping or cut, and the learner's checkpoint disk filled (a [`crate::tmpfs`]
//! where this machine allows one). A monitor polls every role throughout and checks the invariants:
//! policy versions never go back, env steps and updates go back only across a learner's
//! resume, no process's memory keeps growing, every fault is healed within its bound and the
//! run trains on afterwards. Faults, readings and the report go to `<dir>/soak/`.
//!
//! Every loop is bounded in count and time: a fault holds for at most 4 s, its recovery is
//! waited for at most [`RECOVERY_LIMIT`], and the whole soak ends by itself, stopping every
//! process it started.

use std::collections::{BTreeMap, HashSet};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use nix::sys::signal::Signal;
use rand_core::{RngCore, SeedableRng};
use serde::Serialize;

use crate::local::{LocalOptions, Proc, spawn};
use crate::probe::{learner_status, replay_info};
use crate::proxy::{Link, LinkMode};
use crate::tmpfs::Tmpfs;
use crate::{ClusterError, io};

/// The longest a fault's recovery is waited for; longer is a violation.
pub const RECOVERY_LIMIT: Duration = Duration::from_secs(30);

/// What to run.
#[derive(Clone, Debug)]
pub struct SoakOptions {
    /// The `buoy` binary.
    pub exe: PathBuf,
    /// Settings for every process (merged over the default preset); the soak adds its own
    /// checkpoint cadence ([`soak_config`]).
    pub config: Option<PathBuf>,
    /// Run folder: `learner/`, `replay-K/`, `logs/`, `soak/`.
    pub dir: PathBuf,
    /// The nemesis's seed: the same seed draws the same faults at the same offsets.
    pub seed: u64,
    /// How long faults are drawn.
    pub duration: Duration,
    /// Actor processes.
    pub actors: usize,
    /// Replay shards.
    pub shards: usize,
    /// Mean time between two faults' starts (they overlap when a fault outlasts it).
    pub mean_gap: Duration,
    /// How long the run trains on without faults at the end, before the last checks.
    pub settle: Duration,
    /// How long a process may take to print its ready line.
    pub ready_timeout: Duration,
    /// The learner's checkpoint disk, MiB: a tmpfs the nemesis fills (`fill` faults); 0 leaves
    /// the checkpoints on the run folder's disk and the fills out.
    pub disk_mib: u64,
    /// Ends the soak early (SIGINT, SIGTERM): no new fault, the ones in flight healed, every
    /// process stopped in order, the report written for what ran.
    pub stop: buoy_net::stop::Stop,
}

/// A process of the soak.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub enum Role {
    /// Replay shard k.
    Replay(usize),
    /// The learner.
    Learner,
    /// Actor k.
    Actor(usize),
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Replay(k) => write!(f, "replay-{k}"),
            Self::Learner => write!(f, "learner"),
            Self::Actor(k) => write!(f, "actor-{k}"),
        }
    }
}

/// The kinds of fault the nemesis draws.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// SIGKILL, then a restart on the same address (the learner resumes, a shard restores).
    Kill,
    /// The learner's newest checkpoint corrupted, then a kill and restart.
    CorruptCheckpoint,
    /// SIGSTOP, then SIGCONT.
    Stop,
    /// A link holding each chunk 50–300 ms.
    Slow,
    /// A link forwarding nothing.
    Drop,
    /// A link closing every connection.
    Cut,
    /// The learner's checkpoint disk filled, then emptied.
    Fill,
}

impl FaultKind {
    const ALL: [Self; 7] = [
        Self::Kill,
        Self::CorruptCheckpoint,
        Self::Stop,
        Self::Slow,
        Self::Drop,
        Self::Cut,
        Self::Fill,
    ];

    fn name(self) -> &'static str {
        match self {
            Self::Kill => "kill",
            Self::CorruptCheckpoint => "corrupt-checkpoint",
            Self::Stop => "stop",
            Self::Slow => "slow",
            Self::Drop => "drop",
            Self::Cut => "cut",
            Self::Fill => "fill",
        }
    }
}

/// One injected fault, as logged to `soak/faults.jsonl`.
#[derive(Clone, Debug, Serialize)]
pub struct Fault {
    /// Its number, in order of injection.
    pub n: usize,
    /// What it was.
    pub kind: FaultKind,
    /// Where: a process (`learner`, `replay-1`, …) or a link (`actors→replay-0`, …).
    pub target: String,
    /// Seconds from the soak's start to the injection.
    pub at_s: f64,
    /// How long it held, s.
    pub held_s: f64,
    /// From the heal (SIGCONT, the restart, the link passing again) to the target's first
    /// progress, s; none: no progress within [`RECOVERY_LIMIT`].
    pub recovered_s: Option<f64>,
    /// A killed shard: items it had acknowledged (its `inserted_total` just before the kill)
    /// that the restarted shard does not count, a lower bound of what the kill lost.
    pub lost_items: Option<u64>,
    /// A killed shard: what the restored shard itself reports lost (`lost_at_restore`, from
    /// its accepted-items mark: exact).
    pub reported_lost_items: Option<u64>,
    /// A killed learner: updates done before the kill that its resume does again (its
    /// `updates` just before the kill less its first after the restart, a lower bound).
    pub updates_redone: Option<u64>,
    /// A killed learner: what the restarted learner itself reports redone (the growth of its
    /// `updates_redone`, from its updates mark: exact).
    pub reported_updates_redone: Option<u64>,
}

/// One broken invariant.
#[derive(Clone, Debug, Serialize)]
pub struct Violation {
    /// Seconds from the soak's start.
    pub at_s: f64,
    /// What broke.
    pub what: String,
}

/// A process's resident memory over the soak.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Memory {
    /// The largest reading in the soak's first third, bytes.
    pub first_third_max: u64,
    /// The largest reading in its last third, bytes.
    pub last_third_max: u64,
    /// The largest reading of all, bytes.
    pub max: u64,
}

/// Recovery times of one fault kind.
#[derive(Clone, Debug, Serialize)]
pub struct Recovery {
    /// Faults of the kind.
    pub faults: usize,
    /// Median recovery, s.
    pub p50_s: f64,
    /// 99th percentile, s.
    pub p99_s: f64,
    /// The longest, s.
    pub max_s: f64,
}

/// What a soak found (`soak/report.json`).
#[derive(Clone, Debug, Serialize)]
pub struct SoakReport {
    /// The nemesis's seed.
    pub seed: u64,
    /// Seconds of faults.
    pub duration_s: f64,
    /// Every fault, in order.
    pub faults: Vec<Fault>,
    /// Faults per kind.
    pub counts: BTreeMap<String, usize>,
    /// Recovery per kind.
    pub recovery: BTreeMap<String, Recovery>,
    /// Every broken invariant (none is the pass).
    pub violations: Vec<Violation>,
    /// Resident memory per process.
    pub memory: BTreeMap<String, Memory>,
    /// The loss account: acknowledged items lost with killed shards (a lower bound; see
    /// [`Fault::lost_items`]) and updates redone after the learner's resumes.
    pub lost_items: u64,
    /// What the killed shards themselves reported lost at their restores (exact).
    pub reported_lost_items: u64,
    /// See [`SoakReport::lost_items`].
    pub updates_redone: u64,
    /// What the restarted learners themselves reported redone (exact).
    pub reported_updates_redone: u64,
    /// The learner's counters at the end.
    pub final_updates: u64,
    /// See [`SoakReport::final_updates`].
    pub final_env_steps: u64,
    /// See [`SoakReport::final_updates`].
    pub final_policy_version: u64,
    /// Updates done in the settling time after the last fault.
    pub settle_updates: u64,
    /// The learner's latest path errors at the end (path1, path2), when it has evaluated.
    pub final_path_errors: Option<(f64, f64)>,
    /// What every link carried.
    pub links: BTreeMap<String, crate::proxy::LinkCounts>,
    /// Why no `fill` was drawn, when none was (no tmpfs: not root, or `disk_mib` 0).
    pub fill_skipped: Option<String>,
    /// Ended early by [`SoakOptions::stop`] (SIGINT, SIGTERM): what ran is reported.
    pub interrupted: bool,
}

impl SoakReport {
    /// Whether it ran to its end and every invariant held.
    pub fn passed(&self) -> bool {
        self.violations.is_empty() && !self.interrupted
    }
}

/// The soak's settings file: `base` (the user's, or the default preset) with checkpoints
/// often enough that a kill loses seconds, not minutes. The learner's budget stays unbounded
/// (`learner.max_env_steps`), so the soak ends the run.
pub fn soak_config(base: Option<&Path>) -> Result<String, ClusterError> {
    let mut cfg = buoy_config::Config::load_over(buoy_config::Preset::Default.config(), base)
        .map_err(|e| ClusterError::Task {
            what: "soak settings",
            reason: buoy_base::Chain(&e).to_string(),
        })?;
    cfg.learner.checkpoint_every = cfg.learner.checkpoint_every.min(500);
    cfg.replay.checkpoint_every_s = cfg.replay.checkpoint_every_s.min(2);
    Ok(cfg.to_toml())
}

/// A small seeded generator (PCG), drawn from by the nemesis alone.
struct Draw(rand_pcg::Pcg64Mcg);

impl Draw {
    fn unit(&mut self) -> f64 {
        (self.0.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn below(&mut self, n: usize) -> usize {
        (self.unit() * n as f64).min(n as f64 - 1.0) as usize
    }
    fn between(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
}

/// One process slot: its role, its latest incarnation, and how to start it again.
struct Member {
    role: Role,
    proc: Option<Proc>,
    /// How it is started: the learner's program is `nsenter` into the disk's namespace.
    opts: LocalOptions,
    args: Vec<String>,
    /// Starts and restarts.
    starts: u64,
}

/// Everything the nemesis, the monitor and the report share.
struct World {
    opts: LocalOptions,
    started: Instant,
    members: Vec<Mutex<Member>>,
    links: Vec<(String, Link, Vec<Probe>)>,
    learner_url: String,
    shard_urls: Vec<String>,
    /// The learner's checkpoint disk, when it is a tmpfs.
    disk: Option<Tmpfs>,
    /// The learner's `checkpoints/` as the soak sees it (through the disk's namespace).
    checkpoints: PathBuf,
    /// Why there are no `fill` faults, when there are none.
    fill_skipped: Option<String>,
    /// [`SoakOptions::stop`].
    stop: buoy_net::stop::Stop,
    /// Bumped at every learner restart: counters may go back across one.
    learner_starts: AtomicU64,
    busy: Mutex<HashSet<String>>,
    violations: Mutex<Vec<Violation>>,
    faults_log: Mutex<std::fs::File>,
    rt: tokio::runtime::Handle,
    done: AtomicBool,
}

impl World {
    fn now_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    fn violate(&self, what: String) {
        tracing::warn!(%what, "soak invariant broken");
        if let Ok(mut v) = self.violations.lock() {
            v.push(Violation {
                at_s: self.now_s(),
                what,
            });
        }
    }

    fn member(&self, role: Role) -> &Mutex<Member> {
        self.members
            .iter()
            .find(|m| m.lock().map(|m| m.role == role).unwrap_or(false))
            .expect("every role has a member")
    }

    fn signal(&self, role: Role, sig: Signal) {
        if let Ok(mut m) = self.member(role).lock()
            && let Some(p) = m.proc.as_mut()
        {
            p.signal(sig);
        }
    }

    /// Kills `role` (SIGKILL) and waits for its exit.
    fn kill(&self, role: Role) {
        if let Ok(mut m) = self.member(role).lock()
            && let Some(mut p) = m.proc.take()
        {
            p.signal(Signal::SIGKILL);
            let _ = p.child.wait();
        }
    }

    /// Starts `role` again with its arguments (a server on its old port), retrying a few times
    /// while the port is still held.
    fn restart(&self, role: Role) -> Result<(), ClusterError> {
        let mut m = self.member(role).lock().map_err(|_| ClusterError::Task {
            what: "soak",
            reason: "member lock poisoned".into(),
        })?;
        // Counted before the new learner can answer: a reading of its counters is then never
        // taken for the old learner's (`Watch::check`).
        if role == Role::Learner {
            self.learner_starts.fetch_add(1, Ordering::SeqCst);
        }
        let mut last = None;
        for _ in 0..5 {
            match spawn(&m.opts, &role.to_string(), &m.args) {
                Ok(p) => {
                    m.proc = Some(p);
                    m.starts += 1;
                    return Ok(());
                }
                Err(e) => {
                    last = Some(e);
                    std::thread::sleep(Duration::from_millis(500));
                }
            }
        }
        Err(last.expect("five tries"))
    }

    fn status(&self) -> Option<buoy_proto::wire::LearnerStatus> {
        self.rt
            .block_on(learner_status(
                &self.learner_url,
                None,
                Duration::from_secs(1),
            ))
            .ok()
    }

    fn info(&self, shard: usize) -> Option<buoy_proto::wire::InfoResponse> {
        self.rt
            .block_on(replay_info(
                &self.shard_urls[shard],
                None,
                Duration::from_secs(1),
            ))
            .ok()
    }

    /// A number that grows while `probe`'s target does its work: a shard's inserts, or its
    /// samples, the learner's updates, an actor's steps as the learner counts them.
    fn progress(&self, probe: &Probe) -> Option<u64> {
        match probe {
            Probe::Sampled(k) => self.info(*k).map(|i| i.sampled_total),
            Probe::Of(Role::Replay(k)) => self.info(*k).map(|i| i.inserted_total),
            Probe::Of(Role::Learner) => self.status().map(|s| s.updates),
            Probe::Checkpointed => newest_checkpoint(&self.checkpoints),
            Probe::Of(Role::Actor(k)) => self.status().and_then(|s| {
                s.actors
                    .iter()
                    .find(|a| a.actor_id == *k as u64)
                    .map(|a| a.env_steps)
            }),
        }
    }

    /// Seconds from now until every role in `targets` has made progress (each from its first
    /// reading on, or from its reading after a restart set it back), or none within
    /// [`RECOVERY_LIMIT`].
    fn recovery(&self, targets: &[Probe]) -> Option<f64> {
        let t0 = Instant::now();
        let mut base: Vec<Option<u64>> = vec![None; targets.len()];
        let mut moved = vec![false; targets.len()];
        while t0.elapsed() < RECOVERY_LIMIT {
            for (i, r) in targets.iter().enumerate() {
                if moved[i] {
                    continue;
                }
                if let Some(v) = self.progress(r) {
                    match base[i] {
                        None => base[i] = Some(v),
                        Some(b) if v > b => moved[i] = true,
                        // The counter went back: the process that keeps it restarted meanwhile
                        // (another fault's restart of the learner or the shard), and its count
                        // starts again (the learner's per-actor steps from 0, a shard's
                        // inserts from its checkpoint). Progress counts from the new value.
                        Some(b) if v < b => base[i] = Some(v),
                        Some(_) => {}
                    }
                }
            }
            if moved.iter().all(|m| *m) {
                return Some(t0.elapsed().as_secs_f64());
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        None
    }

    fn log_fault(&self, f: &Fault) {
        if let Ok(mut file) = self.faults_log.lock() {
            let _ = writeln!(file, "{}", serde_json::to_string(f).unwrap_or_default());
        }
        tracing::info!(n = f.n, kind = f.kind.name(), target = %f.target, at_s = f.at_s, held_s = f.held_s, recovered_s = ?f.recovered_s, "soak fault healed");
    }
}

/// The learner's finished checkpoints in `ckpts`, oldest first.
fn checkpoints(ckpts: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(ckpts) else {
        return Vec::new();
    };
    let mut all: Vec<PathBuf> = entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| {
            p.is_dir()
                && p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("update-") && !n.ends_with(".tmp"))
        })
        .collect();
    all.sort();
    all
}

/// The update count of the newest finished checkpoint in `ckpts`.
fn newest_checkpoint(ckpts: &Path) -> Option<u64> {
    checkpoints(ckpts)
        .last()?
        .file_name()?
        .to_str()?
        .strip_prefix("update-")?
        .parse()
        .ok()
}

/// Corrupts the newest checkpoint in `ckpts` (its manifest cut short); false when there is
/// none.
fn corrupt_newest_checkpoint(ckpts: &Path) -> bool {
    let Some(dir) = checkpoints(ckpts).pop() else {
        return false;
    };
    let manifest = dir.join("manifest.json");
    std::fs::write(&manifest, b"{\"truncated").is_ok()
}

/// Injects `kind` on `target` (a role, or a link's index), holds it `hold`, heals it, and
/// measures the recovery.
fn inject(world: &World, n: usize, kind: FaultKind, target: Target, hold: Duration) -> Fault {
    let at_s = world.now_s();
    let t0 = Instant::now();
    let (mut lost_items, mut updates_redone, mut reported_lost) = (None, None, None);
    let mut reported_redone = None;
    let (name, waits_for): (String, Vec<Probe>) = match target {
        Target::Role(role) => (role.to_string(), vec![Probe::Of(role)]),
        Target::Link(i) => (world.links[i].0.clone(), world.links[i].2.clone()),
        Target::Disk => (DISK.to_string(), vec![Probe::Checkpointed]),
    };
    let mut recovered_s = None;
    match (kind, target) {
        (FaultKind::Kill | FaultKind::CorruptCheckpoint, Target::Role(role)) => {
            let cost = kill_and_restart(world, kind, role, hold, &waits_for);
            (lost_items, reported_lost) = (cost.lost_items, cost.reported_lost);
            (updates_redone, reported_redone) = (cost.updates_redone, cost.reported_redone);
            recovered_s = cost.recovered_s;
        }
        (FaultKind::Stop, Target::Role(role)) => {
            world.signal(role, Signal::SIGSTOP);
            std::thread::sleep(hold);
            world.signal(role, Signal::SIGCONT);
            recovered_s = world.recovery(&waits_for);
        }
        (FaultKind::Slow | FaultKind::Drop | FaultKind::Cut, Target::Link(i)) => {
            let link = &world.links[i].1;
            link.set(match kind {
                FaultKind::Slow => LinkMode::Slow(Duration::from_millis(
                    50 + (hold.as_millis() as u64 * 7919) % 250,
                )),
                FaultKind::Drop => LinkMode::Drop,
                _ => LinkMode::Cut,
            });
            std::thread::sleep(hold);
            link.set(LinkMode::Pass);
            recovered_s = world.recovery(&waits_for);
        }
        (FaultKind::Fill, Target::Disk) => {
            if let Some(disk) = &world.disk {
                if let Err(e) = disk.fill() {
                    tracing::warn!(error = %e, "the soak could not fill the learner's disk");
                }
                std::thread::sleep(hold);
                if let Err(e) = disk.heal() {
                    world.violate(format!("the learner's disk could not be emptied: {e}"));
                }
                recovered_s = world.recovery(&waits_for);
            }
        }
        _ => {}
    }
    let held_s = (t0.elapsed().as_secs_f64() - recovered_s.unwrap_or(0.0)).max(0.0);
    if recovered_s.is_none() && !world.done.load(Ordering::SeqCst) {
        world.violate(format!(
            "{} of {name} (fault {n}): no progress within {} s of the heal",
            kind.name(),
            RECOVERY_LIMIT.as_secs()
        ));
    }
    Fault {
        n,
        kind,
        target: name,
        at_s,
        held_s,
        recovered_s,
        lost_items,
        reported_lost_items: reported_lost,
        updates_redone,
        reported_updates_redone: reported_redone,
    }
}

/// What a kill cost: the items or updates it lost, as seen and as reported, and the recovery.
#[derive(Default)]
struct Cost {
    lost_items: Option<u64>,
    reported_lost: Option<u64>,
    updates_redone: Option<u64>,
    reported_redone: Option<u64>,
    recovered_s: Option<f64>,
}

/// Kills `role` (the learner's newest checkpoint corrupted first for `CorruptCheckpoint`),
/// restarts it after `hold`, and checks the loss it reports against the loss seen.
fn kill_and_restart(
    world: &World,
    kind: FaultKind,
    role: Role,
    hold: Duration,
    waits_for: &[Probe],
) -> Cost {
    let mut cost = Cost::default();
    let learner_before = (role == Role::Learner).then(|| world.status()).flatten();
    let before = match role {
        Role::Replay(k) => world.info(k).map(|i| i.inserted_total),
        Role::Learner => learner_before.as_ref().map(|s| s.updates),
        Role::Actor(_) => None,
    };
    world.kill(role);
    if kind == FaultKind::CorruptCheckpoint {
        corrupt_newest_checkpoint(&world.checkpoints);
    }
    std::thread::sleep(hold);
    match world.restart(role) {
        Ok(()) => {
            let after = match role {
                Role::Replay(k) => world.info(k).map(|i| i.inserted_total),
                Role::Learner => world.status().map(|s| s.updates),
                Role::Actor(_) => None,
            };
            let lost = before.zip(after).map(|(b, a)| b.saturating_sub(a));
            match role {
                Role::Replay(k) => {
                    cost.lost_items = lost;
                    // The shard's own count is exact; the soak's, read before the
                    // kill, can only be lower.
                    cost.reported_lost = world.info(k).map(|i| i.lost_at_restore);
                    if let (Some(seen), Some(said)) = (lost, cost.reported_lost)
                        && said < seen
                    {
                        world.violate(format!(
                            "{role} reports {said} items lost at its restore, {seen} were seen lost"
                        ));
                    }
                }
                Role::Learner => {
                    cost.updates_redone = lost;
                    // The learner's own count grows by exactly what it redoes; the
                    // soak's, read before the kill, can only be lower.
                    cost.reported_redone = learner_before
                        .zip(world.status())
                        .map(|(b, a)| a.updates_redone.saturating_sub(b.updates_redone));
                    if let (Some(seen), Some(said)) = (lost, cost.reported_redone)
                        && said < seen
                    {
                        world.violate(format!(
                            "the learner reports {said} updates redone at its restart, {seen} were seen redone"
                        ));
                    }
                }
                Role::Actor(_) => {}
            }
            cost.recovered_s = world.recovery(waits_for);
        }
        Err(e) => world.violate(format!("{role} did not restart: {}", buoy_base::Chain(&e))),
    }
    cost
}

/// What shows that a fault's target works again: a role's own progress, or a shard's samples
/// (the learner → shard link: the learner trains on from the other shards meanwhile, so its
/// updates would not tell).
#[derive(Clone, Copy, Debug)]
enum Probe {
    Of(Role),
    Sampled(usize),
    /// The learner's newest checkpoint (after a full disk: one written again).
    Checkpointed,
}

/// The `fill` faults' target, as the report names it.
const DISK: &str = "learner-checkpoints";

/// Where a fault lands.
#[derive(Clone, Copy, Debug)]
enum Target {
    Role(Role),
    Link(usize),
    /// The learner's checkpoint disk.
    Disk,
}

/// The monitor's readings of the learner, checked against the invariants as they come.
#[derive(Default)]
struct Watch {
    version: u64,
    updates: u64,
    env_steps: u64,
    learner_starts: u64,
    memory: BTreeMap<Role, Vec<(f64, u64)>>,
    path_errors: Option<(f64, f64)>,
}

impl Watch {
    fn check(&mut self, world: &World) {
        // The learner's starts before and after the reading: a restart between them (the new
        // learner counted before it answers) leaves unknown whose counters were read.
        let starts = world.learner_starts.load(Ordering::SeqCst);
        let status = world.status();
        let same_learner = world.learner_starts.load(Ordering::SeqCst) == starts;
        if let Some(s) = status.filter(|_| same_learner) {
            if s.policy_version < self.version {
                world.violate(format!(
                    "policy version went back: {} → {}",
                    self.version, s.policy_version
                ));
            }
            // Counters restart from a checkpoint only when the learner itself did.
            if starts == self.learner_starts {
                if s.updates < self.updates {
                    world.violate(format!(
                        "updates went back: {} → {}",
                        self.updates, s.updates
                    ));
                }
                if s.env_steps < self.env_steps {
                    world.violate(format!(
                        "env steps went back: {} → {}",
                        self.env_steps, s.env_steps
                    ));
                }
            }
            self.version = self.version.max(s.policy_version);
            (self.updates, self.env_steps, self.learner_starts) = (s.updates, s.env_steps, starts);
            let (p1, p2) = (s.last_path1_error, s.last_path2_error);
            if p1.is_finite() && p2.is_finite() && p1 > 0.0 && p2 > 0.0 {
                self.path_errors = Some((p1, p2));
            }
        }
        let t = world.now_s();
        for m in &world.members {
            let Ok(m) = m.lock() else { continue };
            if let Some(rss) = m
                .proc
                .as_ref()
                .and_then(|p| buoy_base::procfs::rss(p.child.id()))
            {
                self.memory.entry(m.role).or_default().push((t, rss.0));
            }
        }
    }
}

/// Runs the soak to its end and writes `soak/report.json`, `soak/faults.jsonl` and
/// `soak/report.md`; `progress` hears (seconds done, faults so far) every second.
pub fn run(
    opts: &SoakOptions,
    progress: &mut dyn FnMut(u64, usize),
) -> Result<SoakReport, ClusterError> {
    // Absolute, because the learner runs inside the disk's namespace, where the working
    // folder is the namespace's root.
    let dir = std::path::absolute(&opts.dir).map_err(io(&opts.dir))?;
    let soak_dir = dir.join("soak");
    std::fs::create_dir_all(&soak_dir).map_err(io(&soak_dir))?;
    let cfg_path = soak_dir.join("soak.toml");
    std::fs::write(&cfg_path, soak_config(opts.config.as_deref())?).map_err(io(&cfg_path))?;
    let local = LocalOptions {
        exe: opts.exe.clone(),
        config: Some(cfg_path),
        dir: dir.clone(),
        actors: opts.actors,
        replay_shards: opts.shards,
        learner_args: Vec::new(),
        actor_args: Vec::new(),
        ready_timeout: opts.ready_timeout,
        // The soak reads its processes' info lines (a restore, a resume): they log at info.
        log_filter: Some("info".into()),
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .map_err(io(Path::new("tokio runtime")))?;
    // The learner's checkpoints on a disk the nemesis can fill, held a little past the soak.
    let checkpoints = dir.join("learner").join("checkpoints");
    let hold_for = opts.duration + opts.settle + Duration::from_secs(600);
    let (disk, fill_skipped) = match opts.disk_mib {
        0 => (
            None,
            Some("no checkpoint disk asked for (disk_mib 0)".to_string()),
        ),
        mib => match Tmpfs::mount(&checkpoints, mib, hold_for) {
            Ok(d) => (Some(d), None),
            Err(why) => {
                tracing::warn!(%why, "the soak runs without fill faults");
                (None, Some(why))
            }
        },
    };
    let Topology {
        members,
        links,
        learner_url,
        shard_urls,
    } = start_topology(opts, &local, disk.as_ref(), &rt)?;
    let faults_path = soak_dir.join("faults.jsonl");
    let world = Arc::new(World {
        opts: local,
        started: Instant::now(),
        members,
        links,
        learner_url,
        shard_urls,
        checkpoints: disk.as_ref().map_or(checkpoints, Tmpfs::view),
        disk,
        fill_skipped,
        stop: opts.stop.clone(),
        learner_starts: AtomicU64::new(1),
        busy: Mutex::default(),
        violations: Mutex::default(),
        faults_log: Mutex::new(std::fs::File::create(&faults_path).map_err(io(&faults_path))?),
        rt: rt.handle().clone(),
        done: AtomicBool::new(false),
    });
    let result = soak(&world, opts, progress);
    stop_all(&world);
    let report = result?;
    let json = soak_dir.join("report.json");
    std::fs::write(
        &json,
        serde_json::to_string_pretty(&report).unwrap_or_default(),
    )
    .map_err(io(&json))?;
    let md = soak_dir.join("report.md");
    std::fs::write(&md, markdown(&report)).map_err(io(&md))?;
    Ok(report)
}

/// The processes and links of a soak, started.
struct Topology {
    members: Vec<Mutex<Member>>,
    links: Vec<(String, Link, Vec<Probe>)>,
    learner_url: String,
    shard_urls: Vec<String>,
}

/// Starts the replay shards, a link per shard for the learner and one for the actors, the
/// learner (inside `disk`'s namespace, when there is one), its link for the actors, and the
/// actors, each through its links.
fn start_topology(
    opts: &SoakOptions,
    local: &LocalOptions,
    disk: Option<&Tmpfs>,
    rt: &tokio::runtime::Runtime,
) -> Result<Topology, ClusterError> {
    let addr = |p: &Proc| p.listening().unwrap_or("127.0.0.1:0").to_string();
    let relisten = |args: &mut Vec<String>, at: &str| {
        if let Some(i) = args.iter().position(|a| a == "--listen") {
            args[i + 1] = at.to_string();
        }
    };

    // Replay shards, then a link per shard for the actors and one for the learner.
    let mut members = Vec::new();
    let mut links = Vec::new();
    // A link named `name` to `to`, its recovery shown by `probes`; returns its URL.
    let mut link = |name: String, to: String, probes: Vec<Probe>| {
        let l = rt
            .block_on(Link::start(&name, to))
            .map_err(io(Path::new("link")))?;
        let url = format!("http://{}", l.addr);
        links.push((name, l, probes));
        Ok::<_, ClusterError>(url)
    };
    let mut shard_urls = Vec::new();
    let mut learner_shards = Vec::new();
    let mut actor_shards = Vec::new();
    for k in 0..opts.shards.max(1) {
        let ckpt = local.dir.join(format!("replay-{k}"));
        let mut args: Vec<String> = [
            "replay",
            "--listen",
            "127.0.0.1:0",
            "--checkpoint-dir",
            &ckpt.display().to_string(),
            "--restore-if-present",
        ]
        .map(String::from)
        .to_vec();
        let p = spawn(local, &format!("replay-{k}"), &args)?;
        let at = addr(&p);
        relisten(&mut args, &at);
        shard_urls.push(format!("http://{at}"));
        learner_shards.push(link(
            format!("learner→replay-{k}"),
            at.clone(),
            vec![Probe::Sampled(k)],
        )?);
        actor_shards.push(link(
            format!("actors→replay-{k}"),
            at.clone(),
            vec![Probe::Of(Role::Replay(k))],
        )?);
        members.push(Mutex::new(Member {
            role: Role::Replay(k),
            proc: Some(p),
            opts: local.clone(),
            args,
            starts: 1,
        }));
    }
    let (learner_opts, mut args) = learner_command(local, disk, &learner_shards);
    let learner = spawn(&learner_opts, "learner", &args)?;
    let at = addr(&learner);
    relisten(&mut args, &at);
    let learner_url = format!("http://{at}");
    let actor_roles: Vec<Probe> = (0..opts.actors)
        .map(|k| Probe::Of(Role::Actor(k)))
        .collect();
    let actor_learner = link("actors→learner".into(), at, actor_roles.clone())?;
    members.push(Mutex::new(Member {
        role: Role::Learner,
        proc: Some(learner),
        opts: learner_opts,
        args,
        starts: 1,
    }));
    for id in 0..opts.actors {
        let args: Vec<String> = vec![
            "actor".into(),
            "--actor-id".into(),
            id.to_string(),
            "--seed".into(),
            (id + 1).to_string(),
            "--replay".into(),
            actor_shards[id % actor_shards.len()].clone(),
            "--learner".into(),
            actor_learner.clone(),
        ];
        let p = spawn(local, &format!("actor-{id}"), &args)?;
        members.push(Mutex::new(Member {
            role: Role::Actor(id),
            proc: Some(p),
            opts: local.clone(),
            args,
            starts: 1,
        }));
    }
    Ok(Topology {
        members,
        links,
        learner_url,
        shard_urls,
    })
}

/// How the learner is started: `buoy learner` resuming from its run folder and sampling from
/// `shards`; inside `disk`'s namespace the program is `nsenter`, and `buoy` its first argument.
fn learner_command(
    local: &LocalOptions,
    disk: Option<&Tmpfs>,
    shards: &[String],
) -> (LocalOptions, Vec<String>) {
    let learner_dir = local.dir.join("learner");
    let (opts, mut args) = match disk {
        Some(d) => {
            let mut prefix = d.prefix();
            let nsenter = prefix.remove(0);
            prefix.push(local.exe.display().to_string());
            let mut o = local.clone();
            o.exe = PathBuf::from(nsenter);
            (o, prefix)
        }
        None => (local.clone(), Vec::new()),
    };
    args.extend(
        [
            "learner",
            "--listen",
            "127.0.0.1:0",
            "--run-dir",
            &learner_dir.display().to_string(),
            "--auto-resume",
        ]
        .map(String::from),
    );
    for u in shards {
        args.extend(["--replay".to_string(), u.clone()]);
    }
    (opts, args)
}

/// Stops every process in order: actors, the learner (it checkpoints), the shards; a stopped
/// one is continued first, and one that does not exit within 30 s is killed.
fn stop_all(world: &World) {
    world.done.store(true, Ordering::SeqCst);
    for order in [
        |r: &Role| matches!(r, Role::Actor(_)),
        |r: &Role| *r == Role::Learner,
        |r: &Role| matches!(r, Role::Replay(_)),
    ] {
        let mut stopping: Vec<Proc> = world
            .members
            .iter()
            .filter_map(|m| {
                let mut m = m.lock().ok()?;
                if order(&m.role) { m.proc.take() } else { None }
            })
            .collect();
        crate::local::stop_group(
            &mut stopping.iter_mut().collect::<Vec<_>>(),
            Duration::from_secs(30),
        );
    }
}

/// The soak proper: warm-up, faults, settling; the processes are stopped by the caller.
fn soak(
    world: &Arc<World>,
    opts: &SoakOptions,
    progress: &mut dyn FnMut(u64, usize),
) -> Result<SoakReport, ClusterError> {
    warm_up(world)?;
    let watch = Arc::new(Mutex::new(Watch::default()));
    let monitor = {
        let (world, watch) = (world.clone(), watch.clone());
        std::thread::spawn(move || {
            while !world.done.load(Ordering::SeqCst) {
                if let Ok(mut w) = watch.lock() {
                    w.check(&world);
                }
                std::thread::sleep(Duration::from_millis(500));
            }
        })
    };

    let faults = nemesis(world, opts, progress);

    // Settling: the run trains on, fault-free.
    let before = world.status().map_or(0, |s| s.updates);
    let settle_end = Instant::now() + opts.settle;
    while Instant::now() < settle_end && !opts.stop.is_triggered() {
        std::thread::sleep(Duration::from_millis(100));
    }
    let end = world.status();
    let settle_updates = end.as_ref().map_or(0, |s| s.updates.saturating_sub(before));
    if settle_updates == 0 && !opts.stop.is_triggered() {
        world.violate(format!(
            "no update in the {} s after the last fault",
            opts.settle.as_secs()
        ));
    }
    world.done.store(true, Ordering::SeqCst);
    let _ = monitor.join();
    world.done.store(false, Ordering::SeqCst);
    check_logs(world, &faults);

    let watch = watch
        .lock()
        .map(|mut w| std::mem::take(&mut *w))
        .unwrap_or_default();
    Ok(summarise(world, opts, faults, watch, end, settle_updates))
}

/// Waits until the learner has trained and checkpointed, so that a killed learner always has
/// something to resume from; at most 180 s.
fn warm_up(world: &World) -> Result<(), ClusterError> {
    let warm = Instant::now();
    while warm.elapsed() < Duration::from_secs(180) && !world.stop.is_triggered() {
        let trained = world.status().is_some_and(|s| s.updates > 0);
        let checkpointed = newest_checkpoint(&world.checkpoints).is_some();
        if trained && checkpointed {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    if world.stop.is_triggered() {
        return Ok(());
    }
    if world.status().is_none_or(|s| s.updates == 0) {
        return Err(ClusterError::NoTraining { seconds: 180 });
    }

    Ok(())
}

/// Draws and injects faults for `opts.duration`, each on a thread of its own; returns them all,
/// healed, in order.
fn nemesis(
    world: &Arc<World>,
    opts: &SoakOptions,
    progress: &mut dyn FnMut(u64, usize),
) -> Vec<Fault> {
    let mut draw = Draw(rand_pcg::Pcg64Mcg::seed_from_u64(opts.seed));
    let roles: Vec<Role> = world
        .members
        .iter()
        .filter_map(|m| m.lock().ok().map(|m| m.role))
        .collect();
    let start = Instant::now();
    let mut next = start;
    let mut handles = Vec::new();
    let mut n = 0;
    let mut last_tick = 0;
    let mut deck: Vec<FaultKind> = Vec::new();
    while start.elapsed() < opts.duration && !opts.stop.is_triggered() {
        if Instant::now() >= next {
            // Kinds come in rounds, each round every kind once in a drawn order, so that a
            // short soak meets every kind.
            if deck.is_empty() {
                deck = FaultKind::ALL
                    .into_iter()
                    .filter(|k| *k != FaultKind::Fill || world.disk.is_some())
                    .collect();
                for i in (1..deck.len()).rev() {
                    deck.swap(i, draw.below(i + 1));
                }
            }
            let kind = deck.pop().expect("a full deck");
            let target = match kind {
                FaultKind::CorruptCheckpoint => Target::Role(Role::Learner),
                FaultKind::Fill => Target::Disk,
                FaultKind::Kill | FaultKind::Stop => Target::Role(roles[draw.below(roles.len())]),
                _ => Target::Link(draw.below(world.links.len())),
            };
            let hold = Duration::from_secs_f64(match kind {
                FaultKind::Kill | FaultKind::CorruptCheckpoint => draw.between(0.2, 2.0),
                _ => draw.between(1.0, 4.0),
            });
            let key = match target {
                Target::Role(r) => r.to_string(),
                Target::Link(i) => world.links[i].0.clone(),
                Target::Disk => DISK.to_string(),
            };
            // One fault per target at a time; a busy target passes its turn.
            let free = world.busy.lock().is_ok_and(|mut b| b.insert(key.clone()));
            if free {
                n += 1;
                let (world, fault_n) = (world.clone(), n);
                handles.push(std::thread::spawn(move || {
                    let f = inject(&world, fault_n, kind, target, hold);
                    world.log_fault(&f);
                    if let Ok(mut b) = world.busy.lock() {
                        b.remove(&key);
                    }
                    f
                }));
            }
            let gap = -opts.mean_gap.as_secs_f64() * (1.0 - draw.unit()).max(1e-9).ln();
            next = Instant::now()
                + Duration::from_secs_f64(gap.min(4.0 * opts.mean_gap.as_secs_f64()));
        }
        let secs = start.elapsed().as_secs();
        if secs != last_tick {
            last_tick = secs;
            progress(secs, n);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let mut faults: Vec<Fault> = handles.into_iter().filter_map(|h| h.join().ok()).collect();
    faults.sort_by_key(|f| f.n);

    faults
}

/// The report from the faults, the monitor's readings and the end's status.
fn summarise(
    world: &World,
    opts: &SoakOptions,
    faults: Vec<Fault>,
    watch: Watch,
    end: Option<buoy_proto::wire::LearnerStatus>,
    settle_updates: u64,
) -> SoakReport {
    let total = world.now_s();
    let mut memory = BTreeMap::new();
    for (role, readings) in &watch.memory {
        let third = |lo: f64, hi: f64| {
            readings
                .iter()
                .filter(|(t, _)| *t >= lo * total && *t <= hi * total)
                .map(|r| r.1)
                .max()
                .unwrap_or(0)
        };
        let m = Memory {
            first_third_max: third(0.0, 1.0 / 3.0),
            last_third_max: third(2.0 / 3.0, 1.0),
            max: readings.iter().map(|r| r.1).max().unwrap_or(0),
        };
        // Growth without bound shows as a last third well above the first.
        if m.first_third_max > 0
            && m.last_third_max as f64 > 1.5 * m.first_third_max as f64 + 64.0 * 1048576.0
        {
            world.violate(format!(
                "{role}'s memory grew: {} MiB at most in the first third, {} MiB in the last",
                m.first_third_max >> 20,
                m.last_third_max >> 20
            ));
        }
        memory.insert(role.to_string(), m);
    }
    let mut counts = BTreeMap::new();
    let mut by_kind: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for f in &faults {
        *counts.entry(f.kind.name().to_string()).or_insert(0) += 1;
        if let Some(r) = f.recovered_s {
            by_kind
                .entry(f.kind.name().to_string())
                .or_default()
                .push(r);
        }
    }
    let recovery = by_kind
        .into_iter()
        .map(|(k, mut v)| {
            v.sort_by(f64::total_cmp);
            let q = |p: f64| v[((p * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)];
            let r = Recovery {
                faults: v.len(),
                p50_s: q(0.5),
                p99_s: q(0.99),
                max_s: v[v.len() - 1],
            };
            (k, r)
        })
        .collect();
    let violations = world
        .violations
        .lock()
        .map(|v| v.clone())
        .unwrap_or_default();
    SoakReport {
        seed: opts.seed,
        duration_s: opts.duration.as_secs_f64(),
        counts,
        recovery,
        violations,
        memory,
        lost_items: faults.iter().filter_map(|f| f.lost_items).sum(),
        reported_lost_items: faults.iter().filter_map(|f| f.reported_lost_items).sum(),
        updates_redone: faults.iter().filter_map(|f| f.updates_redone).sum(),
        reported_updates_redone: faults
            .iter()
            .filter_map(|f| f.reported_updates_redone)
            .sum(),
        final_updates: end.as_ref().map_or(0, |s| s.updates),
        final_env_steps: end.as_ref().map_or(0, |s| s.env_steps),
        final_policy_version: end.as_ref().map_or(0, |s| s.policy_version),
        settle_updates,
        final_path_errors: watch.path_errors,
        links: world
            .links
            .iter()
            .map(|(name, l, _)| (name.clone(), l.counts()))
            .collect(),
        fill_skipped: world.fill_skipped.clone(),
        interrupted: opts.stop.is_triggered(),
        faults,
    }
}

/// Every restart says so in its log: a learner's resume names its checkpoint, one passed over
/// says why, a shard's restore its items.
fn check_logs(world: &World, faults: &[Fault]) {
    let log = |name: &str| {
        std::fs::read_to_string(world.opts.dir.join("logs").join(format!("{name}.log")))
            .unwrap_or_default()
    };
    let restarts = |target: &str| {
        faults
            .iter()
            .filter(|f| {
                f.target == target
                    && matches!(f.kind, FaultKind::Kill | FaultKind::CorruptCheckpoint)
            })
            .count()
    };
    let learner = log("learner");
    // A restart resumes, or says why it starts from nothing (every checkpoint unreadable).
    let resumes =
        learner.matches("resuming").count() + learner.matches("starting from nothing").count();
    if resumes < restarts("learner") {
        world.violate(format!(
            "the learner restarted {} times but its log says \"resuming\" or \"starting from nothing\" {resumes} times",
            restarts("learner")
        ));
    }
    let corrupted = faults
        .iter()
        .filter(|f| f.kind == FaultKind::CorruptCheckpoint)
        .count();
    let passed_over = learner.matches("passed over").count();
    if passed_over < corrupted.min(1) {
        world.violate(format!(
            "{corrupted} checkpoints corrupted, and the learner's log never says one was passed over"
        ));
    }
    // A checkpoint that fails for want of space says so (the one line names the file).
    let fills = faults.iter().filter(|f| f.kind == FaultKind::Fill).count();
    let full = learner.matches("No space left on device").count();
    if full < fills.min(1) {
        world.violate(format!(
            "the learner's disk was filled {fills} times, and its log never says a checkpoint \
             failed for want of space"
        ));
    }
    for k in 0..world.shard_urls.len() {
        let name = format!("replay-{k}");
        let restored = log(&name).matches("restored").count();
        if restored < restarts(&name) {
            world.violate(format!(
                "{name} restarted {} times but its log says \"restored\" {restored} times",
                restarts(&name)
            ));
        }
    }
}

/// The report as a page.
pub fn markdown(r: &SoakReport) -> String {
    let mut s = format!(
        "# Soak, seed {}, {:.0} s of faults\n\n{} faults, {} invariant violations. Loss: {} \
         items lost with killed shards as the shards report it ({} seen from outside, a lower \
         bound), {} updates redone after the learner's resumes as the learner reports it ({} \
         seen from outside). At the end: {} updates, {} env steps, policy version {}, {} updates \
         in the settling time",
        r.seed,
        r.duration_s,
        r.faults.len(),
        r.violations.len(),
        r.reported_lost_items,
        r.lost_items,
        r.reported_updates_redone,
        r.updates_redone,
        r.final_updates,
        r.final_env_steps,
        r.final_policy_version,
        r.settle_updates,
    );
    match r.final_path_errors {
        Some((p1, p2)) => s += &format!("; latest path errors {p1:.4} / {p2:.4}.\n\n"),
        None => s += ".\n\n",
    }
    if r.interrupted {
        s += "Interrupted (SIGINT or SIGTERM) before its end: what ran is reported.\n\n";
    }
    if let Some(why) = &r.fill_skipped {
        s += &format!("No `fill` faults: {why}.\n\n");
    }
    s += "| fault | count | recovered | p50 s | p99 s | max s |\n| --- | --- | --- | --- | --- | --- |\n";
    for (k, c) in &r.counts {
        match r.recovery.get(k) {
            Some(rec) => {
                s += &format!(
                    "| {k} | {c} | {} | {:.2} | {:.2} | {:.2} |\n",
                    rec.faults, rec.p50_s, rec.p99_s, rec.max_s
                )
            }
            None => s += &format!("| {k} | {c} | 0 | | | |\n"),
        }
    }
    s += "\n| process | memory, first third max MiB | last third max MiB | max MiB |\n| --- | --- | --- | --- |\n";
    for (p, m) in &r.memory {
        s += &format!(
            "| {p} | {} | {} | {} |\n",
            m.first_third_max >> 20,
            m.last_third_max >> 20,
            m.max >> 20
        );
    }
    if !r.violations.is_empty() {
        s += "\n## Violations\n\n";
        for v in &r.violations {
            s += &format!("- at {:.1} s: {}\n", v.at_s, v.what);
        }
    }
    s
}
