//! A measured ambiguity of a pose in a world: how many distinct places
//! elsewhere see (with the exact geometry) what the robot sees there.
//!
//! Definition. From the pose, a 270-degree scan of 90 beams (every 3 deg,
//! ranges clipped at [`RANGE_CLIP`] metres) is cast on the world's exact
//! geometry. The same scan is cast from every free point of a
//! [`GRID`]-metre grid over the world (coarser past [`MAX_GRID_POINTS`]) (at least [`CLEARANCE`] from solids)
//! at every [`YAW_STEP_DEG`]-degree heading. The *scan distance* of two
//! scans is the mean absolute difference of their ranges, metres. The
//! grid cannot hit the pose exactly, so the reference is `self`, the
//! smallest scan distance among grid poses within 0.5 m and 12 deg of the
//! pose. A grid pose is a *look-alike* when its scan distance is at most
//! `self + `[`MATCH_SLACK`] and it lies more than [`APART`] metres or 30
//! degrees from the pose. Look-alikes are binned (1 m x 1 m x 30 deg); bins
//! that touch (in x, y or heading) form one place. The figure is the number
//! of places: 0 when the view is unique, about `n - 1` in a row of `n`
//! identical rooms whose view shows nothing that differs.

use std::collections::{BTreeMap, BTreeSet};
use std::f64::consts::TAU;

use sim::{DVec2, World};

/// Grid spacing of the candidate positions, metres (coarser in worlds so
/// large that the grid would pass [`MAX_GRID_POINTS`]).
pub const GRID: f64 = 0.25;
/// Most grid points of one measurement: a larger world gets a coarser grid,
/// so that the measurement stays within seconds.
pub const MAX_GRID_POINTS: f64 = 250_000.0;
/// Heading step of the candidates, degrees.
pub const YAW_STEP_DEG: usize = 6;
/// Ranges are clipped here, metres (so that far walls do not dominate).
pub const RANGE_CLIP: f64 = 10.0;
/// Clearance of a candidate position from every solid, metres.
pub const CLEARANCE: f64 = 0.3;
/// Slack on the scan distance of a look-alike, metres.
pub const MATCH_SLACK: f64 = 0.05;
/// Look-alikes nearer than this to the pose (and within 30 deg) are the
/// pose itself, metres.
pub const APART: f64 = 1.5;

/// What [`ambiguity`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct Ambiguity {
    /// Distinct look-alike places (see the module docs).
    pub places: usize,
    /// The reference scan distance `self`, metres.
    pub self_distance: f64,
    /// Candidate poses compared.
    pub poses: usize,
    /// The candidates most like the pose, best first (at most
    /// [`MOST_SIMILAR`]; look-alikes or not): where a kidnap to the most
    /// similar place puts the robot.
    pub most_similar: Vec<LookAlike>,
}

/// How many of the most similar candidates [`Ambiguity`] keeps.
pub const MOST_SIMILAR: usize = 8;

/// A candidate pose and how like the measured pose it looks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LookAlike {
    /// Position (map frame, metres).
    pub position: DVec2,
    /// Heading (map frame, radians in [0, 2 pi)).
    pub yaw: f64,
    /// Its scan distance from the pose's scan, metres.
    pub scan_distance: f64,
}

/// One-degree ring of clipped ranges around `p` (index = degrees from +x).
fn ring(world: &World, p: DVec2) -> Vec<f64> {
    (0..360)
        .map(|k| {
            let a = (k as f64).to_radians();
            let d = DVec2::new(libm::cos(a), libm::sin(a));
            world
                .geometry
                .ray_cast(p, d, RANGE_CLIP)
                .unwrap_or(RANGE_CLIP)
                .min(RANGE_CLIP)
        })
        .collect()
}

/// The 90 beams of a scan facing `yaw_deg` (whole degrees) from a ring.
fn window(ring: &[f64], yaw_deg: i64) -> impl Iterator<Item = f64> + '_ {
    (0..90).map(move |j| ring[(yaw_deg - 135 + 3 * j).rem_euclid(360) as usize])
}

fn scan_distance(a: &[f64], yaw_a: i64, b: &[f64], yaw_b: i64) -> f64 {
    window(a, yaw_a)
        .zip(window(b, yaw_b))
        .map(|(x, y)| (x - y).abs())
        .sum::<f64>()
        / 90.0
}

/// The free candidate positions of a world: a grid of [`GRID`] metres
/// (coarser past [`MAX_GRID_POINTS`]) at least [`CLEARANCE`] from solids.
fn candidate_positions(world: &World) -> Vec<DVec2> {
    let (lo, hi) = world.geometry.bounds();
    let area = (hi.x - lo.x) * (hi.y - lo.y);
    let grid = GRID.max(libm::sqrt(area / MAX_GRID_POINTS));
    let (nx, ny) = (
        ((hi.x - lo.x) / grid) as usize + 1,
        ((hi.y - lo.y) / grid) as usize + 1,
    );
    (0..nx)
        .flat_map(|i| (0..ny).map(move |j| lo + DVec2::new(i as f64, j as f64) * grid))
        .filter(|&q| world.geometry.is_free(q, CLEARANCE))
        .collect()
}

/// Heading difference of two whole-degree yaws, degrees (0 to 180).
fn yaw_gap(a: i64, b: i64) -> i64 {
    (a - b).rem_euclid(360).min((b - a).rem_euclid(360))
}

