//! Pose estimates from the particle set: AMCL-like clustering (default) or
//! the paper's "mean of the best 80 %".

use nalgebra::{Matrix3, Vector3};

use crate::bins::{BinKey, BinMap, rank_keys};
use crate::grid::floor_i64;
use crate::particles::{ParticleSet, map_index};
use crate::trig::sin_cos_each_par;
use crate::{Pose2, wrap_angle};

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
    let keys = map_index(p.len(), |i| {
        let t = floor_i64((wrap_angle(p.yaw[i]) + std::f64::consts::PI) / bin_yaw);
        (
            floor_i64(p.x[i] / bin_xy),
            floor_i64(p.y[i] / bin_xy),
            t.clamp(0, n_yaw - 1),
        )
    });
    (keys, n_yaw)
}

/// Clusters of connected occupied bins (26-neighbourhood, yaw wrapping).
/// Returns the cluster label of each particle (0..n_clusters) and the count.
/// Labels are dense, in ascending order of each cluster's smallest bin key.
pub fn cluster_labels(p: &ParticleSet, bin_xy: f64, bin_yaw: f64) -> (Vec<usize>, usize) {
    let (keys, n_yaw) = bin_keys(p, bin_xy, bin_yaw);
    labels_of_bins(&keys, n_yaw)
}

