//! The estimate to score: its poses, from a TUM file or a pose topic of a
//! bag, and where its declared convergence comes from.

use super::{CONVERGED_STD_M, DEFAULT_RECORDING_TOPIC, OWN_FLAG_TOPIC, POSE_TYPES};
use anyhow::{Context, Result, bail};
use indicatif::ProgressBar;
use logio::msg::{BoolMsg, Odometry, PoseStamped, PoseWithCovarianceStamped, same_type_name};
use logio::{BagReader, TumPose};
use mcl::Pose2;
use std::path::Path;

/// One pose of the estimate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EstimatePose {
    /// Stamp of the pose (header stamp or TUM time), nanoseconds.
    pub stamp_ns: u64,
    /// Log time of its message, nanoseconds (0 for TUM).
    pub log_ns: u64,
    /// Pose of base_link in map (metres, radians).
    pub pose: Pose2,
    /// `sqrt(var_x + var_y)` of the message's covariance, metres (`None`:
    /// no covariance, or all zero).
    pub position_std: Option<f64>,
    /// Declared converged (filled in by [`apply_declared`]).
    pub declared: bool,
}

/// Where declared convergence came from.
#[derive(Clone, Debug, PartialEq)]
pub enum DeclaredSource {
    /// The localizer's own flag topic.
    Flag(String),
    /// The pose covariance and [`CONVERGED_STD_M`].
    Covariance,
    /// Nothing carries it.
    Unavailable,
}

impl DeclaredSource {
    /// Human-readable description (printed and written to `score.json`).
    pub fn describe(&self) -> String {
        match self {
            Self::Flag(t) => format!("the localizer's flag on {t}"),
            Self::Covariance => {
                format!("the pose covariance: sqrt(var_x + var_y) < {CONVERGED_STD_M} m")
            }
            Self::Unavailable => "not available (no flag topic, no covariance)".into(),
        }
    }
}

/// One decoded pose message: stamp (ns), pose, covariance position std.
type Decoded = (u64, Pose2, Option<f64>);

/// Decodes a pose message of any accepted type.
pub(super) fn decode_pose(raw: &logio::bag::RawMessage, type_name: &str) -> Result<Decoded> {
    let (stamp, (x, y, yaw), cov) = if same_type_name(type_name, "nav_msgs/msg/Odometry") {
        let m: Odometry = raw.decode()?;
        let c = m.pose.covariance;
        (m.header.stamp, m.pose.pose.to_planar(), Some((c[0], c[7])))
    } else if same_type_name(type_name, "geometry_msgs/msg/PoseWithCovarianceStamped") {
        let m: PoseWithCovarianceStamped = raw.decode()?;
        let c = m.pose.covariance;
        (m.header.stamp, m.pose.pose.to_planar(), Some((c[0], c[7])))
    } else {
        let m: PoseStamped = raw.decode()?;
        (m.header.stamp, m.pose.to_planar(), None)
    };
    let std = cov
        .filter(|&(vx, vy)| vx != 0.0 || vy != 0.0)
        .map(|(vx, vy)| position_std(vx, vy));
    Ok((stamp.to_nanos(), Pose2::new(x, y, yaw), std))
}

/// `sqrt(var_x + var_y)`, metres; NaN for a negative or non-finite variance.
pub fn position_std(var_x: f64, var_y: f64) -> f64 {
    if var_x.is_finite() && var_y.is_finite() && var_x >= 0.0 && var_y >= 0.0 {
        (var_x + var_y).sqrt()
    } else {
        f64::NAN
    }
}

/// Every pose on `topic` in log order; the type must be one of [`POSE_TYPES`].
pub(super) fn read_poses(
    bag: &BagReader,
    topic: &str,
    bar: &ProgressBar,
) -> Result<Vec<EstimatePose>> {
    let info = bag.require_topic(topic, None)?;
    let type_name = info.type_name.clone();
    let known = [
        "nav_msgs/msg/Odometry",
        "geometry_msgs/msg/PoseWithCovarianceStamped",
    ];
    if !known.iter().any(|k| same_type_name(&type_name, k))
        && !same_type_name(&type_name, "geometry_msgs/msg/PoseStamped")
    {
        bail!(
            "{}: topic {topic} has type {type_name}; a pose topic must be {POSE_TYPES}",
            bag.path().display()
        );
    }
    let mut out = Vec::new();
    for raw in bag.messages_on(&[topic])? {
        let raw = raw?;
        bar.inc(1);
        let (stamp_ns, pose, position_std) = decode_pose(&raw, &type_name)
            .with_context(|| format!("{}: decoding {topic}", bag.path().display()))?;
        if pose.is_finite() {
            out.push(EstimatePose {
                stamp_ns,
                log_ns: raw.log_time_ns,
                pose,
                position_std,
                declared: false,
            });
        }
    }
    Ok(out)
}

