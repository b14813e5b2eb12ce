//! The original ENM-MCL JSON layout, so the authors' PyTorch code can train on our data:
//!
//! ```json
//! { "num_beams": 1081, "angle_min": -2.356, "angle_max": 2.356, "angle_res": 0.00436,
//!   "max_range": 30.0,
//!   "scans": [ { "timestamp": 0.025, "pose_gt": [x, y, yaw], "odom_reading": [x, y, yaw],
//!                "range_reading": [r0, r1, ...] } ] }
//! ```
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
    pub odom_reading: [f64; 3],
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
            odom_reading,
            range_reading: ranges.to_vec(),
        }
    }
}

impl EnmDataset {
    /// Beam angle `i` in the laser frame (rad).
    pub fn beam_angle(&self, i: usize) -> f64 {
        self.angle_min + i as f64 * self.angle_res
    }

    /// Checks that every scan has `num_beams` ranges and the geometry is finite.
    pub fn validate(&self) -> Result<(), LogError> {
        let geom = [
            self.angle_min,
            self.angle_max,
            self.angle_res,
            self.max_range,
        ];
        if geom.iter().any(|v| !v.is_finite()) {
            return Err(LogError::Invalid(
                "ENM dataset has a non-finite angle_min/angle_max/angle_res/max_range".into(),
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
                .chain(&s.odom_reading)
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
