//! Mode-preserving resampling during global search: bins of particles whose
//! weight or fit keeps them live get a floor of particles on top of the
//! proportional draw.

use std::f64::consts::{PI, TAU};

use super::Resampler;
use crate::bins::{BinKey, group_by_rank, rank_keys};
use crate::grid::floor_i64;
use crate::particles::{ParticleSet, exp_each, log_sum_exp, map_index};
use crate::rng::{McRng, gaussians};
use crate::wrap_angle;

/// Mode-preserving resampling during global search.
///
/// Plain resampling gives a mode particles in proportion to its weight, so
/// a mode that is briefly behind (its particles happened to land worse
/// than a look-alike's) loses all of them within a few updates, and no
/// later scan can bring it back. With a floor, the particles are binned
/// (`cell` x `cell` metres x `yaw_bin` radians); every bin whose weight is
/// at least `exp(-log_ratio)` times the heaviest bin's is *live* and gets
/// `min_particles` extra particles, drawn from its own weights, on top of
/// the proportional draw over all particles. Each copy's weight is divided
/// by the expected number of copies of its source (importance weights), so
/// the weights still represent the same belief: only its particles are
/// spread differently. While a live bin lies apart from the heaviest one
/// (neither the same bin nor a neighbour in x, y or yaw), the search does
/// not shrink to tracking. At most half of the particles
/// go to floors (fewer per bin when many bins are live).
///
/// With `fit_margin`, a bin within `exp(-fit_log_ratio)` of the heaviest is
/// also live when its best particle fits the latest scan nearly as well as
/// the best particle of all: its normalized log-likelihood (the per-beam
/// mean, see `ObservationModel::normalized_log_likelihood`) is at most
/// `fit_margin` below the best one. Two rooms that look alike then both
/// stay live while their accumulated weights drift apart (the weights add
/// up a model error and the luck of each room's particle placement at every
/// update;
/// at the paper's lambda of 20 / m a mean beam cost 1 cm worse is 0.2 nats
/// per update, and in the `inhouse` twin north offices the true room fell
/// more than 15 nats behind before the robot reached the corridor, while
/// its best fit stayed within 0.05 nats per beam of the look-alike's), and
/// the search waits for a scan that tells them apart. The cap on the
/// weight keeps a pose that fits every scan a little worse from holding
/// the search forever: along the `long_corridor`, the mirror pose at the
/// far end fitted within 0.05 nats per beam for tens of seconds while its
/// weight fell 36 nats behind.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ModeFloor {
    /// Bin size in x and y, metres.
    pub cell: f64,
    /// Bin size in yaw, radians.
    pub yaw_bin: f64,
    /// A bin is live while `ln(heaviest bin's weight / its weight)` is at
    /// most this.
    pub log_ratio: f64,
    /// Extra particles per live bin.
    pub min_particles: usize,
    /// A bin is also live while its best particle's normalized
    /// log-likelihood of the latest scan is at most this far below the best
    /// particle's (nats per beam; `lambda` times metres of mean beam cost
    /// for the ENM and exact models) and its weight within
    /// `exp(-fit_log_ratio)` of the heaviest bin's. `None`: weights only.
    pub fit_margin: Option<f64>,
    /// The weight cap of the fit test (nats, at least `log_ratio`).
    pub fit_log_ratio: f64,
    /// Standard deviations of the Gaussian jitter the filter adds to every
    /// particle drawn by the floored resampling (metres in x and y, radians
    /// in yaw; roughening, Gordon, Salmond & Smith 1993). Copies of one
    /// particle would otherwise sit on one pose, and a mode whose particles
    /// all started a little off could not get closer until motion noise
    /// moved them. All copies get it, so that no mode's fit is blurred more
    /// than another's; `[0, 0]` is no jitter.
    pub roughen: [f64; 2],
}