/// A TUM estimate (no covariance: declared convergence is not available).
pub(super) fn read_tum_estimate(path: &Path) -> Result<Vec<EstimatePose>> {
    let poses: Vec<TumPose> = logio::tum::load_tum(path)?;
    let est = poses
        .iter()
        .map(|p| {
            let (x, y, yaw) = p.to_planar();
            EstimatePose {
                stamp_ns: p.stamp_ns,
                log_ns: 0,
                pose: Pose2::new(x, y, yaw),
                position_std: None,
                declared: false,
            }
        })
        .filter(|p| p.pose.is_finite())
        .collect();
    Ok(sorted_unique(est))
}

/// A bag estimate and where its declared convergence comes from.
pub(super) fn read_bag_estimate(
    bag: &BagReader,
    path: &Path,
    topic: &str,
    flag_topic: Option<&str>,
    bar: &ProgressBar,
) -> Result<(Vec<EstimatePose>, DeclaredSource)> {
    if bag.topic(topic).is_none() {
        bail!(
            "{} has no estimate topic {topic}; choose one with --topic ({POSE_TYPES}). Its \
             topics:\n{}",
            path.display(),
            bag.describe_topics()
        );
    }
    let mut est = read_poses(bag, topic, bar)?;
    let flag_topic = match flag_topic {
        Some(t) => Some(t.to_string()),
        None if topic == DEFAULT_RECORDING_TOPIC && bag.topic(OWN_FLAG_TOPIC).is_some() => {
            Some(OWN_FLAG_TOPIC.to_string())
        }
        None => None,
    };
    let declared = match flag_topic {
        Some(t) => {
            bag.require_topic(&t, Some("std_msgs/msg/Bool"))?;
            let flags: Vec<(u64, bool)> = bag
                .read_topic::<BoolMsg>(&t)?
                .into_iter()
                .map(|(log, m)| (log, m.data))
                .collect();
            apply_flags(&mut est, &flags);
            DeclaredSource::Flag(t)
        }
        None if est.iter().any(|e| e.position_std.is_some()) => {
            for e in &mut est {
                e.declared = declared_by_covariance(e.position_std);
            }
            DeclaredSource::Covariance
        }
        None => DeclaredSource::Unavailable,
    };
    Ok((sorted_unique(est), declared))
}

/// The covariance rule: declared while `sqrt(var_x + var_y)` is below
/// [`CONVERGED_STD_M`] (never for a NaN spread or a pose without covariance).
pub fn declared_by_covariance(position_std: Option<f64>) -> bool {
    position_std.is_some_and(|s| s < CONVERGED_STD_M)
}

/// Sets each pose's flag to the latest flag logged at or before the pose's
/// message (`flags` in log order; no flag yet: not declared).
pub fn apply_flags(est: &mut [EstimatePose], flags: &[(u64, bool)]) {
    for e in est {
        let n = flags.partition_point(|f| f.0 <= e.log_ns);
        e.declared = n > 0 && flags[n - 1].1;
    }
}

/// Sorted by stamp; of several poses with one stamp the last one logged is kept.
pub fn sorted_unique(mut est: Vec<EstimatePose>) -> Vec<EstimatePose> {
    est.sort_by_key(|e| e.stamp_ns);
    est.reverse();
    est.dedup_by_key(|e| e.stamp_ns);
    est.reverse();
    est
}

pub(super) fn open_bag(path: &Path, what: &str) -> Result<BagReader> {
    let bag =
        BagReader::open(path).with_context(|| format!("opening {what} {}", path.display()))?;
    for w in bag.warnings() {
        eprintln!("warning: {w}");
    }
    Ok(bag)
}
