//! Shards: which contiguous range of a study's runs one process runs, and how
//! the index is read from a cluster scheduler's job-array variables.

use serde::{Deserialize, Serialize};

/// Which part of a study one process runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// 0-based shard index.
    pub index: u64,
    /// Number of shards.
    pub count: u64,
}

/// Array-index variables of common schedulers, and whether each is 1-based.
pub const SCHEDULER_VARS: [(&str, bool); 5] = [
    ("SLURM_ARRAY_TASK_ID", false),
    ("PBS_ARRAY_INDEX", false),
    ("SGE_TASK_ID", true),
    ("LSB_JOBINDEX", true),
    ("JOB_COMPLETION_INDEX", false),
];

/// Why a `--shard` spec is refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("--shard {spec}: {why}")]
pub struct ShardError {
    /// The spec as given.
    pub spec: String,
    /// What is wrong with it.
    pub why: ShardWhy,
}

/// What is wrong with a `--shard` spec.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ShardWhy {
    /// `auto` without a count, and no `SLURM_ARRAY_TASK_COUNT`.
    #[error("give the shard count (auto/N); SLURM_ARRAY_TASK_COUNT is not set")]
    NoCount,
    /// The count is not a number.
    #[error("`{0}` is not a shard count")]
    BadCount(String),
    /// The count is 0.
    #[error("the shard count must be >= 1")]
    ZeroCount,
    /// `auto`, but no scheduler's array index in the environment.
    #[error("no array index in the environment (looked for {})", SCHEDULER_VARS.map(|v| v.0).join(", "))]
    NoIndex,
    /// The scheduler's index variable is not a number.
    #[error("{var}={value} is not an index")]
    BadIndexVar {
        /// The variable.
        var: &'static str,
        /// Its value.
        value: String,
    },
    /// A scheduler index that counts from 1 is 0.
    #[error("{0}=0 but it counts from 1")]
    ZeroOneBased(&'static str),
    /// The index is not a number.
    #[error("`{0}` is not a shard index")]
    BadIndex(String),
    /// The index is not below the count.
    #[error("index {index} is not below the count {count} (indices run 0..{})", count - 1)]
    OutOfRange {
        /// The index.
        index: u64,
        /// The count.
        count: u64,
    },
}

impl Shard {
    /// Parses `I/N`, `auto/N`, `N` (auto) or `auto` (index and count from the
    /// scheduler: the count from `SLURM_ARRAY_TASK_COUNT`), reading the index
    /// of `auto` from the scheduler's environment through `env`.
    pub fn parse(spec: &str, env: impl Fn(&str) -> Option<String>) -> Result<Shard, ShardError> {
        let slurm_count = env("SLURM_ARRAY_TASK_COUNT");
        let spec = spec.trim();
        let bad = |why: ShardWhy| ShardError { spec: spec.to_string(), why };
        let (i, n) = match spec.split_once('/') {
            Some((i, n)) => (i.trim(), n.trim()),
            None if spec == "auto" => match slurm_count.as_deref() {
                Some(c) => ("auto", c),
                None => return Err(bad(ShardWhy::NoCount)),
            },
            None => ("auto", spec),
        };
        let count: u64 = n.trim().parse().map_err(|_| bad(ShardWhy::BadCount(n.to_string())))?;
        if count == 0 {
            return Err(bad(ShardWhy::ZeroCount));
        }
        let index = if i == "auto" {
            let (var, value, one_based) = SCHEDULER_VARS
                .iter()
                .find_map(|(v, one)| env(v).map(|x| (*v, x, *one)))
                .ok_or_else(|| bad(ShardWhy::NoIndex))?;
            let raw: u64 =
                value.trim().parse().map_err(|_| bad(ShardWhy::BadIndexVar { var, value: value.clone() }))?;
            if one_based { raw.checked_sub(1).ok_or_else(|| bad(ShardWhy::ZeroOneBased(var)))? } else { raw }
        } else {
            i.parse().map_err(|_| bad(ShardWhy::BadIndex(i.to_string())))?
        };
        if index >= count {
            return Err(bad(ShardWhy::OutOfRange { index, count }));
        }
        Ok(Shard { index, count })
    }

    /// This shard's contiguous range of run indices out of `total`.
    pub fn range(&self, total: u64) -> std::ops::Range<u64> {
        let at = |i: u64| ((total as u128 * i as u128) / self.count as u128) as u64;
        at(self.index)..at(self.index + 1)
    }

    /// The file-name tag of this shard, `I-of-N`.
    pub fn suffix(&self) -> String {
        format!("{}-of-{}", self.index, self.count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_cover_the_runs_once() {
        let env = |_: &str| None;
        let total = 103;
        let mut next = 0;
        for i in 0..4 {
            let r = Shard::parse(&format!("{i}/4"), env).unwrap().range(total);
            assert_eq!(r.start, next);
            next = r.end;
        }
        assert_eq!(next, total);
        let e = Shard::parse("4/4", env).unwrap_err();
        assert_eq!(e.why, ShardWhy::OutOfRange { index: 4, count: 4 });
        assert_eq!(e.to_string(), "--shard 4/4: index 4 is not below the count 4 (indices run 0..3)");
        assert_eq!(Shard::parse("auto/4", env).unwrap_err().why, ShardWhy::NoIndex);
        assert_eq!(Shard::parse("x/4", env).unwrap_err().to_string(), "--shard x/4: `x` is not a shard index");
        assert_eq!(Shard::parse("1/0", env).unwrap_err().why, ShardWhy::ZeroCount);
    }

    #[test]
    fn auto_shards_read_the_scheduler() {
        let slurm = |k: &str| (k == "SLURM_ARRAY_TASK_ID").then(|| "2".to_string());
        assert_eq!(Shard::parse("auto/4", slurm).unwrap(), Shard { index: 2, count: 4 });
        let lsf = |k: &str| (k == "LSB_JOBINDEX").then(|| "1".to_string());
        assert_eq!(Shard::parse("4", lsf).unwrap(), Shard { index: 0, count: 4 });
        let k8s = |k: &str| (k == "JOB_COMPLETION_INDEX").then(|| "3".to_string());
        assert_eq!(Shard::parse("auto/4", k8s).unwrap().index, 3);
        let array = |k: &str| match k {
            "SLURM_ARRAY_TASK_ID" => Some("5".to_string()),
            "SLURM_ARRAY_TASK_COUNT" => Some("8".to_string()),
            _ => None,
        };
        assert_eq!(Shard::parse("auto", array).unwrap(), Shard { index: 5, count: 8 });
        assert_eq!(Shard::parse("auto", slurm).unwrap_err().why, ShardWhy::NoCount);
        let zero = |k: &str| (k == "SLURM_ARRAY_TASK_ID").then(|| "0".to_string());
        assert!(Shard::parse("auto/4", zero).is_ok(), "SLURM counts from 0");
        let sge = |k: &str| (k == "SGE_TASK_ID").then(|| "0".to_string());
        let e = Shard::parse("auto/4", sge).unwrap_err();
        assert_eq!(e.why, ShardWhy::ZeroOneBased("SGE_TASK_ID"), "{e}");
    }
}
