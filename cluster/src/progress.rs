//! A training job's live progress: one bar on a terminal (indicatif), redrawn in place, and
//! plain periodic lines where stderr is not one (CI, compose, logs). Both show the share of
//! the budget done, the elapsed time and the time left, env steps/s, updates/s and the latest
//! path errors, every number rounded to at most four significant digits; no rate prints NaN.
//! [`StatusProgress`] feeds it from a learner's `Status` for the jobs that run processes
//! (`buoy cluster local`, `buoy loadtest`).

use std::time::{Duration, Instant};

use buoy_proto::wire::LearnerStatus;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// What one reading of the learner's `Status` shows.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Reading {
    /// Environment steps the actors have reported.
    pub env_steps: u64,
    /// Gradient updates done.
    pub updates: u64,
    /// The latest held-out path errors (NaN before the first evaluation).
    pub path1: f64,
    /// See `path1`.
    pub path2: f64,
}

impl From<&LearnerStatus> for Reading {
    fn from(s: &LearnerStatus) -> Self {
        Self {
            env_steps: s.env_steps,
            updates: s.updates,
            path1: s.last_path1_error,
            path2: s.last_path2_error,
        }
    }
}

/// A count in at most four significant digits: `987`, `12.35k`, `400k`, `1.2M`.
pub fn count(n: u64) -> String {
    let v = n as f64;
    let (scaled, unit) = match n {
        0..=9_999 => return n.to_string(),
        10_000..=999_999 => (v / 1e3, "k"),
        1_000_000..=999_999_999 => (v / 1e6, "M"),
        _ => (v / 1e9, "G"),
    };
    format!("{}{unit}", four_digits(scaled))
}