impl Default for ModeFloor {
    /// 1 m x 1 m x 30 deg bins, live within e^-10 of the heaviest, or
    /// within e^-30 and 0.4 nats per beam of the best fit (2 cm of mean beam
    /// cost at lambda = 20 / m), 400 particles each, jittered by 3 cm and
    /// 0.86 deg.
    fn default() -> Self {
        Self {
            cell: 1.0,
            yaw_bin: 30f64.to_radians(),
            log_ratio: 10.0,
            min_particles: 400,
            fit_margin: Some(DEFAULT_FIT_MARGIN),
            fit_log_ratio: 30.0,
            roughen: [0.03, 0.015],
        }
    }
}

impl ModeFloor {
    /// Adds the roughening jitter ([`ModeFloor::roughen`]) to every
    /// particle: Gaussian, `roughen[0]` metres in x and y, `roughen[1]`
    /// radians in yaw, three draws per particle in order; nothing (and no
    /// draw) when both are 0.
    pub fn roughen_particles(&self, particles: &mut ParticleSet, rng: &mut McRng) {
        let [sxy, syaw] = self.roughen;
        if sxy > 0.0 || syaw > 0.0 {
            // The draws in blocks of particles (the same stream at any
            // block size).
            const BLOCK: usize = 1024;
            let mut z = [0.0; 3 * BLOCK];
            for k0 in (0..particles.len()).step_by(BLOCK) {
                let k1 = (k0 + BLOCK).min(particles.len());
                let z = &mut z[..3 * (k1 - k0)];
                gaussians(rng, z);
                for (k, z) in (k0..k1).zip(z.chunks_exact(3)) {
                    particles.x[k] += sxy * z[0];
                    particles.y[k] += sxy * z[1];
                    particles.yaw[k] = wrap_angle(particles.yaw[k] + syaw * z[2]);
                }
            }
        }
    }
}

/// [`ModeFloor::fit_margin`] by default, nats per beam.
pub const DEFAULT_FIT_MARGIN: f64 = 0.4;

/// The outcome of [`floored_resample`].
#[derive(Clone, Debug, PartialEq)]
pub struct FlooredDraw {
    /// Indices of the drawn particles (the proportional draw first, then
    /// each live bin's floor in bin order).
    pub indices: Vec<usize>,
    /// Log-weight of each copy (unnormalized): minus the log of the
    /// expected number of copies per unit weight of its source particle.
    pub logw: Vec<f64>,
    /// Live bins: within `exp(-log_ratio)` of the heaviest one, or within
    /// `exp(-fit_log_ratio)` and `fit_margin` of the best fit.
    pub live_bins: usize,
    /// A live bin is neither the heaviest bin nor one of its neighbours.
    pub modes_apart: bool,
}

/// Draws `n` particles with a [`ModeFloor`]: `n - k * live` from all the
/// particles in proportion to their weights and `k` more from each live
/// bin's own weights, `k = min(min_particles, n / 2 / live)`. `logw` are the
/// particles' log-weights (any common offset); bin weights are summed in log
/// space, so no bin's weight underflows however far behind it is. `fit`
/// holds each particle's normalized log-likelihood of the latest scan (used
/// with [`ModeFloor::fit_margin`]; NaN entries never qualify).
/// Source particle i has `(n - k live) w_i + k w_i / W_b` expected copies
/// (w normalized, W_b the weight of its bin when it is live, else 0), and
/// each copy gets the weight `1 / ((n - k live) + k / W_b)`, so the expected
/// weight carried by each source particle stays proportional to `w_i`.
/// Deterministic: bins are visited in the order of their keys.
pub fn floored_resample(
    particles: &ParticleSet,
    logw: &[f64],
    fit: Option<&[f64]>,
    n: usize,
    floor: &ModeFloor,
    resampler: &dyn Resampler,
    rng: &mut McRng,
) -> FlooredDraw {
    floored_resample_sized(particles, logw, fit, |_| n, floor, resampler, rng)
}

/// [`floored_resample`] with the draw size a function of the number of
/// live bins (`size(live)` particles in all).
pub fn floored_resample_sized(
    particles: &ParticleSet,
    logw: &[f64],
    fit: Option<&[f64]>,
    size: impl Fn(usize) -> usize,
    floor: &ModeFloor,
    resampler: &dyn Resampler,
    rng: &mut McRng,
) -> FlooredDraw {
    match BinnedSet::new(particles, logw, floor) {
        Some(binned) => floored_resample_binned(&binned, fit, size, floor, resampler, rng),
        None => {
            let m = particles.len().min(logw.len());
            even_draw(m, size(0), resampler, rng)
        }
    }
}

