//! One way to say a setting is wrong, for every crate's config validation: which key, and what
//! is wrong with its value.

/// A setting out of range: which key, and what is wrong with its value.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{key} {problem}")]
pub struct InvalidSetting {
    /// The setting, dotted below its table (`sac.lr`, `learner.eval_every`, `mu`,
    /// `disturbance.current_speed`, …).
    pub key: &'static str,
    /// What is wrong with it.
    pub problem: String,
}

impl InvalidSetting {
    /// `key` and what is wrong with it.
    pub fn new(key: &'static str, problem: impl Into<String>) -> Self {
        Self {
            key,
            problem: problem.into(),
        }
    }

    /// The same as an `Err` of any error type it converts into: validation code's
    /// `return InvalidSetting::err("sac.lr", "must be > 0")`.
    pub fn err<T, E: From<Self>>(key: &'static str, problem: impl Into<String>) -> Result<T, E> {
        Err(Self::new(key, problem).into())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn it_names_the_key_then_the_problem() {
        let e = InvalidSetting::new("sac.lr", "must be > 0, got -1");
        assert_eq!(e.to_string(), "sac.lr must be > 0, got -1");
        let r: Result<(), InvalidSetting> = InvalidSetting::err("mu", "must be finite");
        assert_eq!(r, Err(InvalidSetting::new("mu", "must be finite")));
    }
}