/// [`cluster_labels`] of the particles in the bins `keys` (of
/// [`bin_keys`], with `n_yaw` yaw bins).
fn labels_of_bins(keys: &[BinKey], n_yaw: i64) -> (Vec<usize>, usize) {
    // The distinct bins in ascending key order, and each one's slot.
    let (bins, rank) = rank_keys(keys);
    let slot: BinMap = bins
        .iter()
        .enumerate()
        .map(|(b, k)| (*k, b as u32))
        .collect();
    // Union-find over bins. Adjacency is symmetric, so the 13 neighbours
    // that come after a bin in (dx, dy, dt) order give the same partition as
    // all 26.
    let mut parent: Vec<usize> = (0..bins.len()).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for (b, &(x, y, t)) in bins.iter().enumerate() {
        for (dx, dy, dt) in FORWARD_NEIGHBOURS {
            let nt = (t + dt).rem_euclid(n_yaw);
            if let Some(&o) = slot.get(&(x + dx, y + dy, nt)) {
                let (ra, rb) = (root(&mut parent, b), root(&mut parent, o as usize));
                if ra != rb {
                    let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
                    parent[hi] = lo;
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
    let labels = map_index(keys.len(), |i| bin_label[rank[i] as usize]);
    (labels, n)
}

/// The offsets `(dx, dy, dt)` in {-1, 0, 1}^3 that come after (0, 0, 0) in
/// lexicographic order: one of each pair of opposite neighbours.
const FORWARD_NEIGHBOURS: [(i64, i64, i64); 13] = {
    let mut out = [(0, 0, 0); 13];
    let mut k = 0;
    let mut code = 14; // (0, 0, 0) is code 13 of 0..27
    while code < 27 {
        out[k] = (code / 9 - 1, (code / 3) % 3 - 1, code % 3 - 1);
        k += 1;
        code += 1;
    }
    out
};

/// Weighted mean (circular for yaw) and covariance of the particles `idx`
/// with linear weights `w`. Returns (mean, covariance, total weight).
pub fn weighted_stats(p: &ParticleSet, idx: &[usize], w: &[f64]) -> (Pose2, Matrix3<f64>, f64) {
    // The per-particle functions in parallel, every sum in index order.
    let yaws = map_index(idx.len(), |k| p.yaw[idx[k]]);
    let (mut sin, mut cos) = (vec![0.0; idx.len()], vec![0.0; idx.len()]);
    sin_cos_each_par(&yaws, &mut sin, &mut cos);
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
    for (k, &i) in idx.iter().enumerate() {
        let a = wt(i);
        mx += a * p.x[i];
        my += a * p.y[i];
        sn += a * sin[k];
        cs += a * cos[k];
    }
    let myaw = if sn == 0.0 && cs == 0.0 {
        0.0
    } else {
        libm::atan2(sn, cs)
    };
    let dyaw = map_index(idx.len(), |k| wrap_angle(p.yaw[idx[k]] - myaw));
    let mut cov = Matrix3::zeros();
    for (&i, &dyaw) in idx.iter().zip(&dyaw) {
        let a = wt(i);
        let r = Vector3::new(p.x[i] - mx, p.y[i] - my, dyaw);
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
    let (keys, n_yaw) = bin_keys(p, cfg.bin_xy, cfg.bin_yaw);
    let (labels, n_clusters) = labels_of_bins(&keys, n_yaw);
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
        pose = mode_pose(p, (&keys, n_yaw), &idx, &w);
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
/// `bins`: every particle's bin and the yaw bin count ([`bin_keys`]); `idx`
/// the cluster's particles; `w` every particle's linear weight.
fn mode_pose(p: &ParticleSet, bins: (&[BinKey], i64), idx: &[usize], w: &[f64]) -> Pose2 {
    let (keys, n_yaw) = bins;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{gaussian, rng_from_seed, uniform};

    /// Brute force: two particles are in one cluster when a chain of
    /// occupied bins, each within one bin of the next in x, y and (wrapped)
    /// yaw, joins their bins. Labels are numbered by each cluster's smallest
    /// bin key.
    fn labels_by_brute_force(p: &ParticleSet, bin_xy: f64, bin_yaw: f64) -> Vec<usize> {
        let (keys, n_yaw) = bin_keys(p, bin_xy, bin_yaw);
        let mut bins = keys.clone();
        bins.sort_unstable();
        bins.dedup();
        let near = |a: &BinKey, b: &BinKey| {
            let dt = (a.2 - b.2).rem_euclid(n_yaw);
            (a.0 - b.0).abs() <= 1 && (a.1 - b.1).abs() <= 1 && (dt <= 1 || dt == n_yaw - 1)
        };
        let mut comp = vec![usize::MAX; bins.len()];
        let mut n = 0;
        for start in 0..bins.len() {
            if comp[start] != usize::MAX {
                continue;
            }
            comp[start] = n;
            let mut stack = vec![start];
            while let Some(b) = stack.pop() {
                for o in 0..bins.len() {
                    if comp[o] == usize::MAX && near(&bins[b], &bins[o]) {
                        comp[o] = n;
                        stack.push(o);
                    }
                }
            }
            n += 1;
        }
        keys.iter()
            .map(|k| comp[bins.binary_search(k).unwrap()])
            .collect()
    }

    #[test]
    fn cluster_labels_match_a_brute_force_flood_fill() {
        for seed in 0..40u64 {
            let mut rng = rng_from_seed(seed);
            let mut p = ParticleSet::default();
            // A few blobs of different sizes plus scattered particles, some
            // across the yaw wrap.
            let blobs = 1 + seed as usize % 5;
            for b in 0..blobs {
                let (cx, cy) = (3.0 * b as f64 - 4.0, 1.5 * (b % 3) as f64);
                let cyaw = std::f64::consts::PI * (1.0 - 0.4 * b as f64);
                let spread = 0.1 + 0.3 * (seed % 3) as f64;
                for _ in 0..(50 + 40 * b) {
                    let yaw = wrap_angle(cyaw + 0.4 * gaussian(&mut rng));
                    p.push(
                        Pose2::new(
                            cx + spread * gaussian(&mut rng),
                            cy + spread * gaussian(&mut rng),
                            yaw,
                        ),
                        0.0,
                    );
                }
            }
            for _ in 0..(seed as usize * 3) {
                let u = |r: &mut crate::rng::McRng| 20.0 * uniform(r) - 10.0;
                let yaw = std::f64::consts::PI * (2.0 * uniform(&mut rng) - 1.0);
                p.push(Pose2::new(u(&mut rng), u(&mut rng), yaw), 0.0);
            }
            let bin_yaw = [10f64.to_radians(), 2.5, 7.0][seed as usize % 3];
            let (fast, n) = cluster_labels(&p, 0.5, bin_yaw);
            let slow = labels_by_brute_force(&p, 0.5, bin_yaw);
            assert_eq!(fast, slow, "seed {seed}");
            assert_eq!(n, slow.iter().max().map_or(0, |m| m + 1), "seed {seed}");
        }
    }

    /// [`weighted_stats`] as it reads, one particle at a time.
    fn stats_one_by_one(p: &ParticleSet, idx: &[usize], w: &[f64]) -> (Pose2, Matrix3<f64>) {
        let total: f64 = idx.iter().map(|&i| w[i]).sum();
        let (mut mx, mut my, mut sn, mut cs) = (0.0, 0.0, 0.0, 0.0);
        for &i in idx {
            let a = w[i] / total;
            mx += a * p.x[i];
            my += a * p.y[i];
            sn += a * libm::sin(p.yaw[i]);
            cs += a * libm::cos(p.yaw[i]);
        }
        let myaw = libm::atan2(sn, cs);
        let mut cov = Matrix3::zeros();
        for &i in idx {
            let a = w[i] / total;
            let r = Vector3::new(p.x[i] - mx, p.y[i] - my, wrap_angle(p.yaw[i] - myaw));
            cov += a * r * r.transpose();
        }
        (Pose2::new(mx, my, myaw), cov)
    }

    #[test]
    fn the_estimate_of_a_large_set_is_the_same_bits_at_any_thread_count() {
        // 30,000 particles (the per-particle work runs in parallel) in three
        // wide blobs: the heaviest cluster is wider than `converged_std`, so
        // the mode's bins are searched too.
        let mut rng = rng_from_seed(5);
        let mut p = ParticleSet::default();
        for i in 0..30_000 {
            let b = (i % 3) as f64;
            let yaw = wrap_angle(3.0 - 2.0 * b + 0.5 * gaussian(&mut rng));
            let (x, y) = (4.0 * b + 0.8 * gaussian(&mut rng), 0.8 * gaussian(&mut rng));
            p.push(Pose2::new(x, y, yaw), -0.3 * b - 0.1 * uniform(&mut rng));
        }
        p.normalize();
        let cfg = EstimateConfig::default();
        let bits = |e: &Estimate| format!("{e:?}");
        let at = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| (estimate(&p, &cfg), cluster_labels(&p, 0.5, 0.2)))
        };
        let (one, labels) = at(1);
        assert!(one.position_std >= cfg.converged_std, "{one:?}");
        for threads in [2, 3] {
            let (e, l) = at(threads);
            assert_eq!(bits(&e), bits(&one), "{threads} threads");
            assert_eq!(l, labels, "{threads} threads");
        }
        let w = p.weights();
        let all: Vec<usize> = (0..p.len()).collect();
        let (pose, cov, _) = weighted_stats(&p, &all, &w);
        let (want_pose, want_cov) = stats_one_by_one(&p, &all, &w);
        assert_eq!(
            format!("{pose:?} {cov:?}"),
            format!("{want_pose:?} {want_cov:?}")
        );
    }

    #[test]
    fn forward_neighbours_are_one_of_each_opposite_pair() {
        let mut all: Vec<(i64, i64, i64)> = FORWARD_NEIGHBOURS.to_vec();
        all.extend(FORWARD_NEIGHBOURS.iter().map(|&(a, b, c)| (-a, -b, -c)));
        all.sort_unstable();
        all.dedup();
        assert_eq!(all.len(), 26);
        assert!(!all.contains(&(0, 0, 0)));
    }
}
