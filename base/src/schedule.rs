//! [`UpdateSchedule`]: which SAC update is due after how many environment steps — the one
//! contract a deterministic run's actor and learner both keep (`buoy train --deterministic`).

/// No update before `learning_starts` environment steps, then `updates_per_step` per step:
/// after S steps, ⌊(S − learning_starts) · updates_per_step⌋ updates are due.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UpdateSchedule {
    /// Environment steps collected before the first update.
    pub learning_starts: u64,
    /// Updates per environment step after that.
    pub updates_per_step: f64,
}

impl UpdateSchedule {
    /// Updates due after `env_steps` environment steps. O(1).
    pub fn updates_due(&self, env_steps: u64) -> u64 {
        if env_steps < self.learning_starts {
            return 0;
        }
        ((env_steps - self.learning_starts) as f64 * self.updates_per_step).floor() as u64
    }

    /// The fewest environment steps after which update number `update` (from 1) is due (0 for
    /// update 0). O(1).
    pub fn steps_needed(&self, update: u64) -> u64 {
        if update == 0 {
            return 0;
        }
        let guess = self.learning_starts + (update as f64 / self.updates_per_step).ceil() as u64;
        // The division's rounding can be one step off either way.
        let mut s = guess.saturating_sub(1).max(self.learning_starts);
        while self.updates_due(s) < update {
            s += 1;
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn updates_fall_due_at_the_step_counts_the_rate_gives() {
        let s = UpdateSchedule {
            learning_starts: 100,
            updates_per_step: 0.0625,
        };
        assert_eq!(s.updates_due(99), 0);
        assert_eq!(s.updates_due(115), 0);
        assert_eq!(s.updates_due(116), 1);
        assert_eq!(s.updates_due(100 + 16 * 40), 40);
        for u in 0..200 {
            let n = s.steps_needed(u);
            assert!(s.updates_due(n) >= u, "update {u} at {n}");
            assert!(
                n == 0 || s.updates_due(n - 1) < u,
                "update {u} not before {n}"
            );
        }
        let fast = UpdateSchedule {
            learning_starts: 0,
            updates_per_step: 3.0,
        };
        assert_eq!(
            (
                fast.steps_needed(1),
                fast.steps_needed(3),
                fast.steps_needed(4)
            ),
            (1, 1, 2)
        );
    }
}
