//! What a scenario run writes: the per-run record (`metrics.json`), its
//! timeline, and the per-scenario summary. The report and the suite tools
//! read only these files, so a results directory can be moved, merged and
//! reported on elsewhere.
//!
//! Layout of a results directory:
//! ```text
//! <out>/<scenario>/<observation>/seed-<n>/metrics.json   RunRecord
//! <out>/<scenario>/<observation>/seed-<n>/est.tum        estimate (TUM)
//! <out>/<scenario>/<observation>/seed-<n>/gt.tum         ground truth (TUM)
//! <out>/<scenario>/<observation>/seed-<n>/run.mcap       with --record
//! <out>/<scenario>/<observation>/summary.json            ScenarioSummary
//! <out>/suite.json                                       SuiteResult (enmbench test)
//! ```

use crate::metrics::{Frame, RunMetrics};
use serde::{Deserialize, Serialize};

/// One scored scan of a run (the timeline of the report's plots).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TimelinePoint {
    /// Seconds from the start of the run.
    pub t: f64,
    /// Estimate (map frame): x, y metres, yaw radians.
    pub est: [f64; 3],
    /// Ground truth (map frame).
    pub gt: [f64; 3],
    /// Location error, metres.
    pub err_m: f64,
    /// Yaw error, degrees.
    pub err_deg: f64,
    /// Particles during this scan's filter call.
    pub particles: usize,
    /// Wall time of the filter call, seconds (0 when no update ran).
    pub filter_s: f64,
    /// The observation update ran.
    pub updated: bool,
    /// The filter declared convergence.
    pub declared: bool,
    /// Weighted mean normalized log-likelihood of the last update (for the
    /// ENM: -lambda x mean beam cost in metres).
    #[serde(default)]
    pub mean_q: f64,
    /// w_fast / w_slow of the last update (augmented MCL health).
    #[serde(default)]
    pub w_ratio: f64,
    /// Trimmed fit of the heaviest particle at the last update (normalized
    /// log-likelihood; see `mcl::Health::TrimmedBest`); NaN, written as
    /// null, when the model has no per-beam terms.
    #[serde(default = "nan", with = "nan_as_null")]
    pub fit: f64,
}

impl TimelinePoint {
    /// The point of a scored frame: its time, poses, errors and declared
    /// convergence; the filter's figures are left at 0 and the fit NaN.
    pub fn of_frame(f: &Frame) -> Self {
        Self {
            t: f.t,
            est: [f.est.x, f.est.y, f.est.yaw],
            gt: [f.gt.x, f.gt.y, f.gt.yaw],
            err_m: f.location_error(),
            err_deg: f.yaw_error().to_degrees(),
            declared: f.declared,
            fit: f64::NAN,
            ..Self::default()
        }
    }
}

/// One expectation and whether the run met it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Check {
    /// e.g. `converge_within_s`.
    pub name: String,
    /// The limit as written in the scenario.
    pub limit: f64,
    /// The measured value (None: not measurable, e.g. never converged).
    pub value: Option<f64>,
    pub passed: bool,
}

/// Everything about one run of one scenario with one seed and one observation model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    pub scenario: String,
    pub world: String,
    /// `enm`, `likelihood-field` or `exact`.
    pub observation: String,
    pub seed: u64,
    /// Simulated seconds.
    pub duration_s: f64,
    pub metrics: RunMetrics,
    /// Filter rate during global search / tracking / overall, Hz.
    pub global_hz: Option<f64>,
    pub tracking_hz: Option<f64>,
    pub average_hz: Option<f64>,
    /// Kidnap teleport times, seconds.
    pub kidnap_times: Vec<f64>,
    /// Per-run expectations (success_rate_min is checked per scenario).
    pub checks: Vec<Check>,
    pub passed: bool,
    /// Wall seconds of the whole run (simulation + filter).
    pub wall_s: f64,
    /// Filter updates that re-expanded to the global particle count (the
    /// filter judged itself lost).
    #[serde(default)]
    pub reexpansions: usize,
    /// Random particles injected by augmented MCL over the run.
    #[serde(default)]
    pub injected_particles: usize,
    pub timeline: Vec<TimelinePoint>,
}

/// Mean and standard deviation over seeds (population std; 0 for one seed).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MeanStd {
    pub mean: f64,
    pub std: f64,
    /// Values that entered (seeds where the figure exists).
    pub n: usize,
}

impl MeanStd {
    /// Mean and population std of the values; None if empty.
    pub fn of(values: &[f64]) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        Some(Self {
            mean,
            std: var.sqrt(),
            n: values.len(),
        })
    }
}

