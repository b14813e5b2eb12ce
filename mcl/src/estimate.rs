//! Pose estimates from the particle set: AMCL-like clustering (default) or
//! the paper's "mean of the best 80 %".

use nalgebra::{Matrix3, Vector3};

use crate::grid::floor_i64;
use crate::particles::ParticleSet;
use crate::pose::{Pose2, wrap_angle};

/// How the estimate is formed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum EstimatorKind {
    /// Heaviest cluster of connected occupied (x, y, yaw) bins, as AMCL
    /// reports it. Two separated modes never average into a pose between them.
    Clustered,
    /// The paper's estimator: weighted mean of the heaviest `fraction` of the
    /// particles by count (0.8 in the paper). Averages separated modes.
    BestFraction(f64),
}

/// Estimator parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct EstimateConfig {
    /// Estimator.
    pub kind: EstimatorKind,
    /// Bin edge in x and y, metres.
    pub bin_xy: f64,
    /// Bin edge in yaw, radians.
    pub bin_yaw: f64,
    /// `converged` needs the chosen cluster to hold at least this fraction of
    /// the total weight.
    pub converged_weight: f64,
    /// `converged` needs the chosen particles' weighted position std
    /// (sqrt(var_x + var_y)) below this, metres.
    pub converged_std: f64,
}

impl Default for EstimateConfig {
    fn default() -> Self {
        Self {
            kind: EstimatorKind::Clustered,
            bin_xy: 0.5,
            bin_yaw: 10f64.to_radians(),
            converged_weight: 0.8,
            converged_std: 0.3,
        }
    }
}

/// A pose estimate (map frame).
#[derive(Clone, Debug, PartialEq)]
pub struct Estimate {
    /// Weighted mean pose; yaw is the circular mean.
    pub pose: Pose2,
    /// The same as a vector (x m, y m, yaw rad).
    pub mean: Vector3<f64>,
    /// Weighted covariance of (x, y, yaw) around the mean; yaw residuals are
    /// wrapped to (-pi, pi]. Units m^2, m*rad, rad^2.
    pub covariance: Matrix3<f64>,
    /// Number of clusters in the particle set.
    pub n_clusters: usize,
    /// Fraction of the total weight held by the particles the estimate uses.
    pub weight: f64,
    /// sqrt(var_x + var_y) of those particles, metres.
    pub position_std: f64,
    /// `weight >= converged_weight && position_std < converged_std`.
    pub converged: bool,
}

impl Estimate {
    /// The estimate of an empty particle set: origin, huge covariance, not converged.
    pub fn empty() -> Self {
        Self {
            pose: Pose2::identity(),
            mean: Vector3::zeros(),
            covariance: Matrix3::identity() * 1.0e9,
            n_clusters: 0,
            weight: 0.0,
            position_std: f64::INFINITY,
            converged: false,
        }
    }
}

/// Integer (x, y, yaw) bin keys of every particle. The yaw bin wraps around
/// (index in 0..n_yaw_bins).
pub fn bin_keys(p: &ParticleSet, bin_xy: f64, bin_yaw: f64) -> (Vec<(i64, i64, i64)>, i64) {
    let n_yaw = (libm::ceil(2.0 * std::f64::consts::PI / bin_yaw) as i64).max(1);
    let keys = (0..p.len())
        .map(|i| {
            let t = floor_i64((wrap_angle(p.yaw[i]) + std::f64::consts::PI) / bin_yaw);
            (
                floor_i64(p.x[i] / bin_xy),
                floor_i64(p.y[i] / bin_xy),
                t.clamp(0, n_yaw - 1),
            )
        })
        .collect();
    (keys, n_yaw)
}

/// Clusters of connected occupied bins (26-neighbourhood, yaw wrapping).
/// Returns the cluster label of each particle (0..n_clusters) and the count.
pub fn cluster_labels(p: &ParticleSet, bin_xy: f64, bin_yaw: f64) -> (Vec<usize>, usize) {
    let (keys, n_yaw) = bin_keys(p, bin_xy, bin_yaw);
    let mut bins = keys.clone();
    bins.sort_unstable();
    bins.dedup();
    let find_bin = |k: &(i64, i64, i64)| bins.binary_search(k).ok();
    // Union-find over bins.
    let mut parent: Vec<usize> = (0..bins.len()).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for (b, &(x, y, t)) in bins.iter().enumerate() {
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dt in -1..=1 {
                    if dx == 0 && dy == 0 && dt == 0 {
                        continue;
                    }
                    let nt = (t + dt).rem_euclid(n_yaw);
                    if let Some(o) = find_bin(&(x + dx, y + dy, nt)) {
                        let (ra, rb) = (root(&mut parent, b), root(&mut parent, o));
                        if ra != rb {
                            let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
                            parent[hi] = lo;
                        }
                    }
                }
            }
        }
    }
    // Dense labels in order of first bin.
    let mut label_of_root = vec![usize::MAX; bins.len()];
    let mut n = 0;
    let mut bin_label = vec![0usize; bins.len()];
    for (b, label) in bin_label.iter_mut().enumerate() {
        let r = root(&mut parent, b);
        if label_of_root[r] == usize::MAX {
            label_of_root[r] = n;
            n += 1;
        }
        *label = label_of_root[r];
    }
    let labels = keys
        .iter()
        .map(|k| bin_label[find_bin(k).unwrap_or(0)])
        .collect();
    (labels, n)
}

