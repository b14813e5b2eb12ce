//! The original ENM-MCL JSON layout, so the authors' PyTorch code can train on our data:
//!
//! ```json
//! { "num_beams": 1081, "angle_min": -2.356, "angle_max": 2.356, "angle_res": 0.00436,
//!   "max_range": 30.0,
//!   "scans": [ { "timestamp": 0.025, "pose_gt": [x, y, yaw], "odom_reading": [x, y, yaw],
//!                "range_reading": [r0, r1, ...] } ] }
//! ```
//!
//! `odom_reading` may be absent (the original training loader reads only `pose_gt` and
//! `range_reading`). Reading checks the beam geometry ([`EnmDataset::validate`]).
//!
//! Units: seconds, metres, radians. `pose_gt` is the true pose of `base_link` in `map`,
//! `odom_reading` the odometry pose of `base_link` in `odom`; beam `i` points at
//! `angle_min + i * angle_res` in the laser frame.
//!
//! Invalid ranges: JSON has no Inf or NaN. On write, every range that is not a finite number
//! `>= 0` (REP 117's `+inf` "no return" and NaN "invalid") becomes `0.0`. The original training
//! code drops returns that are `0` or `>= max_range`, so such beams are dropped there as they
//! should be. On read, `null` entries (what other JSON writers emit for NaN) also read as `0.0`.

use std::path::Path;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::error::LogError;

/// Most beams per scan a dataset may declare (as the simulator's LiDAR).
pub const MAX_BEAMS: usize = 100_000;

/// The whole dataset: beam geometry and the scans.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnmDataset {
    /// Beams per scan.
    pub num_beams: usize,
    /// Angle of the first beam in the laser frame (rad).
    pub angle_min: f64,
    /// Angle of the last beam (rad).
    pub angle_max: f64,
    /// Angle between beams (rad).
    pub angle_res: f64,
    /// Maximum sensor range (m).
    pub max_range: f64,
    /// The scans, in time order.
    pub scans: Vec<EnmScan>,
}

/// One scan with its poses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnmScan {
    /// Time (s).
    pub timestamp: f64,
    /// True pose of `base_link` in `map`: [x (m), y (m), yaw (rad)].
    pub pose_gt: [f64; 3],
    /// Odometry pose of `base_link` in `odom`: [x (m), y (m), yaw (rad)].
    /// Optional on read: the original training loader uses only `pose_gt`
    /// and `range_reading`, and files without odometry are valid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub odom_reading: Option<[f64; 3]>,
    /// Ranges (m), `num_beams` of them; 0.0 marks a dropped (invalid / no-return) beam.
    #[serde(serialize_with = "ser_ranges", deserialize_with = "de_ranges")]
    pub range_reading: Vec<f32>,
}

/// The value written for a range: itself if finite and non-negative, else 0.0 ("drop").
pub fn sanitize_range(r: f32) -> f32 {
    if r.is_finite() && r >= 0.0 { r } else { 0.0 }
}

fn ser_ranges<S: Serializer>(v: &[f32], s: S) -> Result<S::Ok, S::Error> {
    s.collect_seq(v.iter().map(|&r| sanitize_range(r)))
}

fn de_ranges<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f32>, D::Error> {
    let v: Vec<Option<f32>> = Vec::deserialize(d)?;
    Ok(v.into_iter().map(|r| r.unwrap_or(0.0)).collect())
}

impl EnmScan {
    /// A scan from raw ranges (REP 117 values allowed; they are sanitized when written).
    pub fn new(timestamp: f64, pose_gt: [f64; 3], odom_reading: [f64; 3], ranges: &[f32]) -> Self {
        Self {
            timestamp,
            pose_gt,
            odom_reading: Some(odom_reading),
            range_reading: ranges.to_vec(),
        }
    }
}

impl EnmDataset {
    /// Beam angle `i` in the laser frame (rad).
    pub fn beam_angle(&self, i: usize) -> f64 {
        self.angle_min + i as f64 * self.angle_res
    }

    /// Checks the beam geometry and every scan: `angle_min`, `angle_max`,
    /// `angle_res` and `max_range` finite; `angle_res > 0`; `max_range > 0`;
    /// `1 <= num_beams <= MAX_BEAMS`; the beams spanning the field of view
    /// (`angle_min + (num_beams - 1) * angle_res` within one `angle_res` of
    /// `angle_max`); each scan with `num_beams` ranges and finite poses.
    pub fn validate(&self) -> Result<(), LogError> {
        let bad = |m: String| Err(LogError::Invalid(format!("ENM dataset: {m}")));
        for (name, v) in [
            ("angle_min", self.angle_min),
            ("angle_max", self.angle_max),
            ("angle_res", self.angle_res),
            ("max_range", self.max_range),
        ] {
            if !v.is_finite() {
                return bad(format!("{name} must be a finite number, got {v}"));
            }
        }
        if self.angle_res <= 0.0 {
            return bad(format!(
                "angle_res must be > 0 rad (the angle between beams), got {}",
                self.angle_res
            ));
        }
        if self.max_range <= 0.0 {
            return bad(format!("max_range must be > 0 m, got {}", self.max_range));
        }
        if self.num_beams == 0 || self.num_beams > MAX_BEAMS {
            return bad(format!(
                "num_beams must be between 1 and {MAX_BEAMS} (logio::enm_json::MAX_BEAMS), got {}",
                self.num_beams
            ));
        }
        let last = self.angle_min + (self.num_beams - 1) as f64 * self.angle_res;
        if (last - self.angle_max).abs() > self.angle_res + 1e-6 {
            return bad(format!(
                "angle_min ({}) + (num_beams - 1) ({}) x angle_res ({}) = {last:.6} rad, but \
                 angle_max is {} rad: the beam geometry is inconsistent (angle_res should be \
                 about {:.6} rad)",
                self.angle_min,
                self.num_beams - 1,
                self.angle_res,
                self.angle_max,
                if self.num_beams > 1 {
                    (self.angle_max - self.angle_min) / (self.num_beams - 1) as f64
                } else {
                    self.angle_res
                }
            ));
        }
        for (i, s) in self.scans.iter().enumerate() {
            if s.range_reading.len() != self.num_beams {
                return Err(LogError::Invalid(format!(
                    "scan {i} (t = {} s) has {} ranges but num_beams is {}",
                    s.timestamp,
                    s.range_reading.len(),
                    self.num_beams
                )));
            }
            let vals = s
                .pose_gt
                .iter()
                .chain(s.odom_reading.iter().flatten())
                .chain([&s.timestamp]);
            if vals.clone().any(|v| !v.is_finite()) {
                return Err(LogError::Invalid(format!(
                    "scan {i} has a non-finite timestamp or pose"
                )));
            }
        }
        Ok(())
    }