/// The headings of the candidates, whole degrees.
fn candidate_yaws() -> impl Iterator<Item = i64> {
    (0..360 / YAW_STEP_DEG).map(|s| (s * YAW_STEP_DEG) as i64)
}

/// The ambiguity of `pose` (map frame: position metres, yaw radians) in
/// `world`.
pub fn ambiguity(world: &World, pose: (DVec2, f64)) -> Ambiguity {
    let (p, yaw) = pose;
    let yaw_deg = libm::round(yaw.rem_euclid(TAU).to_degrees()) as i64 % 360;
    let reference = ring(world, p);
    let positions = candidate_positions(world);
    // The reference: the best match among the grid poses at the pose.
    let mut self_distance = f64::INFINITY;
    for &q in positions.iter().filter(|q| q.distance(p) <= 0.5) {
        let r = ring(world, q);
        for y in candidate_yaws().filter(|&y| yaw_gap(y, yaw_deg) <= 12) {
            self_distance = self_distance.min(scan_distance(&reference, yaw_deg, &r, y));
        }
    }
    let cut = self_distance + MATCH_SLACK;
    let mut poses = 0;
    let mut bins = BTreeSet::new();
    let mut best: Vec<LookAlike> = Vec::with_capacity(MOST_SIMILAR + 1);
    for &q in &positions {
        let r = ring(world, q);
        for y in candidate_yaws() {
            if q.distance(p) <= APART && yaw_gap(y, yaw_deg) <= 30 {
                continue;
            }
            poses += 1;
            let d = scan_distance(&reference, yaw_deg, &r, y);
            if d <= cut {
                bins.insert((libm::floor(q.x) as i64, libm::floor(q.y) as i64, y / 30));
            }
            keep_best(
                &mut best,
                LookAlike {
                    position: q,
                    yaw: (y as f64).to_radians(),
                    scan_distance: d,
                },
            );
        }
    }
    Ambiguity {
        places: connected_groups(&bins),
        self_distance,
        poses,
        most_similar: best,
    }
}

/// Inserts `c` into `best` (sorted by scan distance, ties in visiting
/// order) and keeps the first [`MOST_SIMILAR`].
fn keep_best(best: &mut Vec<LookAlike>, c: LookAlike) {
    if best.len() == MOST_SIMILAR && c.scan_distance >= best[MOST_SIMILAR - 1].scan_distance {
        return;
    }
    let at = best.partition_point(|b| b.scan_distance <= c.scan_distance);
    best.insert(at, c);
    best.truncate(MOST_SIMILAR);
}

/// Groups of bins that touch in x, y (8 neighbours) or heading (cyclic, 12
/// bins of 30 deg).
fn connected_groups(bins: &BTreeSet<(i64, i64, i64)>) -> usize {
    let index: BTreeMap<(i64, i64, i64), usize> =
        bins.iter().enumerate().map(|(i, &b)| (b, i)).collect();
    let mut parent: Vec<usize> = (0..bins.len()).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for (&(x, y, h), &i) in &index {
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dh in -1..=1 {
                    let n = (x + dx, y + dy, (h + dh).rem_euclid(12));
                    if let Some(&j) = index.get(&n) {
                        let (a, b) = (root(&mut parent, i), root(&mut parent, j));
                        parent[a] = b;
                    }
                }
            }
        }
    }
    (0..bins.len())
        .filter(|&i| root(&mut parent, i) == i)
        .count()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn touching_bins_form_one_group_across_the_heading_wrap() {
        let set = |v: &[(i64, i64, i64)]| v.iter().copied().collect::<BTreeSet<_>>();
        assert_eq!(connected_groups(&set(&[])), 0);
        assert_eq!(connected_groups(&set(&[(0, 0, 0), (1, 1, 1)])), 1);
        assert_eq!(connected_groups(&set(&[(0, 0, 0), (0, 0, 11)])), 1);
        assert_eq!(
            connected_groups(&set(&[(0, 0, 0), (2, 0, 0), (5, 5, 6)])),
            3
        );
    }

    #[test]
    fn the_most_similar_are_kept_best_first() {
        let mut best = Vec::new();
        for (i, d) in [0.5, 0.1, 0.9, 0.1, 0.3, 0.7, 0.2, 0.8, 0.6, 0.05, 1.0]
            .into_iter()
            .enumerate()
        {
            keep_best(
                &mut best,
                LookAlike {
                    position: DVec2::new(i as f64, 0.0),
                    yaw: 0.0,
                    scan_distance: d,
                },
            );
        }
        let d: Vec<f64> = best.iter().map(|b| b.scan_distance).collect();
        assert_eq!(d, [0.05, 0.1, 0.1, 0.2, 0.3, 0.5, 0.6, 0.7]);
        // Ties keep the order they were seen in.
        assert_eq!(best[1].position.x, 1.0);
        assert_eq!(best[2].position.x, 3.0);
        assert_eq!(yaw_gap(350, 10), 20);
        assert_eq!(yaw_gap(10, 190), 180);
    }

    #[test]
    fn scan_windows_wrap_around_the_ring() {
        let ring: Vec<f64> = (0..360).map(|k| k as f64).collect();
        let w: Vec<f64> = window(&ring, 0).collect();
        assert_eq!(w[0], 225.0);
        assert_eq!(w[45], 0.0);
        assert_eq!(w[89], 132.0);
        assert_eq!(scan_distance(&ring, 10, &ring, 10), 0.0);
    }
}