/// A particle set's normalized log-weights and its bins of a
/// [`ModeFloor`]: the first step of both [`floored_resample_sized`] and
/// [`fit_test_failures`], which a filter update runs one after the other.
/// When nothing moves the particles or changes their weights in between,
/// the second can start from the first's (the same bits, a binning less).
pub(crate) struct BinnedSet {
    lw: Vec<f64>,
    bins: Bins,
    /// The bin size it was made with (x and y metres, yaw radians).
    cell: (f64, f64),
}

impl BinnedSet {
    /// The particles `0..min(len, logw.len())` binned by `floor`, with the
    /// log-weights `logw` normalized; `None` when none is finite.
    pub(crate) fn new(particles: &ParticleSet, logw: &[f64], floor: &ModeFloor) -> Option<Self> {
        let m = particles.len().min(logw.len());
        let lw = normalized(&logw[..m])?;
        let bins = Bins::new(particles, &lw, floor);
        Some(BinnedSet {
            lw,
            bins,
            cell: (floor.cell, floor.yaw_bin),
        })
    }

    /// The bins, checked to be `floor`'s.
    fn bins_of(&self, floor: &ModeFloor) -> &Bins {
        debug_assert!(
            self.cell == (floor.cell, floor.yaw_bin),
            "a binned set used with another mode floor's bins"
        );
        &self.bins
    }
}

/// [`floored_resample_sized`] from the set as `binned` holds it.
pub(crate) fn floored_resample_binned(
    binned: &BinnedSet,
    fit: Option<&[f64]>,
    size: impl Fn(usize) -> usize,
    floor: &ModeFloor,
    resampler: &dyn Resampler,
    rng: &mut McRng,
) -> FlooredDraw {
    let (lw, bins) = (&binned.lw, binned.bins_of(floor));
    let live = bins.live(fit, floor);
    let n = size(live.len());
    let per_bin = if live.is_empty() {
        0
    } else {
        floor.min_particles.min(n / 2 / live.len())
    };
    let modes_apart = per_bin > 0 && bins.any_apart_from_heaviest(&live, floor);
    let rest = n - per_bin * live.len();
    let (indices, logw) = bins.draw(lw, &live, rest, per_bin, resampler, rng);
    FlooredDraw {
        indices,
        logw,
        live_bins: live.len(),
        modes_apart,
    }
}

/// The bins that [`floored_resample`] would let die although they lie
/// within the fit test's weight cap: not live, a log-weight within
/// [`ModeFloor::fit_log_ratio`] of the heaviest bin's, and a best fit below
/// the cut (the best fit of all minus [`ModeFloor::fit_margin`]). Each is
/// given as the index of its best-fitting particle (the first of equal
/// ones), in key order, with the cut. Empty (and a cut of -inf) without
/// fits, without a fit margin or without a finite weight.
pub fn fit_test_failures(
    particles: &ParticleSet,
    logw: &[f64],
    fit: &[f64],
    floor: &ModeFloor,
) -> (Vec<usize>, f64) {
    match BinnedSet::new(particles, logw, floor) {
        Some(binned) => fit_test_failures_binned(&binned, fit, floor),
        None => (Vec::new(), f64::NEG_INFINITY),
    }
}

/// [`fit_test_failures`] of the set as `binned` holds it.
pub(crate) fn fit_test_failures_binned(
    binned: &BinnedSet,
    fit: &[f64],
    floor: &ModeFloor,
) -> (Vec<usize>, f64) {
    let bins = binned.bins_of(floor);
    let Some((per_bin, cut)) = bins.best_fits(Some(fit), floor) else {
        return (Vec::new(), f64::NEG_INFINITY);
    };
    let live = bins.live(Some(fit), floor);
    let weight_cut = bins.heaviest.1 - floor.fit_log_ratio.max(floor.log_ratio);
    let mut out = Vec::new();
    let mut next_live = live.iter().peekable();
    for (b, &(s0, s1, mass)) in bins.ranges.iter().enumerate() {
        if next_live.next_if_eq(&&b).is_some() {
            continue;
        }
        if mass >= weight_cut && per_bin[b] > f64::NEG_INFINITY && per_bin[b] < cut {
            let members = &bins.order[s0..s1];
            let best = members
                .iter()
                .copied()
                .find(|&i| fit[i] == per_bin[b])
                .expect("the bin's best fit is one of its members'");
            out.push(best);
        }
    }
    (out, cut)
}