/// Weighted mean (circular for yaw) and covariance of the particles `idx`
/// with linear weights `w`. Returns (mean, covariance, total weight).
pub fn weighted_stats(p: &ParticleSet, idx: &[usize], w: &[f64]) -> (Pose2, Matrix3<f64>, f64) {
    let total: f64 = idx.iter().map(|&i| w[i]).sum();
    let uniform = !(total.is_finite() && total > 0.0);
    let wt = |i: usize| {
        if uniform {
            1.0 / idx.len().max(1) as f64
        } else {
            w[i] / total
        }
    };
    let (mut mx, mut my, mut sn, mut cs) = (0.0, 0.0, 0.0, 0.0);
    for &i in idx {
        let a = wt(i);
        mx += a * p.x[i];
        my += a * p.y[i];
        sn += a * libm::sin(p.yaw[i]);
        cs += a * libm::cos(p.yaw[i]);
    }
    let myaw = if sn == 0.0 && cs == 0.0 {
        0.0
    } else {
        libm::atan2(sn, cs)
    };
    let mut cov = Matrix3::zeros();
    for &i in idx {
        let a = wt(i);
        let r = Vector3::new(p.x[i] - mx, p.y[i] - my, wrap_angle(p.yaw[i] - myaw));
        cov += a * r * r.transpose();
    }
    (
        Pose2::new(mx, my, myaw),
        cov,
        if uniform { 0.0 } else { total },
    )
}

/// Computes the estimate of a normalized particle set.
pub fn estimate(p: &ParticleSet, cfg: &EstimateConfig) -> Estimate {
    if p.is_empty() {
        return Estimate::empty();
    }
    let w = p.weights();
    let total: f64 = w.iter().sum();
    let (labels, n_clusters) = cluster_labels(p, cfg.bin_xy, cfg.bin_yaw);
    let idx: Vec<usize> = match cfg.kind {
        EstimatorKind::Clustered => {
            let mut cw = vec![0.0; n_clusters];
            for (i, &l) in labels.iter().enumerate() {
                cw[l] += w[i];
            }
            let mut best = 0;
            for (l, &v) in cw.iter().enumerate() {
                if v > cw[best] {
                    best = l;
                }
            }
            (0..p.len()).filter(|&i| labels[i] == best).collect()
        }
        EstimatorKind::BestFraction(f) => {
            let f = if f.is_finite() {
                f.clamp(0.0, 1.0)
            } else {
                1.0
            };
            let k = (libm::ceil(f * p.len() as f64) as usize).clamp(1, p.len());
            let mut order = p.indices_by_weight();
            order.truncate(k);
            order
        }
    };
    let (mut pose, covariance, wsum) = weighted_stats(p, &idx, &w);
    let weight = if total > 0.0 { wsum / total } else { 0.0 };
    let position_std = libm::sqrt((covariance[(0, 0)] + covariance[(1, 1)]).max(0.0));
    if cfg.kind == EstimatorKind::Clustered && position_std >= cfg.converged_std {
        pose = mode_pose(p, &idx, &w, cfg);
    }
    Estimate {
        pose,
        mean: Vector3::new(pose.x, pose.y, pose.yaw),
        covariance,
        n_clusters,
        weight,
        position_std,
        converged: weight >= cfg.converged_weight && position_std < cfg.converged_std,
    }
}

/// The pose of a wide cluster's mode: the weighted mean of its particles in
/// the heaviest (x, y, yaw) bin and the 26 bins around it. A cluster wider
/// than `converged_std` (e.g. a band of look-alike poses along a corridor)
/// has a mean that may lie far from any of its particles; the mode is a pose
/// the particles support. The covariance stays that of the whole cluster.
fn mode_pose(p: &ParticleSet, idx: &[usize], w: &[f64], cfg: &EstimateConfig) -> Pose2 {
    let (keys, n_yaw) = bin_keys(p, cfg.bin_xy, cfg.bin_yaw);
    let mut bins: Vec<((i64, i64, i64), f64)> = idx.iter().map(|&i| (keys[i], w[i])).collect();
    bins.sort_unstable_by_key(|b| b.0);
    let mut best = (bins[0].0, f64::NEG_INFINITY);
    let mut k = 0;
    while k < bins.len() {
        let key = bins[k].0;
        let mut sum = 0.0;
        while k < bins.len() && bins[k].0 == key {
            sum += bins[k].1;
            k += 1;
        }
        // Ties go to the smallest key (the sort order): deterministic.
        if sum > best.1 {
            best = (key, sum);
        }
    }
    let (bx, by, bt) = best.0;
    let near: Vec<usize> = idx
        .iter()
        .copied()
        .filter(|&i| {
            let (x, y, t) = keys[i];
            let dt = (t - bt).rem_euclid(n_yaw);
            (x - bx).abs() <= 1 && (y - by).abs() <= 1 && (dt <= 1 || dt == n_yaw - 1)
        })
        .collect();
    weighted_stats(p, &near, w).0
}