/// A scenario over all its seeds, for one observation model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScenarioSummary {
    pub scenario: String,
    pub observation: String,
    pub seeds: Vec<u64>,
    /// Paper protocol location RMSE (cm), over seeds.
    pub paper_location_cm: Option<MeanStd>,
    /// Paper protocol yaw RMSE (deg), over seeds.
    pub paper_yaw_deg: Option<MeanStd>,
    /// ATE after true convergence, cm / deg, over seeds that converged.
    pub ate_location_cm: Option<MeanStd>,
    pub ate_yaw_deg: Option<MeanStd>,
    /// True convergence time, s, over seeds that converged.
    pub convergence_s: Option<MeanStd>,
    /// Fraction of seeds with paper-protocol success (RMSE <= 30 cm after 20 s).
    pub success_rate: f64,
    /// Fraction of seeds that met every per-run expectation.
    pub pass_rate: f64,
    pub global_hz: Option<MeanStd>,
    pub tracking_hz: Option<MeanStd>,
    /// success_rate_min from the scenario, if any, and the other scenario-level checks.
    pub checks: Vec<Check>,
    pub passed: bool,
    /// Wall seconds of the scenario's runs (all seeds; mapping and training
    /// excluded).
    #[serde(default)]
    pub wall_s: f64,
    /// Simulated seconds of those runs (duration times seeds).
    #[serde(default)]
    pub simulated_s: f64,
}

impl ScenarioSummary {
    /// Simulated seconds per wall second (0 when unknown).
    pub fn x_real_time(&self) -> f64 {
        if self.wall_s > 0.0 {
            self.simulated_s / self.wall_s
        } else {
            0.0
        }
    }
}

/// `enmbench test` over a suite (or one shard of it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SuiteResult {
    /// `K/N` when sharded.
    pub shard: Option<String>,
    pub scenarios: Vec<ScenarioSummary>,
    pub passed: bool,
    pub wall_s: f64,
}

/// One setting of `enmbench stress`: a particle budget and a random-kidnap rate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StressPoint {
    /// Particles for global localization.
    pub particles: usize,
    /// Random kidnap probability per metre travelled.
    pub kidnap_rate_per_m: f64,
    /// Fraction of seeds with paper-protocol success.
    pub success_rate: f64,
    /// True convergence time over the seeds that converged, s.
    pub convergence_s: Option<MeanStd>,
    /// Fraction of seeds that converged at all (before the first kidnap).
    pub converged_rate: f64,
    /// Kidnaps over all seeds, and the fraction recovered.
    pub kidnaps: usize,
    pub recovered_rate: Option<f64>,
    /// Recovery time over the recovered kidnaps, s.
    pub recovery_s: Option<MeanStd>,
    /// Filter rates, Hz.
    pub global_hz: Option<MeanStd>,
    pub tracking_hz: Option<MeanStd>,
    pub average_hz: Option<MeanStd>,
    pub seeds: Vec<u64>,
}

/// `enmbench stress`: every setting of a sweep (written as `stress.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StressResult {
    pub scenario: String,
    pub observation: String,
    pub points: Vec<StressPoint>,
    pub wall_s: f64,
}

fn nan() -> f64 {
    f64::NAN
}

/// An `f64` written as JSON `null` when it is not finite (serde_json's own
/// choice for NaN) and read back from `null` as NaN.
mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(*v)
        } else {
            s.serialize_none()
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_std_by_hand() {
        let m = MeanStd::of(&[1.0, 2.0, 3.0, 6.0]).unwrap();
        assert_eq!(m.mean, 3.0);
        // deviations -2, -1, 0, 3: var = (4 + 1 + 0 + 9) / 4 = 3.5
        assert!((m.std - 3.5f64.sqrt()).abs() < 1e-12);
        assert_eq!(m.n, 4);
        assert!(MeanStd::of(&[]).is_none());
    }

    #[test]
    fn a_missing_fit_is_written_as_null_and_read_back_as_nan() {
        let p = TimelinePoint {
            t: 1.5,
            fit: f64::NAN,
            ..Default::default()
        };
        let j = serde_json::to_value(p).unwrap();
        assert_eq!(j["fit"], serde_json::Value::Null);
        let back: TimelinePoint = serde_json::from_value(j.clone()).unwrap();
        assert!(back.fit.is_nan());
        assert_eq!(back.t, 1.5);
        let q = TimelinePoint {
            fit: -0.25,
            ..Default::default()
        };
        let back: TimelinePoint = serde_json::from_value(serde_json::to_value(q).unwrap()).unwrap();
        assert_eq!(back.fit, -0.25);
        // Files written before the field existed still load.
        let mut old = j;
        old.as_object_mut().unwrap().remove("fit");
        let back: TimelinePoint = serde_json::from_value(old).unwrap();
        assert!(back.fit.is_nan());
    }
}