/// The log-weights normalized (log-sum-exp 0; NaN counts as -inf), or
/// `None` when none is finite.
fn normalized(logw: &[f64]) -> Option<Vec<f64>> {
    let clean: Vec<f64> = logw
        .iter()
        .map(|&l| if l.is_nan() { f64::NEG_INFINITY } else { l })
        .collect();
    let total = log_sum_exp(&clean)?;
    Some(clean.iter().map(|&l| l - total).collect())
}

/// No particle has a finite weight: `n` particles in an even spread over
/// the `m` particles, no floors, each copy with the log-weight `-ln n`.
fn even_draw(m: usize, n: usize, resampler: &dyn Resampler, rng: &mut McRng) -> FlooredDraw {
    let even = vec![1.0; m];
    let indices = resampler.resample(&even, n, rng);
    let lw = -libm::log(n.max(1) as f64);
    FlooredDraw {
        logw: vec![lw; indices.len()],
        indices,
        live_bins: 0,
        modes_apart: false,
    }
}

/// The particles binned by [`ModeFloor::cell`] (metres) in x and y and by
/// [`ModeFloor::yaw_bin`] (radians) in yaw, with each bin's log-weight.
struct Bins {
    /// Each bin's key, in ascending order: x cell, y cell, yaw bin (of the
    /// yaw wrapped to (-pi, pi] and shifted by pi).
    keys: Vec<BinKey>,
    /// Particle indices sorted by key, then by index.
    order: Vec<usize>,
    /// Each bin as the range `start..end` of `order`, with its log-weight
    /// (the log-sum-exp of its members'; -inf when none is finite), in key
    /// order.
    ranges: Vec<(usize, usize, f64)>,
    /// The heaviest bin (the first of equal ones) and its log-weight.
    heaviest: (usize, f64),
}

impl Bins {
    /// Bins the particles `0..lw.len()`, whose normalized log-weights are
    /// `lw`.
    fn new(particles: &ParticleSet, lw: &[f64], floor: &ModeFloor) -> Bins {
        let m = lw.len();
        let key = |i: usize| -> BinKey {
            let yaw = wrap_angle(particles.yaw[i]) + PI;
            (
                floor_i64(particles.x[i] / floor.cell),
                floor_i64(particles.y[i] / floor.cell),
                floor_i64(yaw / floor.yaw_bin),
            )
        };
        // In key order, then index order within a bin.
        let (keys, rank) = rank_keys(&map_index(m, key));
        let (order, start) = group_by_rank(&rank, keys.len());
        let mut scratch = Vec::new();
        let ranges: Vec<(usize, usize, f64)> = start
            .windows(2)
            .map(|s| {
                scratch.clear();
                scratch.extend(order[s[0]..s[1]].iter().map(|&i| lw[i]));
                let mass = log_sum_exp(&scratch).unwrap_or(f64::NEG_INFINITY);
                (s[0], s[1], mass)
            })
            .collect();
        let heaviest = ranges
            .iter()
            .enumerate()
            .fold((0, f64::NEG_INFINITY), |acc, (b, bin)| {
                if bin.2 > acc.1 { (b, bin.2) } else { acc }
            });
        Bins {
            keys,
            order,
            ranges,
            heaviest,
        }
    }

    /// The key of bin `b`.
    fn key(&self, b: usize) -> BinKey {
        self.keys[b]
    }

