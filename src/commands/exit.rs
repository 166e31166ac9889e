//! The process's exit status: every command ends in one of these, and
//! [`ExitStatus::code`] is the one place that maps them to exit codes.

/// How a command ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExitStatus {
    /// It did what was asked, and any gate holds (exit 0).
    Success,
    /// It ran, and what it checked does not hold: a gate fails, a rerun
    /// differs from its row (exit 1).
    Failed,
    /// The input is refused before any work: a bad study file, flag or
    /// folder (exit 2).
    BadInput,
    /// Something else went wrong: I/O, a dependency's panic (exit 3).
    Error,
}

impl ExitStatus {
    /// [`ExitStatus::Success`] when `holds`, else [`ExitStatus::Failed`].
    pub fn holds(holds: bool) -> ExitStatus {
        if holds { ExitStatus::Success } else { ExitStatus::Failed }
    }

    /// The process exit code.
    pub fn code(self) -> u8 {
        match self {
            ExitStatus::Success => 0,
            ExitStatus::Failed => 1,
            ExitStatus::BadInput => 2,
            ExitStatus::Error => 3,
        }
    }
}

impl From<ExitStatus> for std::process::ExitCode {
    fn from(s: ExitStatus) -> Self {
        std::process::ExitCode::from(s.code())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_status_has_its_own_code() {
        let all = [ExitStatus::Success, ExitStatus::Failed, ExitStatus::BadInput, ExitStatus::Error];
        assert_eq!(all.map(ExitStatus::code), [0, 1, 2, 3]);
        assert_eq!(ExitStatus::holds(false), ExitStatus::Failed);
    }
}