    /// Writes the dataset as JSON (atomically). Fails if [`EnmDataset::validate`] fails.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), LogError> {
        self.validate()?;
        let path = path.as_ref();
        crate::fsutil::write_atomically(path, |w| {
            serde_json::to_writer(w, self).map_err(|source| LogError::Json {
                path: path.to_path_buf(),
                source,
            })
        })
    }

    /// Reads and validates a dataset.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, LogError> {
        let path = path.as_ref();
        let f = std::fs::File::open(path).map_err(|source| LogError::Open {
            path: path.to_path_buf(),
            source,
        })?;
        let ds: Self = serde_json::from_reader(std::io::BufReader::new(f)).map_err(|source| {
            LogError::Json {
                path: path.to_path_buf(),
                source,
            }
        })?;
        ds.validate()?;
        Ok(ds)
    }

    /// Serializes to a JSON string (ranges sanitized as documented).
    pub fn to_json_string(&self) -> Result<String, LogError> {
        serde_json::to_string(self).map_err(|source| LogError::Json {
            path: "<memory>".into(),
            source,
        })
    }

    /// Parses and validates a JSON string.
    pub fn from_json_str(s: &str) -> Result<Self, LogError> {
        let ds: Self = serde_json::from_str(s).map_err(|source| LogError::Json {
            path: "<memory>".into(),
            source,
        })?;
        ds.validate()?;
        Ok(ds)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A two-scan dataset of 3 beams from -0.1 to 0.1 rad, with `edit`
    /// applied to its JSON object.
    fn json_with(edit: impl Fn(&mut serde_json::Value)) -> String {
        let mut v = serde_json::json!({
            "num_beams": 3, "angle_min": -0.1, "angle_max": 0.1, "angle_res": 0.1,
            "max_range": 30.0,
            "scans": [
                {"timestamp": 0.0, "pose_gt": [0, 0, 0], "odom_reading": [0, 0, 0],
                 "range_reading": [1.0, 2.0, 3.0]},
                {"timestamp": 0.1, "pose_gt": [0.1, 0, 0], "odom_reading": [0.1, 0, 0],
                 "range_reading": [1.0, 2.0, 3.0]}
            ]
        });
        edit(&mut v);
        v.to_string()
    }

    #[test]
    fn a_consistent_dataset_parses() {
        let d = EnmDataset::from_json_str(&json_with(|_| {})).unwrap();
        assert_eq!(d.scans.len(), 2);
        assert_eq!(d.scans[1].odom_reading, Some([0.1, 0.0, 0.0]));
    }

    #[test]
    fn scans_without_odom_reading_are_accepted_and_written_without_it() {
        let text = json_with(|v| {
            for s in v["scans"].as_array_mut().unwrap() {
                s.as_object_mut().unwrap().remove("odom_reading");
            }
        });
        let d = EnmDataset::from_json_str(&text).unwrap();
        assert!(d.scans.iter().all(|s| s.odom_reading.is_none()));
        assert_eq!(d.scans[0].pose_gt, [0.0, 0.0, 0.0]);
        let back = d.to_json_string().unwrap();
        assert!(!back.contains("odom_reading"), "{back}");
        assert_eq!(EnmDataset::from_json_str(&back).unwrap(), d);
    }

    #[test]
    fn a_bad_angle_res_is_rejected_with_the_reason() {
        for (res, needle) in [
            (serde_json::json!(0.0), "angle_res must be > 0"),
            (serde_json::json!(-0.1), "angle_res must be > 0"),
            (serde_json::json!(0.3), "inconsistent"),
            (serde_json::json!(0.001), "inconsistent"),
        ] {
            let text = json_with(|v| v["angle_res"] = res.clone());
            let e = EnmDataset::from_json_str(&text).unwrap_err().to_string();
            assert!(e.contains(needle), "angle_res {res}: {e}");
        }
        // Non-finite numbers are not JSON; a huge one overflows to infinity.
        let text = json_with(|_| {}).replace("\"angle_res\":0.1", "\"angle_res\":1e999");
        assert!(EnmDataset::from_json_str(&text).is_err());
    }

    #[test]
    fn other_bad_geometry_is_rejected() {
        for (key, value, needle) in [
            ("num_beams", serde_json::json!(0), "num_beams"),
            ("num_beams", serde_json::json!(1_000_000), "num_beams"),
            ("max_range", serde_json::json!(0.0), "max_range"),
        ] {
            let text = json_with(|v| v[key] = value.clone());
            let e = EnmDataset::from_json_str(&text).unwrap_err().to_string();
            assert!(e.contains(needle), "{key} = {value}: {e}");
        }
    }
}
