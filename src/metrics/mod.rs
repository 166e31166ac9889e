//! One run's metrics (MODEL.md, "Metrics of one run"): [`Metric`], the one
//! declaration every list of metrics comes from (the [`Metrics`] fields, the
//! table columns and their types, the chunk codec, the did-you-mean lists,
//! the docs table check), and the on-the-fly [`Tracker`] that measures them.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

mod tracker;

pub use tracker::{JOINT3_SETTLE_TOL, Tracker, TrackerSettings};

/// What a metric measures, which fixes how it is stored and printed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MetricKind {
    /// A time (s).
    Time,
    /// A force (N).
    Force,
    /// A percentage (%).
    Percent,
    /// A joint angle (°).
    Angle,
    /// A joint length (mm).
    Length,
    /// A count of events (stored as `u32`).
    Count,
}

/// Declares the metrics once: each line is the `Metric` variant, the
/// `Metrics` field (and table column) name, its Rust type (`f64`, or `u32`
/// for a count), unit and kind, after its doc comment.
macro_rules! metrics {
    ($( $(#[doc = $doc:expr])+ $variant:ident $field:ident : $ty:ident, $unit:expr, $kind:ident; )+) => {
        /// A metric of one run, in table-column order.
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        pub enum Metric {
            $( $(#[doc = $doc])+ $variant, )+
        }

        /// Every metric, in table-column order.
        const ALL: &[Metric] = &[$(Metric::$variant),+];

        impl Metric {
            /// Every metric, in table-column order.
            pub const ALL: &'static [Metric] = ALL;

            /// The metric's name: its `Metrics` field and table column.
            pub const fn name(self) -> &'static str {
                match self { $(Metric::$variant => stringify!($field)),+ }
            }

            /// Its unit (`s`, `N`, `%`, `°`, `mm`, `count`).
            pub const fn unit(self) -> &'static str {
                match self { $(Metric::$variant => $unit),+ }
            }

            /// What it measures.
            pub const fn kind(self) -> MetricKind {
                match self { $(Metric::$variant => MetricKind::$kind),+ }
            }

            /// Its one-line meaning (the field's doc).
            pub fn doc(self) -> String {
                match self { $(Metric::$variant => [$($doc),+].map(str::trim).join(" ")),+ }
            }
        }

        /// The metrics of one run. `None` where a metric does not exist for
        /// the run (never touched, never settled, never engaged) and for every
        /// metric of a run that did not complete.
        #[derive(Clone, Debug, Default, PartialEq, Serialize)]
        pub struct Metrics {
            $( $(#[doc = $doc])+ pub $field: Option<$ty>, )+
        }

        impl Metrics {
            /// The value of `metric` as `f64` (a count converted exactly).
            pub fn get(&self, metric: Metric) -> Option<f64> {
                match metric { $(Metric::$variant => self.$field.map(f64::from)),+ }
            }

            /// Sets `metric` (a count rounded to the nearest integer).
            pub fn set(&mut self, metric: Metric, value: Option<f64>) {
                match metric { $(Metric::$variant => self.$field = value.map(<$ty as Value>::from_f64)),+ }
            }
        }
    };
}

/// The two storage types of a metric.
trait Value {
    fn from_f64(v: f64) -> Self;
}

impl Value for f64 {
    fn from_f64(v: f64) -> f64 {
        v
    }
}

impl Value for u32 {
    fn from_f64(v: f64) -> u32 {
        v.round() as u32
    }
}

metrics! {
    /// First time the true normal force is positive.
    ContactTime contact_time: f64, "s", Time;
    /// Control sample at which the force loop latched.
    EngageTime engage_time: f64, "s", Time;
    /// From first contact until `f_n` first reaches 90 % of `F_d`.
    RiseTime rise_time: f64, "s", Time;
    /// Largest true normal force; 0 for a run that never touches the wall
    /// (its overshoot is then −100 %).
    PeakForce peak_force: f64, "N", Force;
    /// `(peak_force − F_d) / F_d`.
    OvershootPct overshoot_pct: f64, "%", Percent;
    /// From first contact to the last entry into the settling band, if the
    /// force stays in the band to the end.
    SettlingTime settling_time: f64, "s", Time;
    /// Mean of `f_n − F_d` over the final window.
    SsErrorMean ss_error_mean: f64, "N", Force;
    /// RMS of `f_n − F_d` over the final window.
    SsErrorRms ss_error_rms: f64, "N", Force;
    /// Largest `|f_n − F_d|` over the final window.
    SsErrorMaxAbs ss_error_max_abs: f64, "N", Force;
    /// Largest `|θ1 − θ1_ref|` after `joint_error_skip`.
    Joint1ErrorMaxDeg joint1_error_max_deg: f64, "°", Angle;
    /// Largest `|d2 − d2_ref|` after `joint_error_skip`.
    Joint2ErrorMaxMm joint2_error_max_mm: f64, "mm", Length;
    /// Largest `|θ3 − θ3_ref|` after `joint_error_skip`.
    Joint3ErrorMaxDeg joint3_error_max_deg: f64, "°", Angle;
    /// Time from which `|θ3 − θ3_ref|` stays within 0.1° to the end.
    Joint3SettleTime joint3_settle_time: f64, "s", Time;
    /// Times contact was lost after first contact.
    ContactLosses contact_losses: u32, "count", Count;
}

/// Names of the metrics, in table-column order.
pub const METRIC_NAMES: [&str; ALL.len()] = {
    let mut names = [""; ALL.len()];
    let mut i = 0;
    while i < ALL.len() {
        names[i] = ALL[i].name();
        i += 1;
    }
    names
};

impl Metric {
    /// The metric called `name`.
    pub fn from_name(name: &str) -> Option<Metric> {
        ALL.iter().copied().find(|m| m.name() == name)
    }

    /// Whether it is a count (a `u32` column).
    pub const fn is_count(self) -> bool {
        matches!(self.kind(), MetricKind::Count)
    }

    /// Its index in table-column order.
    pub fn index(self) -> usize {
        self as usize
    }
}

impl std::fmt::Display for Metric {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Metrics order by name, so maps keyed by metric (tolerance bounds) list
/// them as the study file's TOML tables do.
impl Ord for Metric {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.name().cmp(other.name())
    }
}

impl PartialOrd for Metric {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Serialize for Metric {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for Metric {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Metric, D::Error> {
        let name = String::deserialize(d)?;
        Metric::from_name(&name).ok_or_else(|| {
            serde::de::Error::custom(format!("`{name}` is not a metric (metrics: {})", METRIC_NAMES.join(", ")))
        })
    }
}

impl Metrics {
    /// Metrics from their values by metric (counts rounded), e.g. read back
    /// from a table.
    pub fn from_values(mut value: impl FnMut(Metric) -> Option<f64>) -> Metrics {
        let mut m = Metrics::default();
        for &metric in Metric::ALL {
            m.set(metric, value(metric));
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_round_trip() {
        for (i, &m) in Metric::ALL.iter().enumerate() {
            assert_eq!(m.index(), i);
            assert_eq!(Metric::from_name(m.name()), Some(m));
            assert_eq!(METRIC_NAMES[i], m.name());
            assert!(!m.doc().is_empty());
        }
        assert_eq!(Metric::from_name("diverged"), None);
        assert_eq!(Metric::ALL.iter().filter(|m| m.is_count()).count(), 1);
    }

    #[test]
    fn set_and_get_convert_counts() {
        let mut m = Metrics::default();
        m.set(Metric::ContactLosses, Some(2.0));
        m.set(Metric::PeakForce, Some(12.5));
        assert_eq!(m.contact_losses, Some(2));
        assert_eq!(m.get(Metric::ContactLosses), Some(2.0));
        assert_eq!(m.get(Metric::PeakForce), Some(12.5));
        assert_eq!(m.get(Metric::RiseTime), None);
    }
}