/// `v` in at most four significant digits, trailing zeros dropped; `-` when not finite.
pub fn four_digits(v: f64) -> String {
    if !v.is_finite() {
        return "-".into();
    }
    let magnitude = if v == 0.0 {
        0
    } else {
        v.abs().log10().floor() as i32
    };
    let decimals = (3 - magnitude).clamp(0, 6) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// Seconds as `42 s`, `3 min 05 s` or `1 h 02 min`.
pub fn duration(d: Duration) -> String {
    let s = d.as_secs();
    match s {
        0..=59 => format!("{s} s"),
        60..=3599 => format!("{} min {:02} s", s / 60, s % 60),
        _ => format!("{} h {:02} min", s / 3600, (s % 3600) / 60),
    }
}

/// Rates between readings and the time left, from a job's start and its budget.
#[derive(Debug)]
pub struct Pace {
    started: Instant,
    budget: Option<u64>,
    /// Steps already done when the job started (a resumed run's), outside its pace.
    offset: u64,
    /// Recent readings, oldest first: the first is the newest one at least [`WINDOW`] old
    /// (or the start), what the rates are measured from.
    recent: std::collections::VecDeque<(Instant, Reading)>,
}

/// The span the rates are measured over: actors report every second or so, and a rate over
/// a shorter span flickers between zero and double.
pub const WINDOW: Duration = Duration::from_secs(3);

impl Pace {
    /// A job that started at `started` with `budget` env steps in all, `offset` of them done
    /// before it started.
    pub fn new(started: Instant, budget: Option<u64>, offset: u64) -> Self {
        let start = Reading {
            env_steps: offset,
            ..Reading::default()
        };
        Self {
            started,
            budget,
            offset,
            recent: [(started, start)].into(),
        }
    }

    /// The line for `r` read at `now`: rates over the last [`WINDOW`] (since the start while
    /// the job is younger), the share of the budget done and the time left at the job's mean
    /// pace.
    pub fn line(&mut self, r: Reading, now: Instant) -> String {
        self.recent.push_back((now, r));
        while self
            .recent
            .get(1)
            .is_some_and(|(t, _)| now.duration_since(*t) >= WINDOW)
        {
            self.recent.pop_front();
        }
        let (since, before) = self.recent.front().copied().unwrap_or((self.started, r));
        let dt = now.duration_since(since).as_secs_f64();
        let rate = |a: u64, b: u64| {
            if dt > 0.0 {
                a.saturating_sub(b) as f64 / dt
            } else {
                0.0
            }
        };
        let (sps, ups) = (
            rate(r.env_steps, before.env_steps),
            rate(r.updates, before.updates),
        );
        let elapsed = now.duration_since(self.started);
        let budget = match self.budget {
            Some(b) => {
                let share = r.env_steps as f64 / b.max(1) as f64;
                let done = r.env_steps.saturating_sub(self.offset) as f64;
                let left = b.saturating_sub(r.env_steps) as f64;
                let eta = if done > 0.0 {
                    duration(Duration::from_secs_f64(elapsed.as_secs_f64() * left / done))
                } else {
                    "-".into()
                };
                format!(
                    "{}/{} steps ({}%), {} left",
                    count(r.env_steps),
                    count(b),
                    four_digits((100.0 * share).min(100.0).floor()),
                    eta
                )
            }
            None => format!("{} steps", count(r.env_steps)),
        };
        format!(
            "{}: {budget} | {} steps/s | {} updates ({}/s) | path1 {} path2 {}",
            duration(elapsed),
            count(sps.round() as u64),
            count(r.updates),
            count(ups.round() as u64),
            four_digits(r.path1),
            four_digits(r.path2),
        )
    }

    /// The share of the budget `r` stands at, in thousandths (for the bar).
    fn permille(&self, r: Reading) -> u64 {
        self.budget
            .map_or(0, |b| (r.env_steps.min(b) * 1000) / b.max(1))
    }
}

/// The bar every job draws on a terminal: a thousandths scale, the line beside it.
fn stderr_bar() -> ProgressBar {
    let bar = ProgressBar::with_draw_target(Some(1000), ProgressDrawTarget::stderr());
    bar.set_style(
        ProgressStyle::with_template("{bar:24.cyan/blue} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("█▉▊▋▌▍▎▏ "),
    );
    bar
}

/// Where the readings go: a bar on a terminal, plain lines every `every` elsewhere.
pub struct Display {
    pace: Pace,
    bar: Option<ProgressBar>,
    every: Duration,
    printed: Option<Instant>,
}

impl Display {
    /// A bar when `terminal`, else plain lines at most every `every`.
    pub fn new(pace: Pace, terminal: bool, every: Duration) -> Self {
        let bar = terminal.then(stderr_bar);
        Self {
            pace,
            bar,
            every,
            printed: None,
        }
    }

    /// Shows `r`, read now; returns the plain line when one was printed.
    pub fn show(&mut self, r: Reading) -> Option<String> {
        let now = Instant::now();
        let permille = self.pace.permille(r);
        let line = self.pace.line(r, now);
        match &self.bar {
            Some(bar) => {
                bar.set_position(permille);
                bar.set_message(line);
                None
            }
            None => {
                let due = self
                    .printed
                    .is_none_or(|t| now.duration_since(t) >= self.every);
                due.then(|| {
                    self.printed = Some(now);
                    eprintln!("{line}");
                    line
                })
            }
        }
    }

    /// The last reading's line, kept on screen (a terminal) or printed (elsewhere).
    pub fn finish(&mut self, r: Reading) {
        let line = self.pace.line(r, Instant::now());
        match self.bar.take() {
            Some(bar) => {
                bar.set_position(self.pace.permille(r));
                bar.finish_with_message(line);
            }
            None => eprintln!("{line}"),
        }
    }
}

/// A job measured in units of work (`buoy collect`'s episodes, `buoy distill`'s training
/// windows): one bar on a terminal, plain lines at most every `every` elsewhere, each with the
/// share done, the elapsed time, the time left at the job's mean pace, the rate, and the job's
/// own figures.
pub struct Work {
    started: Instant,
    total: u64,
    unit: &'static str,
    bar: Option<ProgressBar>,
    every: Duration,
    printed: Option<Instant>,
    /// The units done at the last plain line (its repeat at the end is left out).
    printed_at: Option<u64>,
}

impl Work {
    /// `total` units of `unit`, started now; a bar when `terminal`.
    pub fn new(total: u64, unit: &'static str, terminal: bool, every: Duration) -> Self {
        let bar = terminal.then(stderr_bar);
        Self {
            started: Instant::now(),
            total,
            unit,
            bar,
            every,
            printed: None,
            printed_at: None,
        }
    }

    /// Sets the total once the job knows it (the clock keeps running from the start).
    pub fn set_total(&mut self, total: u64) {
        self.total = total;
    }

    /// On stderr: a bar on a terminal, else a plain line every 10 s and one at the end.
    pub fn on_stderr(total: u64, unit: &'static str) -> Self {
        let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
        Self::new(total, unit, tty, Duration::from_secs(10))
    }

    /// The line for `done` units at `now`, `detail` after it.
    pub fn line(&self, done: u64, detail: &str, now: Instant) -> String {
        let elapsed = now.duration_since(self.started);
        let secs = elapsed.as_secs_f64();
        let left = self.total.saturating_sub(done) as f64;
        let eta = if done > 0 {
            duration(Duration::from_secs_f64(secs * left / done as f64))
        } else {
            "-".into()
        };
        let rate = if secs > 0.0 { done as f64 / secs } else { 0.0 };
        let share = 100.0 * done as f64 / self.total.max(1) as f64;
        let mut line = format!(
            "{}: {}/{} {} ({}%), {eta} left | {} {}/s",
            duration(elapsed),
            count(done),
            count(self.total),
            self.unit,
            four_digits(share.min(100.0).floor()),
            if rate >= 1000.0 {
                count(rate.round() as u64)
            } else {
                four_digits(rate)
            },
            self.unit,
        );
        if !detail.is_empty() {
            line.push_str(" | ");
            line.push_str(detail);
        }
        line
    }

    fn permille(&self, done: u64) -> u64 {
        (done.min(self.total) * 1000) / self.total.max(1)
    }

    /// Shows `done` units with `detail`; returns the plain line when one was printed.
    pub fn show(&mut self, done: u64, detail: &str) -> Option<String> {
        let now = Instant::now();
        let line = self.line(done, detail, now);
        match &self.bar {
            Some(bar) => {
                bar.set_position(self.permille(done));
                bar.set_message(line);
                None
            }
            None => {
                let due = self
                    .printed
                    .is_none_or(|t| now.duration_since(t) >= self.every);
                due.then(|| {
                    self.printed = Some(now);
                    self.printed_at = Some(done);
                    eprintln!("{line}");
                    line
                })
            }
        }
    }

    /// Shows `done` units with `detail` as a line of its own that stays (an epoch's result):
    /// printed above the bar on a terminal, printed now elsewhere.
    pub fn mark(&mut self, done: u64, detail: &str) {
        let now = Instant::now();
        let line = self.line(done, detail, now);
        match &self.bar {
            Some(bar) => {
                bar.set_position(self.permille(done));
                bar.println(&line);
            }
            None => {
                self.printed = Some(now);
                self.printed_at = Some(done);
                eprintln!("{line}");
            }
        }
    }

    /// The last line, kept on screen (a terminal) or printed (elsewhere, unless the last
    /// plain line already stood at `done`).
    pub fn finish(&mut self, done: u64, detail: &str) {
        let line = self.line(done, detail, Instant::now());
        match self.bar.take() {
            Some(bar) => {
                bar.set_position(self.permille(done));
                bar.finish_with_message(line);
            }
            None if self.printed_at == Some(done) => {}
            None => eprintln!("{line}"),
        }
    }
}

/// A topology's progress display (`buoy cluster local`, `buoy loadtest`) and the runtime its
/// `Status` calls run on.
pub(crate) struct StatusProgress {
    url: String,
    rt: Option<tokio::runtime::Runtime>,
    display: Display,
    last: Option<Reading>,
    asked: Option<Instant>,
}

impl StatusProgress {
    pub(crate) fn new(url: String, budget: Option<u64>) -> Self {
        let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
        let pace = Pace::new(Instant::now(), budget, 0);
        Self {
            url,
            rt: tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .ok(),
            display: Display::new(pace, tty, Duration::from_secs(10)),
            last: None,
            asked: None,
        }
    }

    /// Asks the learner (at most once a second, within 1 s) and shows what it says.
    pub(crate) fn poll(&mut self) {
        if self
            .asked
            .is_some_and(|t| t.elapsed() < Duration::from_secs(1))
        {
            return;
        }
        self.asked = Some(Instant::now());
        let Some(rt) = &self.rt else { return };
        let status = rt.block_on(crate::probe::learner_status(
            &self.url,
            None,
            Duration::from_secs(1),
        ));
        if let Ok(s) = status {
            let r = Reading::from(&s);
            self.display.show(r);
            self.last = Some(r);
        }
    }

    pub(crate) fn finish(&mut self) {
        if let Some(r) = self.last.take() {
            self.display.finish(r);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_and_values_keep_at_most_four_significant_digits() {
        assert_eq!(count(987), "987");
        assert_eq!(count(9_999), "9999");
        assert_eq!(count(12_345), "12.35k");
        assert_eq!(count(400_000), "400k");
        assert_eq!(count(1_234_567), "1.235M");
        assert_eq!(four_digits(0.173_543_334), "0.1735");
        assert_eq!(four_digits(0.015_42), "0.01542");
        assert_eq!(four_digits(123.456), "123.5");
        assert_eq!(four_digits(0.0), "0");
        assert_eq!(four_digits(f64::NAN), "-");
        assert_eq!(duration(Duration::from_secs(185)), "3 min 05 s");
        assert_eq!(duration(Duration::from_secs(3720)), "1 h 02 min");
    }

    #[test]
    fn a_job_of_units_shows_its_share_time_left_rate_and_figures() {
        let work = Work::new(1602, "episodes", false, Duration::from_secs(10));
        let at = |s: u64| work.started + Duration::from_secs(s);
        assert_eq!(
            work.line(0, "", at(0)),
            "0 s: 0/1602 episodes (0%), - left | 0 episodes/s"
        );
        assert_eq!(
            work.line(400, "env2", at(20)),
            "20 s: 400/1602 episodes (24%), 1 min 00 s left | 20 episodes/s | env2"
        );
        assert_eq!(work.permille(1602), 1000);
        assert!(
            work.line(1602, "", work.started + Duration::from_millis(1))
                .contains("| 1.602M episodes/s"),
            "a large rate keeps four digits"
        );
        assert_eq!(work.permille(5000), 1000);
    }

    #[test]
    fn the_first_reading_has_rates_from_the_start_and_the_time_left_at_the_mean_pace() {
        let t0 = Instant::now();
        let mut pace = Pace::new(t0, Some(400_000), 0);
        let r = Reading {
            env_steps: 100_000,
            updates: 5_000,
            path1: f64::NAN,
            path2: 0.161_892_582,
        };
        let line = pace.line(r, t0 + Duration::from_secs(10));
        assert_eq!(
            line,
            "10 s: 100k/400k steps (25%), 30 s left | 10k steps/s | 5000 updates (500/s) \
             | path1 - path2 0.1619"
        );
        // Within the window the rates are still since the start; past it, since the newest
        // reading at least a window old.
        let r2 = Reading {
            env_steps: 130_000,
            updates: 5_600,
            ..r
        };
        let line = pace.line(r2, t0 + Duration::from_secs(12));
        assert!(
            line.contains("| 10.83k steps/s | 5600 updates (467/s)"),
            "{line}"
        );
        let r3 = Reading {
            env_steps: 160_000,
            updates: 6_200,
            ..r
        };
        let line = pace.line(r3, t0 + Duration::from_secs(14));
        assert!(
            line.contains("| 15k steps/s | 6200 updates (300/s)"),
            "{line}"
        );
        assert!(!line.contains("NaN"), "{line}");
    }

    #[test]
    fn a_resumed_run_paces_only_its_own_steps_and_no_reading_is_nan() {
        let t0 = Instant::now();
        let mut pace = Pace::new(t0, Some(400_000), 200_000);
        let same = Reading {
            env_steps: 200_000,
            ..Reading::default()
        };
        let line = pace.line(same, t0);
        assert!(line.contains("(50%), - left | 0 steps/s"), "{line}");
        let r = Reading {
            env_steps: 300_000,
            ..same
        };
        let line = pace.line(r, t0 + Duration::from_secs(20));
        assert!(line.contains("(75%), 20 s left"), "{line}");
        let mut unbounded = Pace::new(t0, None, 0);
        let line = unbounded.line(r, t0 + Duration::from_secs(1));
        assert!(line.starts_with("1 s: 300k steps |"), "{line}");
    }

    #[test]
    fn plain_lines_come_at_most_once_per_period() {
        let mut d = Display::new(
            Pace::new(Instant::now(), Some(10), 0),
            false,
            Duration::from_secs(3600),
        );
        assert!(d.show(Reading::default()).is_some(), "the first is printed");
        assert!(d.show(Reading::default()).is_none(), "the next waits");
    }
}