    /// The live bins, in key order: a finite log-weight within
    /// [`ModeFloor::log_ratio`] of the heaviest bin's, or within
    /// [`ModeFloor::fit_log_ratio`] with a best fit within
    /// [`ModeFloor::fit_margin`] of the best one.
    fn live(&self, fit: Option<&[f64]>, floor: &ModeFloor) -> Vec<usize> {
        let heaviest = self.heaviest.1;
        let cut = heaviest - floor.log_ratio;
        let fit_weight_cut = heaviest - floor.fit_log_ratio.max(floor.log_ratio);
        let fit_cut = self.best_fits(fit, floor);
        (0..self.ranges.len())
            .filter(|&b| {
                let mass = self.ranges[b].2;
                let by_fit = fit_cut
                    .as_ref()
                    .is_some_and(|(per_bin, c)| per_bin[b] > f64::NEG_INFINITY && per_bin[b] >= *c);
                mass > f64::NEG_INFINITY && (mass >= cut || (by_fit && mass >= fit_weight_cut))
            })
            .collect()
    }

    /// With a fit per particle and a [`ModeFloor::fit_margin`]: the best
    /// fit of each bin (NaN-free maximum; -inf when none) and the cut, the
    /// best fit of all minus the margin.
    fn best_fits(&self, fit: Option<&[f64]>, floor: &ModeFloor) -> Option<(Vec<f64>, f64)> {
        match (fit, floor.fit_margin) {
            (Some(f), Some(margin)) if f.len() >= self.order.len() => {
                let per_bin: Vec<f64> = self
                    .ranges
                    .iter()
                    .map(|&(s0, s1, _)| {
                        self.order[s0..s1]
                            .iter()
                            .map(|&i| f[i])
                            .filter(|q| !q.is_nan())
                            .fold(f64::NEG_INFINITY, f64::max)
                    })
                    .collect();
                let top = per_bin.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                Some((per_bin, top - margin))
            }
            _ => None,
        }
    }

    /// Whether a bin of `live` is neither the heaviest bin nor its
    /// neighbour in x, y or yaw (yaw bins wrap around).
    fn any_apart_from_heaviest(&self, live: &[usize], floor: &ModeFloor) -> bool {
        let bk = self.key(self.heaviest.0);
        let yaw_bins = libm::ceil(TAU / floor.yaw_bin) as i64;
        live.iter().any(|&b| {
            let k = self.key(b);
            let dyaw = (k.2 - bk.2).rem_euclid(yaw_bins);
            (k.0 - bk.0).abs() > 1 || (k.1 - bk.1).abs() > 1 || dyaw.min(yaw_bins - dyaw) > 1
        })
    }

    /// Draws `rest` particles in proportion to the weights `exp(lw)`, then
    /// `per_bin` from each bin of `live` by its own weights (in that
    /// order), and returns the drawn indices and each copy's log-weight:
    /// minus the log of its source's expected copies per unit weight,
    /// `ln(rest)`, or `ln(rest + per_bin / W_b)` in a live bin `b`.
    fn draw(
        &self,
        lw: &[f64],
        live: &[usize],
        rest: usize,
        per_bin: usize,
        resampler: &dyn Resampler,
        rng: &mut McRng,
    ) -> (Vec<usize>, Vec<f64>) {
        let weights = exp_each(lw.len(), |i| lw[i]);
        let ln_rest = if rest > 0 {
            libm::log(rest as f64)
        } else {
            f64::NEG_INFINITY
        };
        let mut ln_per_weight = vec![ln_rest; lw.len()];
        let mut indices = resampler.resample(&weights, rest, rng);
        if per_bin > 0 {
            let ln_k = libm::log(per_bin as f64);
            for &b in live {
                let (s0, s1, mass) = self.ranges[b];
                let members = &self.order[s0..s1];
                let w = exp_each(members.len(), |j| lw[members[j]] - mass);
                let ln_sum = log_sum_exp(&[ln_rest, ln_k - mass]).unwrap_or(f64::NEG_INFINITY);
                for &i in members {
                    ln_per_weight[i] = ln_sum;
                }
                let drawn = resampler.resample(&w, per_bin, rng);
                indices.extend(drawn.into_iter().map(|j| members[j]));
            }
        }
        let logw = indices.iter().map(|&i| -ln_per_weight[i]).collect();
        (indices, logw)
    }
}
