//! Training: the paper recipe with hand-written forward/backward passes and
//! Adam, parallel over fixed chunks of rays with a fixed-order reduction (the
//! result is bit-identical for any rayon thread count).
//!
//! Per ray (map frame, metres) with end point `e`, unit direction `d`, range
//! `r`:
//! - `n_truncated` samples `e - t d`, `t ~ U[0, truncation]`, target `+t`;
//! - `n_occupied` samples `e + t d`, `t ~ U[0, occupied_depth]`, target `-t`;
//! - `n_free` samples `o + u d`, `u ~ U[0, max(r - truncation, 0)]`.
//!
//! Loss = the sum of
//! - the mean over all samples of `BCE(sigmoid(-k s), y)` with
//!   `y = sigmoid(-k t)` for the surface samples and `y = 0` (free, i.e. zero
//!   occupancy probability) for the free samples, `k = bce_scale`;
//! - the mean over the surface samples of `SmoothL1(psdf - t)` (beta 1);
//! - `eikonal_weight` times the mean over the surface samples of
//!   `(1 - |grad s|)^2`, with `grad s` from central differences of step
//!   `eikonal_eps` (differentiated through the four extra SDF evaluations).
//!   The mean is taken over every `eikonal_stride`-th surface sample of a
//!   ray, the first included; the paper takes every one, the default every
//!   second.
//!   Within each of its two groups a ray's surface samples are independent
//!   draws, so a larger stride takes a random subset, whose mean estimates
//!   the same term the way the batch of random rays estimates the loss over
//!   all rays. Stride 2 saves 20 of the 55 SDF evaluations of a ray (and
//!   their backward passes); see the README for the maps it trains.
//!
//! During training the network is evaluated as is (unknown cells are not
//! replaced by [`crate::UNKNOWN_DISTANCE`], so gradients can reach them).

use crate::gradient::TRAIN_LANES;
use crate::lane::{F32s, simd_dispatch};
use crate::loss::{Batch, LossParams, LossTerms, SampleCounts, loss_terms};
use crate::loss::{ChunkGrad, GRID_BLOCK_SHIFT};
use crate::net::{NetShape, Network, positional_encoding};
use crate::{Enm, EnmError, ModelConfig};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::time::Instant;

/// One 2D scan with the laser pose in the map frame.
///
/// A real (or simulated) LiDAR takes a while (e.g. 25 ms) to sweep its beams
/// while the robot moves, so a scan has no single pose. `laser_pose` is the
/// pose at the time of the FIRST beam; when `sweep_end_pose` is `Some`, beam
/// `i` of `n` is cast from the pose interpolated linearly between the two by
/// `i / (n - 1)` (yaw along the shortest arc). See [`PosedScan::beam`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PosedScan {
    /// Laser pose in the map frame at the first beam: x (m), y (m), yaw (rad).
    pub laser_pose: [f64; 3],
    /// Laser pose in the map frame at the LAST beam: x (m), y (m), yaw (rad);
    /// `None` treats the scan as taken from `laser_pose` alone (no de-skew).
    pub sweep_end_pose: Option<[f64; 3]>,
    /// Angle of the first beam in the laser frame, radians.
    pub angle_min: f32,
    /// Angle between beams, radians.
    pub angle_increment: f32,
    /// Returns at or below this range are invalid, metres.
    pub range_min: f32,
    /// Returns at or above this range are "no return", metres.
    pub range_max: f32,
    /// Ranges, metres (NaN / Inf / 0 / out-of-limits are dropped).
    pub ranges: Vec<f32>,
}

impl PosedScan {
    /// Laser pose (map frame: x, y in metres, yaw in radians) at the time of
    /// beam `i`: `laser_pose`, or with `sweep_end_pose` the linear
    /// interpolation by `i / (n - 1)` (yaw along the shortest arc).
    pub fn beam_pose(&self, i: usize) -> [f64; 3] {
        let [x0, y0, a0] = self.laser_pose;
        let n = self.ranges.len();
        match self.sweep_end_pose {
            Some([x1, y1, a1]) if n > 1 => {
                let s = i as f64 / (n - 1) as f64;
                [
                    x0 + s * (x1 - x0),
                    y0 + s * (y1 - y0),
                    a0 + s * planar::wrap_angle_shifted(a1 - a0),
                ]
            }
            _ => [x0, y0, a0],
        }
    }

    /// Origin (map frame, metres) and map-frame direction angle (radians) of
    /// beam `i`.
    pub fn beam(&self, i: usize) -> ([f64; 2], f64) {
        let [x, y, yaw] = self.beam_pose(i);
        let a = yaw + self.angle_min as f64 + i as f64 * self.angle_increment as f64;
        ([x, y], a)
    }

    /// Whether range `r` (metres) is a valid return of this scan: finite,
    /// above 0 and `range_min`, below `range_max`.
    pub fn is_valid_return(&self, r: f32) -> bool {
        r.is_finite() && r > 0.0 && r > self.range_min && r < self.range_max
    }

    /// Map-frame end point (metres) of beam `i`, or `None` if its return is
    /// invalid (or `i` is out of range). Uses the de-skewed beam pose.
    pub fn end_point(&self, i: usize) -> Option<[f64; 2]> {
        let r = *self.ranges.get(i)?;
        if !self.is_valid_return(r) {
            return None;
        }
        let ([x, y], a) = self.beam(i);
        Some([x + r as f64 * libm::cos(a), y + r as f64 * libm::sin(a)])
    }
}

/// Training recipe. Defaults are the paper's (DESIGN §4) except
/// [`TrainConfig::eikonal_stride`], which is 2; [`TrainConfig::paper`] is
/// the paper's recipe exactly.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrainConfig {
    /// Model sizes and grid placement.
    pub model: ModelConfig,
    /// Adam iterations (paper: 5000).
    pub iterations: usize,
    /// Rays per iteration (paper: 2048).
    pub batch_rays: usize,
    /// Use every n-th scan (paper: 50).
    pub frame_step: usize,
    /// Samples in front of the end point (paper: 6).
    pub n_truncated: usize,
    /// Samples behind the end point (paper: 4).
    pub n_occupied: usize,
    /// Free-space samples (paper: 5).
    pub n_free: usize,
    /// Truncation distance in front of the end point, metres (paper: 0.25).
    pub truncation: f32,
    /// Depth of the occupied samples behind the end point, metres (paper: 0.1).
    pub occupied_depth: f32,
    /// Slope k of the occupancy `sigmoid(-k s)`, 1/m (paper: 20).
    pub bce_scale: f32,
    /// Weight of the Eikonal term (paper: 0.1).
    pub eikonal_weight: f32,
    /// Central-difference step of the Eikonal gradient, metres (paper: 0.02).
    pub eikonal_eps: f32,
    /// The Eikonal term is estimated on every n-th surface sample of a ray,
    /// starting with the first (paper: 1, every sample; see the module docs).
    /// The default, 2, trains 1.1x to 1.3x faster and its maps measured as
    /// accurate on every shipped world, with the same suite results (see the
    /// README's ENM section). A recipe written without it (before the
    /// setting existed, or a scenario file that leaves it out) reads as the
    /// default.
    pub eikonal_stride: usize,
    /// Adam learning rate (paper: 1e-3).
    pub lr: f32,
    /// Adam beta1 (paper: 0.9).
    pub beta1: f32,
    /// Adam beta2 (paper: 0.99).
    pub beta2: f32,
    /// Adam epsilon (paper: 1e-15).
    pub adam_eps: f32,
    /// Seed of initialization and sampling.
    pub seed: u64,
    /// Dead-start detection: during the first this many iterations a step
    /// whose gradient reaching the grid is exactly zero restarts training
    /// with a re-initialized MLP (next derived seed). 0 disables the check.
    pub dead_start_iterations: usize,
    /// Maximum number of dead-start restarts before giving up.
    pub max_restarts: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            model: ModelConfig::default(),
            iterations: 5000,
            batch_rays: 2048,
            frame_step: 50,
            n_truncated: 6,
            n_occupied: 4,
            n_free: 5,
            truncation: 0.25,
            occupied_depth: 0.1,
            bce_scale: 20.0,
            eikonal_weight: 0.1,
            eikonal_eps: 0.02,
            eikonal_stride: 2,
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.99,
            adam_eps: 1e-15,
            seed: 0,
            dead_start_iterations: 5,
            max_restarts: 100,
        }
    }
}

impl TrainConfig {
    /// The paper's recipe (DESIGN §4): the default with the Eikonal term on
    /// every surface sample.
    pub fn paper() -> Self {
        TrainConfig {
            eikonal_stride: 1,
            ..TrainConfig::default()
        }
    }

    /// Checks every setting (what [`train`] checks first), so that a caller
    /// can report a bad recipe before it loads the data.
    pub fn validate(&self) -> Result<(), EnmError> {
        self.model.validate()?;
        let bad = |m: &str| Err(EnmError::InvalidConfig(m.to_string()));
        if self.eikonal_stride == 0 {
            return bad("eikonal_stride must be >= 1");
        }
        if self.batch_rays == 0 {
            return bad("batch_rays must be >= 1");
        }
        if self.frame_step == 0 {
            return bad("frame_step must be >= 1");
        }
        if self.n_truncated + self.n_occupied == 0 {
            return bad("n_truncated + n_occupied must be >= 1");
        }
        let pos = [
            self.truncation,
            self.occupied_depth,
            self.bce_scale,
            self.eikonal_eps,
            self.lr,
            self.adam_eps,
        ];
        if !pos.iter().all(|v| v.is_finite() && *v > 0.0) {
            return bad(
                "truncation, occupied_depth, bce_scale, eikonal_eps, lr and adam_eps must be > 0",
            );
        }
        if !(self.eikonal_weight.is_finite() && self.eikonal_weight >= 0.0) {
            return bad("eikonal_weight must be >= 0");
        }
        if !(0.0..1.0).contains(&self.beta1) || !(0.0..1.0).contains(&self.beta2) {
            return bad("beta1 and beta2 must be in [0, 1)");
        }
        Ok(())
    }
}

/// Progress of a training run, sent after every iteration.
#[derive(Clone, Copy, Debug)]
pub struct TrainProgress {
    /// Iterations done (1-based).
    pub iteration: usize,
    /// Iterations planned.
    pub iterations: usize,
    /// Loss terms of this iteration.
    pub loss: LossTerms,
    /// Dead-start restarts so far.
    pub restarts: usize,
}

/// Summary of a training run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainReport {
    /// Wall-clock training time, seconds.
    pub seconds: f64,
    /// Loss terms of the last iteration.
    pub final_loss: LossTerms,
    /// Iterations run (after the last restart).
    pub iterations: usize,
    /// Scans given.
    pub scans_total: usize,
    /// Scans used for training (every `frame_step`-th).
    pub scans_used: usize,
    /// Valid rays in the training pool (from the used scans).
    pub rays_in_pool: usize,
    /// Rays drawn over all iterations (`iterations * batch_rays`).
    pub rays_sampled: u64,
    /// Returns dropped over all scans (NaN/Inf, <= range_min, >= range_max, 0).
    pub returns_dropped: u64,
    /// Dead-start restarts (re-initializations of the MLP).
    pub restarts: usize,
    /// SHA-256 (hex) of the training data.
    pub data_hash: String,
    /// Grid corners along x and y.
    pub grid_size: [usize; 2],
    /// Fraction of known cells after training.
    pub known_fraction: f64,
}

impl From<&TrainConfig> for LossParams {
    fn from(c: &TrainConfig) -> Self {
        LossParams {
            bce_scale: c.bce_scale as f64,
            eikonal_weight: c.eikonal_weight as f64,
            eikonal_eps: c.eikonal_eps as f64,
            eikonal_stride: c.eikonal_stride,
        }
    }
}

/// A valid ray of the training pool.
#[derive(Clone, Copy)]
struct PoolRay {
    ox: f32,
    oy: f32,
    dx: f32,
    dy: f32,
    range: f32,
}

fn valid_return(r: f32, s: &PosedScan) -> bool {
    s.is_valid_return(r)
}

/// SplitMix64 step, used to derive independent seeds.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn derive(seed: u64, a: u64, b: u64) -> Pcg64Mcg {
    Pcg64Mcg::seed_from_u64(mix(mix(mix(seed) ^ a) ^ b))
}

/// Uniform in [0, 1) with 24 random bits (portable).
#[inline(always)]
fn unit(rng: &mut Pcg64Mcg) -> f32 {
    (rng.next_u32() >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// Initializes the MLP like PyTorch's `nn.Linear` default: weights and biases
/// uniform in `±1/sqrt(n_in)`.
pub fn init_mlp(net: &mut Network<f32>, seed: u64, attempt: u64) {
    let mut rng = derive(seed, 0x1417, attempt);
    for layer in net.layers_mut() {
        let bound = 1.0 / (layer.n_in as f32).sqrt();
        for w in layer.w.iter_mut().chain(layer.b.iter_mut()) {
            *w = (2.0 * unit(&mut rng) - 1.0) * bound;
        }
    }
}

/// SHA-256 (hex) over every scan's pose, angles, limits and ranges.
pub fn data_hash(scans: &[PosedScan]) -> String {
    let mut h = Sha256::new();
    h.update((scans.len() as u64).to_le_bytes());
    for s in scans {
        for v in s.laser_pose {
            h.update(v.to_le_bytes());
        }
        // A scan without de-skew hashes as before; with it, a tag and the pose.
        if let Some(end) = s.sweep_end_pose {
            h.update(b"sweep_end");
            for v in end {
                h.update(v.to_le_bytes());
            }
        }
        for v in [s.angle_min, s.angle_increment, s.range_min, s.range_max] {
            h.update(v.to_le_bytes());
        }
        h.update((s.ranges.len() as u64).to_le_bytes());
        for r in &s.ranges {
            h.update(r.to_le_bytes());
        }
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

struct Adam {
    m: Vec<f32>,
    v: Vec<f32>,
}

impl Adam {
    fn new(n: usize) -> Self {
        Adam {
            m: vec![0.0; n],
            v: vec![0.0; n],
        }
    }
}

/// One Adam step on element `i` (PyTorch semantics).
#[inline(always)]
fn adam_elem(p: &mut f32, m: &mut f32, v: &mut f32, g: f32, c: &AdamStep) {
    *m = c.b1 * *m + c.one_m_b1 * g;
    *v = c.b2 * *v + c.one_m_b2 * (g * g);
    let denom = v.sqrt() * c.inv_sqrt_bc2 + c.eps;
    *p -= c.step * (*m / denom);
}

struct AdamStep {
    b1: f32,
    b2: f32,
    one_m_b1: f32,
    one_m_b2: f32,
    step: f32,
    inv_sqrt_bc2: f32,
    eps: f32,
}

impl AdamStep {
    fn new(cfg: &TrainConfig, t: usize) -> Self {
        let bc1 = 1.0 - (cfg.beta1 as f64).powi(t as i32);
        let bc2 = 1.0 - (cfg.beta2 as f64).powi(t as i32);
        AdamStep {
            b1: cfg.beta1,
            b2: cfg.beta2,
            one_m_b1: 1.0 - cfg.beta1,
            one_m_b2: 1.0 - cfg.beta2,
            step: (cfg.lr as f64 / bc1) as f32,
            inv_sqrt_bc2: (1.0 / bc2.sqrt()) as f32,
            eps: cfg.adam_eps,
        }
    }
}

/// Trains an ENM on posed scans (map frame). `progress` is called after every
/// iteration. Errors: invalid configuration, malformed scans, no valid
/// returns, a grid too large, or a network that keeps starting dead.
pub fn train(
    scans: &[PosedScan],
    cfg: &TrainConfig,
    progress: &mut dyn FnMut(&TrainProgress),
) -> Result<(Enm, TrainReport), EnmError> {
    let start = Instant::now();
    cfg.validate()?;
    // The hash is independent of the rest of the set-up: one thread takes
    // it while the other starts on the bounds and the pool.
    let (hash, extent) = rayon::join(|| data_hash(scans), || scan_extent(scans));
    let (bb, dropped) = extent?;
    let mc = &cfg.model;
    let bounds = mc.bounds.unwrap_or([
        (bb[0] - mc.grid_margin as f64) as f32,
        (bb[1] - mc.grid_margin as f64) as f32,
        (bb[2] + mc.grid_margin as f64) as f32,
        (bb[3] + mc.grid_margin as f64) as f32,
    ]);
    let geom = mc.geometry_for(bounds)?;
    let shape = mc.shape();
    let pool = RayPool::new(scans, cfg.frame_step, &shape);
    if pool.rays.is_empty() {
        return Err(EnmError::NoValidScans {
            scans: scans.len(),
            dropped,
        });
    }
    let lp = LossParams::from(cfg);
    let mut attempt = 0usize;
    let (net, last) = loop {
        let net = Network::<f32>::zeros(shape, geom, mc.layer_norm_eps as f64);
        if let Some(done) = run_attempt(cfg, &pool, net, &lp, attempt, progress) {
            break done;
        }
        attempt += 1;
        if attempt > cfg.max_restarts {
            return Err(EnmError::DeadStart { attempts: attempt });
        }
    };
    let recipe = serde_json::to_string(cfg).unwrap_or_default();
    let enm = Enm::from_network(cfg.model.clone(), net, recipe, hash.clone());
    let report = TrainReport {
        seconds: start.elapsed().as_secs_f64(),
        final_loss: last,
        iterations: cfg.iterations,
        scans_total: scans.len(),
        scans_used: pool.scans_used,
        rays_in_pool: pool.rays.len(),
        rays_sampled: (cfg.iterations * cfg.batch_rays) as u64,
        returns_dropped: dropped,
        restarts: attempt,
        data_hash: hash,
        grid_size: [geom.nx, geom.ny],
        known_fraction: enm.known_fraction(),
    };
    Ok((enm, report))
}

/// A map-frame bounding box `[min_x, min_y, max_x, max_y]`, metres.
type Bounds = [f64; 4];

/// The empty box (grows to the first point).
const NO_BOUNDS: Bounds = [
    f64::INFINITY,
    f64::INFINITY,
    f64::NEG_INFINITY,
    f64::NEG_INFINITY,
];

/// `bb` grown to hold the point `(x, y)`.
fn grow(bb: &mut Bounds, x: f64, y: f64) {
    bb[0] = bb[0].min(x);
    bb[1] = bb[1].min(y);
    bb[2] = bb[2].max(x);
    bb[3] = bb[3].max(y);
}

/// Checks every scan's poses and angles, and returns the map-frame bounds
/// of the valid end points and the laser positions of scans with a valid
/// return, with the number of dropped returns. The scans are measured in
/// parallel and their boxes joined in scan order; the first bad scan is the
/// error.
fn scan_extent(scans: &[PosedScan]) -> Result<(Bounds, u64), EnmError> {
    let per_scan: Vec<Result<(Option<Bounds>, u64), EnmError>> = scans
        .par_iter()
        .enumerate()
        .map(|(idx, s)| scan_bounds(idx, s))
        .collect();
    let (mut bb, mut dropped, mut any_valid) = (NO_BOUNDS, 0u64, false);
    for r in per_scan {
        let (b, d) = r?;
        dropped += d;
        if let Some(b) = b {
            bb = [
                bb[0].min(b[0]),
                bb[1].min(b[1]),
                bb[2].max(b[2]),
                bb[3].max(b[3]),
            ];
            any_valid = true;
        }
    }
    if !any_valid {
        return Err(EnmError::NoValidScans {
            scans: scans.len(),
            dropped,
        });
    }
    Ok((bb, dropped))
}

/// One scan of [`scan_extent`] (`idx` its index, for the error): the
/// bounds of its valid end points and laser positions (`None` without a
/// valid return) and its number of dropped returns.
fn scan_bounds(idx: usize, s: &PosedScan) -> Result<(Option<Bounds>, u64), EnmError> {
    let bad = |reason: String| EnmError::BadScan { index: idx, reason };
    if !s.laser_pose.iter().all(|v| v.is_finite()) {
        return Err(bad(format!("laser pose {:?} is not finite", s.laser_pose)));
    }
    if let Some(end) = s.sweep_end_pose
        && !end.iter().all(|v| v.is_finite())
    {
        return Err(bad(format!("sweep end pose {end:?} is not finite")));
    }
    if !(s.angle_min.is_finite() && s.angle_increment.is_finite()) {
        return Err(bad("angle_min / angle_increment are not finite".into()));
    }
    let (mut bb, mut dropped, mut has) = (NO_BOUNDS, 0u64, false);
    for i in 0..s.ranges.len() {
        let Some([ex, ey]) = s.end_point(i) else {
            dropped += 1;
            continue;
        };
        grow(&mut bb, ex, ey);
        has = true;
    }
    if !has {
        return Ok((None, dropped));
    }
    let [px, py, _] = s.laser_pose;
    grow(&mut bb, px, py);
    if let Some([qx, qy, _]) = s.sweep_end_pose {
        grow(&mut bb, qx, qy);
    }
    Ok((Some(bb), dropped))
}

/// The training pool: the valid rays of every `frame_step`-th scan, with the
/// positional encoding of each ray's direction.
struct RayPool {
    rays: Vec<PoolRay>,
    /// `pe_len` values per ray.
    pe: Vec<f32>,
    pe_len: usize,
    /// Scans the rays come from.
    scans_used: usize,
}

impl RayPool {
    /// The pool of every `frame_step`-th scan; the scans are read in
    /// parallel and their rays kept in scan order.
    fn new(scans: &[PosedScan], frame_step: usize, shape: &NetShape) -> Self {
        let pel = shape.pe_len();
        let used: Vec<&PosedScan> = scans.iter().step_by(frame_step).collect();
        let per_scan: Vec<(Vec<PoolRay>, Vec<f32>)> =
            used.par_iter().map(|s| Self::scan_rays(s, shape)).collect();
        let n: usize = per_scan.iter().map(|(r, _)| r.len()).sum();
        let mut rays = Vec::with_capacity(n);
        let mut pe = Vec::with_capacity(n * pel);
        for (r, p) in per_scan {
            rays.extend(r);
            pe.extend(p);
        }
        RayPool {
            rays,
            pe,
            pe_len: pel,
            scans_used: used.len(),
        }
    }

    /// The valid rays of one scan and their positional encodings.
    fn scan_rays(s: &PosedScan, shape: &NetShape) -> (Vec<PoolRay>, Vec<f32>) {
        let pel = shape.pe_len();
        let (mut rays, mut pe_out) = (Vec::new(), Vec::new());
        let mut pe = vec![0.0f64; pel];
        for (i, &r) in s.ranges.iter().enumerate() {
            if !valid_return(r, s) {
                continue;
            }
            let ([px, py], a) = s.beam(i);
            rays.push(PoolRay {
                ox: px as f32,
                oy: py as f32,
                dx: libm::cos(a) as f32,
                dy: libm::sin(a) as f32,
                range: r,
            });
            positional_encoding(a, shape.pe_bands, &mut pe);
            pe_out.extend(pe.iter().map(|v| *v as f32));
        }
        (rays, pe_out)
    }
}

/// One training attempt from a freshly initialized MLP (seed derived from
/// `attempt`) on `net` (zero features): the network and the loss terms of
/// the last iteration, or `None` on a dead start (no gradient reached the
/// grid during the first `dead_start_iterations`).
fn run_attempt(
    cfg: &TrainConfig,
    pool: &RayPool,
    mut net: Network<f32>,
    lp: &LossParams,
    attempt: usize,
    progress: &mut dyn FnMut(&TrainProgress),
) -> Option<(Network<f32>, LossTerms)> {
    init_mlp(&mut net, cfg.seed, attempt as u64);
    let mut opt = Optimizer::new(&net);
    let workspace = crate::paper_gradient::PaperWorkspace::new();
    let mut last = LossTerms::default();
    let pel = pool.pe_len;
    let (spr, fpr) = (cfg.n_truncated + cfg.n_occupied, cfg.n_free);
    let mut batch = Batch::<f32> {
        n_rays: cfg.batch_rays,
        surf_per_ray: spr,
        free_per_ray: fpr,
        surf_x: Vec::with_capacity(cfg.batch_rays * spr),
        surf_y: Vec::with_capacity(cfg.batch_rays * spr),
        surf_t: Vec::with_capacity(cfg.batch_rays * spr),
        ray_pe: Vec::with_capacity(cfg.batch_rays * pel),
        free_x: Vec::with_capacity(cfg.batch_rays * fpr),
        free_y: Vec::with_capacity(cfg.batch_rays * fpr),
    };
    for it in 0..cfg.iterations {
        sample_batch(cfg, &pool.rays, &pool.pe, pel, it, &mut batch);
        let chunks = crate::paper_gradient::batch_chunks(&net, &batch, lp, &workspace)
            .unwrap_or_else(|| {
                crate::gradient::batch_chunks::<F32s<TRAIN_LANES>>(&net, &batch, lp)
            });
        let (mlp_grad, [b, s, e], grid_nonzero) = opt.accumulate(&chunks);
        last = loss_terms(b, s, e, &SampleCounts::of(&batch, lp), lp.eikonal_weight);
        if it < cfg.dead_start_iterations && !grid_nonzero {
            return None;
        }
        opt.step(&mut net, &mlp_grad, &chunks, &AdamStep::new(cfg, it + 1));
        progress(&TrainProgress {
            iteration: it + 1,
            iterations: cfg.iterations,
            loss: last,
            restarts: attempt,
        });
    }
    Some((net, last))
}

/// Adam state of a training attempt, and the grid gradient of the current
/// iteration (dense, same layout as the features).
struct Optimizer {
    adam_mlp: Adam,
    adam_grid: Adam,
    grid_grad: Vec<f32>,
    /// Per block of grid corners, whether any of its corners ever received
    /// a gradient entry. A corner that never did has zero moments and a
    /// zero gradient, and Adam leaves it exactly as it is, so the step skips
    /// the blocks that are not live.
    live: Vec<bool>,
    /// Grid corners per block: `1 << block_shift` ([`GRID_BLOCK_SHIFT`], as
    /// the chunks group their entries).
    block_shift: u32,
    /// The MLP parameters, flat (parameter order of [`Network::layers`]).
    flat: Vec<f32>,
    feature_dim: usize,
}

impl Optimizer {
    fn new(net: &Network<f32>) -> Self {
        Self::with_blocks(net, GRID_BLOCK_SHIFT)
    }

    /// An optimizer for chunks whose entries are grouped by blocks of
    /// `1 << block_shift` corners.
    fn with_blocks(net: &Network<f32>, block_shift: u32) -> Self {
        let n_mlp = net.mlp_param_count();
        let corners = net.geom.nx * net.geom.ny;
        Optimizer {
            adam_mlp: Adam::new(n_mlp),
            adam_grid: Adam::new(net.features.len()),
            grid_grad: vec![0.0f32; net.features.len()],
            live: vec![false; corners.div_ceil(1 << block_shift)],
            block_shift,
            flat: vec![0.0f32; n_mlp],
            feature_dim: net.shape.feature_dim,
        }
    }

    /// Fixed-order (chunk order) reduction of the MLP gradient and the loss
    /// sums (BCE, SmoothL1, Eikonal), and whether any grid gradient arrived.
    fn accumulate(&self, chunks: &[ChunkGrad<f32>]) -> (Vec<f64>, [f64; 3], bool) {
        let mut mlp_grad = vec![0.0f64; self.flat.len()];
        let (mut b, mut s, mut e) = (0.0, 0.0, 0.0);
        for c in chunks {
            b += c.bce;
            s += c.sl1;
            e += c.eik;
            for (a, v) in mlp_grad.iter_mut().zip(&c.mlp) {
                *a += v;
            }
        }
        let grid_nonzero = chunks.iter().any(|c| !c.corner.is_empty());
        (mlp_grad, [b, s, e], grid_nonzero)
    }

    /// One Adam step of every parameter (PyTorch semantics), with the grid
    /// gradient merged from `chunks` (grouped by this optimizer's blocks).
    ///
    /// The grid goes block by block of corners, in parallel: a block walks
    /// the chunks in order and adds their entries in it, so each element
    /// gets its terms in chunk order whatever the thread count; then Adam
    /// steps the block densely (a corner without a gradient this step still
    /// decays its moments) and clears its gradient.
    fn step(
        &mut self,
        net: &mut Network<f32>,
        mlp_grad: &[f64],
        chunks: &[ChunkGrad<f32>],
        step: &AdamStep,
    ) {
        self.step_mlp(net, mlp_grad, step);
        let d = self.feature_dim;
        let bc = 1usize << self.block_shift;
        let len = bc * d;
        net.features
            .par_chunks_mut(len)
            .zip(self.adam_grid.m.par_chunks_mut(len))
            .zip(self.adam_grid.v.par_chunks_mut(len))
            .zip(self.grid_grad.par_chunks_mut(len))
            .zip(self.live.par_iter_mut())
            .enumerate()
            .for_each(|(b, ((((p, m), v), g), live))| {
                let lo = b * bc;
                for c in chunks {
                    let (corners, vals) = c.block(b, d);
                    *live |= !corners.is_empty();
                    for (&k, v) in corners.iter().zip(vals.chunks_exact(d)) {
                        let o = (k as usize - lo) * d;
                        for (g, v) in g[o..o + d].iter_mut().zip(v) {
                            *g += v;
                        }
                    }
                }
                if *live {
                    adam_block(p, m, v, g, step);
                }
            });
    }

    /// The Adam step of the MLP parameters.
    fn step_mlp(&mut self, net: &mut Network<f32>, mlp_grad: &[f64], step: &AdamStep) {
        let flat = &mut self.flat;
        let mut k = 0;
        for layer in net.layers() {
            for v in layer.w.iter().chain(layer.b.iter()) {
                flat[k] = *v;
                k += 1;
            }
        }
        for i in 0..flat.len() {
            adam_elem(
                &mut flat[i],
                &mut self.adam_mlp.m[i],
                &mut self.adam_mlp.v[i],
                mlp_grad[i] as f32,
                step,
            );
        }
        let mut k = 0;
        for layer in net.layers_mut() {
            for v in layer.w.iter_mut().chain(layer.b.iter_mut()) {
                *v = flat[k];
                k += 1;
            }
        }
    }
}

/// Adam on every element of a block (parameters `p`, moments `m` and `v`,
/// gradient `g`), clearing the gradient.
#[inline(always)]
fn adam_block_lanes(p: &mut [f32], m: &mut [f32], v: &mut [f32], g: &mut [f32], step: &AdamStep) {
    for (((p, m), v), g) in p.iter_mut().zip(m).zip(v).zip(g) {
        adam_elem(p, m, v, *g, step);
        *g = 0.0;
    }
}

simd_dispatch!(
    /// [`adam_block_lanes`] compiled for AVX2 where the CPU has it (the same
    /// exactly rounded operations in 8 lanes, so the same bits).
    fn adam_block(p: &mut [f32], m: &mut [f32], v: &mut [f32], g: &mut [f32], step: &AdamStep) -> () => adam_block_lanes
);

/// Rays per parallel task of [`sample_batch`].
const SAMPLE_TASK_RAYS: usize = 128;

/// Draws the samples of iteration `it` from one stream seeded per
/// iteration: per ray, its pool index, then one uniform per truncated,
/// occupied and free sample. The draws are taken in that order first; the
/// samples are then placed in parallel (the pool is large, so placing them
/// is mostly waiting for memory).
fn sample_batch(
    cfg: &TrainConfig,
    pool: &[PoolRay],
    pool_pe: &[f32],
    pel: usize,
    it: usize,
    b: &mut Batch<f32>,
) {
    let draws = RayDraws::new(cfg, pool.len(), it);
    let (spr, fpr, rays) = (cfg.n_truncated + cfg.n_occupied, cfg.n_free, cfg.batch_rays);
    for (v, len) in [
        (&mut b.surf_x, rays * spr),
        (&mut b.surf_y, rays * spr),
        (&mut b.surf_t, rays * spr),
        (&mut b.ray_pe, rays * pel),
        (&mut b.free_x, rays * fpr),
        (&mut b.free_y, rays * fpr),
    ] {
        v.clear();
        v.resize(len, 0.0);
    }
    place_surface_samples(cfg, pool, pool_pe, pel, &draws, b);
    if fpr > 0 {
        place_free_samples(cfg, pool, &draws, b);
    }
}

/// The random draws of one batch, in stream order.
struct RayDraws {
    /// Pool index of each ray.
    picks: Vec<usize>,
    /// Per ray, a uniform in [0, 1) per truncated, occupied and free sample.
    units: Vec<f32>,
    /// Uniforms per ray.
    per_ray: usize,
}

impl RayDraws {
    fn new(cfg: &TrainConfig, pool_len: usize, it: usize) -> Self {
        let mut rng = derive(cfg.seed, 0x5A3B, it as u64);
        let per_ray = cfg.n_truncated + cfg.n_occupied + cfg.n_free;
        let n = pool_len as u64;
        let mut picks = Vec::with_capacity(cfg.batch_rays);
        let mut units = Vec::with_capacity(cfg.batch_rays * per_ray);
        for _ in 0..cfg.batch_rays {
            // Multiply-shift maps 64 random bits to 0..n without modulo bias
            // worth mentioning (n << 2^64).
            picks.push(((rng.next_u64() as u128 * n as u128) >> 64) as usize);
            units.extend((0..per_ray).map(|_| unit(&mut rng)));
        }
        RayDraws {
            picks,
            units,
            per_ray,
        }
    }

    /// The draws in tasks of [`SAMPLE_TASK_RAYS`] rays.
    fn tasks(&self) -> impl IndexedParallelIterator<Item = (&[usize], &[f32])> {
        let t = SAMPLE_TASK_RAYS;
        (
            self.picks.par_chunks(t),
            self.units.par_chunks(t * self.per_ray),
        )
            .into_par_iter()
    }
}

/// Rays ahead whose pool entries [`place_surface_samples`] prefetches: the
/// pool (92 bytes a ray with the paper's encoding) is larger than the
/// caches and the rays are random, so each ray would otherwise wait for
/// memory.
const PREFETCH_RAYS: usize = 8;

/// Asks the CPU to bring the cache line holding `x` into the cache (no
/// effect on results; nothing on targets without the instruction).
#[inline(always)]
fn prefetch<T>(x: &T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch reads nothing and changes nothing; the address is
    // that of a live reference.
    unsafe {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        _mm_prefetch::<_MM_HINT_T0>(x as *const T as *const i8);
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = x;
}

/// Places the truncated and occupied samples of `draws` and the rays'
/// encodings in `b` (sized already).
fn place_surface_samples(
    cfg: &TrainConfig,
    pool: &[PoolRay],
    pool_pe: &[f32],
    pel: usize,
    draws: &RayDraws,
    b: &mut Batch<f32>,
) {
    let (nt, no, per_ray) = (cfg.n_truncated, cfg.n_occupied, draws.per_ray);
    let (spr, t) = (nt + no, SAMPLE_TASK_RAYS);
    let surf = (
        b.surf_x.par_chunks_mut(t * spr),
        b.surf_y.par_chunks_mut(t * spr),
        b.surf_t.par_chunks_mut(t * spr),
        b.ray_pe.par_chunks_mut(t * pel),
    );
    (surf, draws.tasks())
        .into_par_iter()
        .for_each(|((sx, sy, st, pe), (picks, units))| {
            for (i, &idx) in picks.iter().enumerate() {
                if let Some(&ahead) = picks.get(i + PREFETCH_RAYS) {
                    prefetch(&pool[ahead]);
                    // Every 64-byte line of the encoding (the last element
                    // too, whatever the alignment).
                    let pe_ahead = &pool_pe[ahead * pel..(ahead + 1) * pel];
                    for k in (0..pel).step_by(16).chain(pel.checked_sub(1)) {
                        prefetch(&pe_ahead[k]);
                    }
                }
                let r = pool[idx];
                pe[i * pel..(i + 1) * pel].copy_from_slice(&pool_pe[idx * pel..(idx + 1) * pel]);
                let u = &units[i * per_ray..(i + 1) * per_ray];
                let ex = r.ox + r.range * r.dx;
                let ey = r.oy + r.range * r.dy;
                for (j, &v) in u[..nt].iter().enumerate() {
                    let t = v * cfg.truncation;
                    let o = i * spr + j;
                    (sx[o], sy[o], st[o]) = (ex - t * r.dx, ey - t * r.dy, t);
                }
                for (j, &v) in u[nt..nt + no].iter().enumerate() {
                    let t = v * cfg.occupied_depth;
                    let o = i * spr + nt + j;
                    (sx[o], sy[o], st[o]) = (ex + t * r.dx, ey + t * r.dy, -t);
                }
            }
        });
}

/// Places the free samples of `draws` in `b` (sized already; at least one
/// free sample per ray).
fn place_free_samples(cfg: &TrainConfig, pool: &[PoolRay], draws: &RayDraws, b: &mut Batch<f32>) {
    let (fpr, per_ray, t) = (cfg.n_free, draws.per_ray, SAMPLE_TASK_RAYS);
    let first = per_ray - fpr;
    let free = (
        b.free_x.par_chunks_mut(t * fpr),
        b.free_y.par_chunks_mut(t * fpr),
    );
    (free, draws.tasks())
        .into_par_iter()
        .for_each(|((fx, fy), (picks, units))| {
            for (i, &idx) in picks.iter().enumerate() {
                let r = pool[idx];
                let free_len = (r.range - cfg.truncation).max(0.0);
                let u = &units[i * per_ray + first..(i + 1) * per_ray];
                for (j, &v) in u.iter().enumerate() {
                    let d = v * free_len;
                    (fx[i * fpr + j], fy[i * fpr + j]) = (r.ox + d * r.dx, r.oy + d * r.dy);
                }
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small paper-shape network on a 13 x 11 grid.
    fn small_net() -> Network<f32> {
        let mc = ModelConfig::default();
        let geom = mc.geometry_for([0.0, 0.0, 1.2, 1.0]).unwrap();
        let mut net = Network::<f32>::zeros(mc.shape(), geom, mc.layer_norm_eps as f64);
        init_mlp(&mut net, 3, 0);
        net
    }

    /// Random chunk gradients touching random corners in random order
    /// (first-touch order, as the kernels make them; some corners twice, as
    /// the generic kernel may), leaving some corners untouched, grouped by
    /// blocks of `1 << shift` corners.
    fn chunks(net: &Network<f32>, rng: &mut Pcg64Mcg, shift: u32) -> Vec<ChunkGrad<f32>> {
        let (d, n) = (net.shape.feature_dim, net.geom.nx * net.geom.ny);
        (0..12)
            .map(|_| {
                let mut corner: Vec<u32> = (0..n as u32).filter(|_| unit(rng) < 0.1).collect();
                corner.retain(|c| c % 7 != 0 && !(40..80).contains(c));
                let twice: Vec<u32> = corner.iter().copied().filter(|_| unit(rng) < 0.1).collect();
                corner.extend(twice);
                for i in (1..corner.len()).rev() {
                    let j = ((unit(rng) * (i + 1) as f32) as usize).min(i);
                    corner.swap(i, j);
                }
                // Magnitudes over six decades, so that the order of the sums
                // shows in the bits.
                let val = (0..corner.len() * d)
                    .map(|_| (unit(rng) - 0.5) * 10f32.powi((unit(rng) * 6.0) as i32 - 3))
                    .collect();
                let mut c = ChunkGrad {
                    bce: unit(rng) as f64,
                    sl1: unit(rng) as f64,
                    eik: unit(rng) as f64,
                    mlp: (0..net.mlp_param_count())
                        .map(|_| unit(rng) as f64)
                        .collect(),
                    corner,
                    val,
                    block_start: Vec::new(),
                };
                c.group_by_block(d, shift, n);
                c
            })
            .collect()
    }

    /// The obvious form: a sequential scatter in chunk order, then Adam on
    /// the corners that ever received a gradient only.
    fn reference_steps(net: &mut Network<f32>, cfg: &TrainConfig, seed: u64) {
        let d = net.shape.feature_dim;
        let mut m = vec![0.0f32; net.features.len()];
        let mut v = vec![0.0f32; net.features.len()];
        let mut touched = vec![false; net.features.len() / d];
        let mut rng = derive(seed, 1, 2);
        for t in 1..=4 {
            let cs = chunks(net, &mut rng, 0);
            let mut grad = vec![0.0f32; net.features.len()];
            for c in &cs {
                for (q, &corner) in c.corner.iter().enumerate() {
                    touched[corner as usize] = true;
                    for i in 0..d {
                        grad[corner as usize * d + i] += c.val[q * d + i];
                    }
                }
            }
            let step = AdamStep::new(cfg, t);
            for (corner, _) in touched.iter().enumerate().filter(|(_, t)| **t) {
                for i in corner * d..corner * d + d {
                    adam_elem(&mut net.features[i], &mut m[i], &mut v[i], grad[i], &step);
                }
            }
        }
    }

    #[test]
    fn blocked_merge_and_adam_match_the_sparse_reference_at_any_thread_count() {
        let cfg = TrainConfig::default();
        let mut want = small_net();
        reference_steps(&mut want, &cfg, 9);
        let corners = want.geom.nx * want.geom.ny;
        // One block; blocks of 16 and 4 corners, some of which (corners 40
        // to 80) never get an entry; one corner per block.
        for (threads, shift) in [(1, GRID_BLOCK_SHIFT), (2, 4), (3, 2), (2, 0)] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let (got, live) = pool.install(|| {
                let mut net = small_net();
                let mut opt = Optimizer::with_blocks(&net, shift);
                let mut rng = derive(9, 1, 2);
                for t in 1..=4 {
                    let cs = chunks(&net, &mut rng, shift);
                    let (mlp, _, nonzero) = opt.accumulate(&cs);
                    assert!(nonzero);
                    opt.step(&mut net, &mlp, &cs, &AdamStep::new(&cfg, t));
                }
                assert!(opt.grid_grad.iter().all(|g| *g == 0.0));
                (net, opt.live)
            });
            let bits =
                |n: &Network<f32>| n.features.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&got), bits(&want), "{threads} threads, shift {shift}");
            assert_eq!(live.len(), corners.div_ceil(1 << shift));
            assert_eq!(live.iter().any(|l| !l), shift <= 4, "shift {shift}");
            // Untouched corners (every 7th) stayed at zero; touched ones moved.
            let d = got.shape.feature_dim;
            assert!(
                got.features
                    .chunks(d)
                    .step_by(7)
                    .all(|f| f.iter().all(|x| *x == 0.0))
            );
            assert!(got.features.iter().filter(|x| **x != 0.0).count() > got.features.len() / 4);
        }
    }

    /// Every entry of `c` lies in the block it is listed under, and the
    /// blocks cover every entry.
    fn assert_grouped(c: &ChunkGrad<f32>, d: usize, shift: u32, n_corners: usize) {
        let n_blocks = n_corners.div_ceil(1 << shift);
        assert_eq!(c.block_start.len(), n_blocks + 1);
        assert_eq!(*c.block_start.last().unwrap() as usize, c.corner.len());
        for b in 0..n_blocks {
            let (corners, vals) = c.block(b, d);
            assert_eq!(vals.len(), corners.len() * d);
            assert!(corners.iter().all(|&k| (k >> shift) as usize == b));
        }
    }

    #[test]
    fn both_kernels_group_their_entries_by_block() {
        // A 9.6 x 8.1 m grid: two blocks of 4,096 corners.
        let mc = ModelConfig::default();
        let geom = mc.geometry_for([0.0, 0.0, 9.6, 8.1]).unwrap();
        let mut net = Network::<f32>::zeros(mc.shape(), geom, mc.layer_norm_eps as f64);
        init_mlp(&mut net, 3, 0);
        let n_corners = net.geom.nx * net.geom.ny;
        assert!(n_corners > 1 << GRID_BLOCK_SHIFT, "{n_corners}");
        let pel = net.shape.pe_len();
        let mut rng = derive(2, 3, 4);
        let pool: Vec<PoolRay> = (0..400)
            .map(|_| {
                let a = unit(&mut rng) * std::f32::consts::TAU;
                PoolRay {
                    ox: 1.0 + 7.6 * unit(&mut rng),
                    oy: 1.0 + 6.1 * unit(&mut rng),
                    dx: a.cos(),
                    dy: a.sin(),
                    range: 0.3 + 0.5 * unit(&mut rng),
                }
            })
            .collect();
        let pe: Vec<f32> = (0..pool.len() * pel)
            .map(|_| unit(&mut rng) - 0.5)
            .collect();
        let cfg = TrainConfig {
            batch_rays: 300,
            ..TrainConfig::default()
        };
        let lp = LossParams::from(&cfg);
        let mut b = empty_batch(&cfg);
        sample_batch(&cfg, &pool, &pe, pel, 0, &mut b);
        let ws = crate::paper_gradient::PaperWorkspace::new();
        let paper = crate::paper_gradient::batch_chunks(&net, &b, &lp, &ws).unwrap();
        let generic = crate::gradient::batch_chunks::<F32s<TRAIN_LANES>>(&net, &b, &lp);
        let d = net.shape.feature_dim;
        for c in paper.iter().chain(&generic) {
            assert_grouped(c, d, GRID_BLOCK_SHIFT, n_corners);
        }
        let in_block = |cs: &[ChunkGrad<f32>], blk: usize| {
            cs.iter().map(|c| c.block(blk, d).0.len()).sum::<usize>()
        };
        assert!(in_block(&paper, 0) > 0 && in_block(&paper, 1) > 0);
    }

    #[test]
    fn grouping_by_block_keeps_each_blocks_entries_in_order() {
        let corner = vec![9u32, 0, 17, 3, 16, 8, 1, 31, 2, 9];
        let val: Vec<f32> = corner
            .iter()
            .enumerate()
            .flat_map(|(q, &c)| [c as f32, q as f32])
            .collect();
        let mut c = ChunkGrad {
            bce: 0.0,
            sl1: 0.0,
            eik: 0.0,
            mlp: Vec::new(),
            corner,
            val,
            block_start: Vec::new(),
        };
        c.group_by_block(2, 3, 32);
        assert_eq!(c.block_start, [0, 4, 7, 9, 10]);
        // Corner 9 twice, in its first order (entry 0, then entry 9).
        assert_eq!(
            c.block(1, 2),
            (&[9u32, 8, 9][..], &[9.0, 0.0, 8.0, 5.0, 9.0, 9.0][..])
        );
        assert_eq!(c.block(0, 2).0, [0, 3, 1, 2]);
        assert_eq!(c.block(3, 2).0, [31]);
    }

    /// Rays from the middle of [`small_net`]'s grid, ending inside it.
    fn small_pool(rng: &mut Pcg64Mcg, pel: usize) -> (Vec<PoolRay>, Vec<f32>) {
        let pool: Vec<PoolRay> = (0..300)
            .map(|_| {
                let a = unit(rng) * std::f32::consts::TAU;
                PoolRay {
                    ox: 0.6,
                    oy: 0.5,
                    dx: a.cos(),
                    dy: a.sin(),
                    range: 0.3 + 0.15 * unit(rng),
                }
            })
            .collect();
        let pe = (0..pool.len() * pel).map(|_| unit(rng) - 0.5).collect();
        (pool, pe)
    }

    /// Every field of every chunk gradient, as bits (per chunk: the loss
    /// sums, the MLP gradient, then each corner with its values).
    fn chunk_bits(chunks: &[ChunkGrad<f32>]) -> Vec<Vec<u64>> {
        chunks
            .iter()
            .map(|c| {
                let mut v: Vec<u64> = [c.bce, c.sl1, c.eik].map(f64::to_bits).to_vec();
                v.extend(c.mlp.iter().map(|x| x.to_bits()));
                let d = c.val.len() / c.corner.len().max(1);
                for (q, &corner) in c.corner.iter().enumerate() {
                    v.push(corner as u64);
                    v.extend(c.val[q * d..(q + 1) * d].iter().map(|x| x.to_bits() as u64));
                }
                v.push(c.val.len() as u64);
                v
            })
            .collect()
    }

    #[test]
    fn a_kept_kernel_workspace_gives_what_a_fresh_one_gives() {
        use crate::paper_gradient::{PaperWorkspace, batch_chunks};
        let net = small_net();
        let pel = net.shape.pe_len();
        let (pool, pe) = small_pool(&mut derive(4, 5, 6), pel);
        let kept_outside = PaperWorkspace::new();
        for threads in [1, 3] {
            let tp = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            tp.install(|| {
                let kept = PaperWorkspace::new();
                // Changing sample counts between calls, and batches that do
                // not fill the last chunk.
                for (it, (rays, (tr, free))) in [(200, (6, 5)), (77, (5, 2)), (130, (6, 5))]
                    .into_iter()
                    .enumerate()
                {
                    let cfg = TrainConfig {
                        batch_rays: rays,
                        n_truncated: tr,
                        n_free: free,
                        ..TrainConfig::default()
                    };
                    let lp = LossParams::from(&cfg);
                    let mut b = empty_batch(&cfg);
                    sample_batch(&cfg, &pool, &pe, pel, it, &mut b);
                    let fresh = batch_chunks(&net, &b, &lp, &PaperWorkspace::new()).unwrap();
                    assert!(fresh.iter().any(|c| !c.corner.is_empty()));
                    for ws in [&kept, &kept_outside] {
                        let got = batch_chunks(&net, &b, &lp, ws).unwrap();
                        assert!(
                            chunk_bits(&got) == chunk_bits(&fresh),
                            "{threads} threads, call {it}"
                        );
                    }
                }
            });
        }
    }

    fn empty_batch(cfg: &TrainConfig) -> Batch<f32> {
        Batch {
            n_rays: cfg.batch_rays,
            surf_per_ray: cfg.n_truncated + cfg.n_occupied,
            free_per_ray: cfg.n_free,
            surf_x: Vec::new(),
            surf_y: Vec::new(),
            surf_t: Vec::new(),
            ray_pe: Vec::new(),
            free_x: Vec::new(),
            free_y: Vec::new(),
        }
    }

    /// The obvious form of [`sample_batch`]: one ray at a time, drawing as
    /// it goes.
    fn reference_batch(
        cfg: &TrainConfig,
        pool: &[PoolRay],
        pe: &[f32],
        pel: usize,
        it: usize,
    ) -> Batch<f32> {
        let mut rng = derive(cfg.seed, 0x5A3B, it as u64);
        let mut b = empty_batch(cfg);
        for _ in 0..cfg.batch_rays {
            let idx = ((rng.next_u64() as u128 * pool.len() as u128) >> 64) as usize;
            let r = pool[idx];
            b.ray_pe.extend_from_slice(&pe[idx * pel..(idx + 1) * pel]);
            let (ex, ey) = (r.ox + r.range * r.dx, r.oy + r.range * r.dy);
            for _ in 0..cfg.n_truncated {
                let t = unit(&mut rng) * cfg.truncation;
                b.surf_x.push(ex - t * r.dx);
                b.surf_y.push(ey - t * r.dy);
                b.surf_t.push(t);
            }
            for _ in 0..cfg.n_occupied {
                let t = unit(&mut rng) * cfg.occupied_depth;
                b.surf_x.push(ex + t * r.dx);
                b.surf_y.push(ey + t * r.dy);
                b.surf_t.push(-t);
            }
            let free_len = (r.range - cfg.truncation).max(0.0);
            for _ in 0..cfg.n_free {
                let u = unit(&mut rng) * free_len;
                b.free_x.push(r.ox + u * r.dx);
                b.free_y.push(r.oy + u * r.dy);
            }
        }
        b
    }

    #[test]
    fn batch_sampling_in_parallel_places_what_one_ray_at_a_time_does() {
        let mut rng = derive(5, 6, 7);
        let pel = 3;
        let pool: Vec<PoolRay> = (0..997)
            .map(|_| PoolRay {
                ox: unit(&mut rng) * 10.0,
                oy: unit(&mut rng) * 10.0,
                dx: unit(&mut rng) - 0.5,
                dy: unit(&mut rng) - 0.5,
                range: unit(&mut rng) * 5.0,
            })
            .collect();
        let pe: Vec<f32> = (0..pool.len() * pel).map(|_| unit(&mut rng)).collect();
        // Batches that do not fill the last task, and one without free samples.
        for (rays, free) in [(1000, 5), (300, 0), (1, 2)] {
            let cfg = TrainConfig {
                batch_rays: rays,
                n_free: free,
                seed: 11,
                ..TrainConfig::default()
            };
            let mut got = empty_batch(&cfg);
            for it in [0, 3] {
                sample_batch(&cfg, &pool, &pe, pel, it, &mut got);
                let want = reference_batch(&cfg, &pool, &pe, pel, it);
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                for (g, w) in [
                    (&got.surf_x, &want.surf_x),
                    (&got.surf_y, &want.surf_y),
                    (&got.surf_t, &want.surf_t),
                    (&got.ray_pe, &want.ray_pe),
                    (&got.free_x, &want.free_x),
                    (&got.free_y, &want.free_y),
                ] {
                    assert_eq!(bits(g), bits(w), "{rays} rays, {free} free, iteration {it}");
                }
            }
        }
    }

    /// Scans of random poses (some de-skewed) with random ranges, some of
    /// them invalid, and one scan without any valid return.
    fn random_scans(rng: &mut Pcg64Mcg) -> Vec<PosedScan> {
        let mut scans: Vec<PosedScan> = (0..40)
            .map(|k| {
                let pose = [
                    20.0 * unit(rng) as f64 - 10.0,
                    20.0 * unit(rng) as f64 - 10.0,
                    7.0 * unit(rng) as f64 - 3.5,
                ];
                let end = [pose[0] + 0.1, pose[1] - 0.05, pose[2] + 0.2];
                PosedScan {
                    laser_pose: pose,
                    sweep_end_pose: (k % 3 == 0).then_some(end),
                    angle_min: -2.3,
                    angle_increment: 0.01,
                    range_min: 0.05,
                    range_max: 30.0,
                    ranges: (0..460)
                        .map(|_| match (unit(rng) * 10.0) as u32 {
                            0 => f32::NAN,
                            1 => 40.0,
                            _ => 29.0 * unit(rng),
                        })
                        .collect(),
                }
            })
            .collect();
        scans[7].ranges.iter_mut().for_each(|r| *r = 0.0);
        scans
    }

    /// The obvious form of [`scan_extent`]: one sequential pass over every
    /// end point and laser position.
    fn reference_extent(scans: &[PosedScan]) -> ([f64; 4], u64) {
        let mut bb = NO_BOUNDS;
        let mut dropped = 0;
        for s in scans {
            let mut has = false;
            for i in 0..s.ranges.len() {
                match s.end_point(i) {
                    Some([x, y]) => {
                        grow(&mut bb, x, y);
                        has = true;
                    }
                    None => dropped += 1,
                }
            }
            if has {
                grow(&mut bb, s.laser_pose[0], s.laser_pose[1]);
                if let Some([x, y, _]) = s.sweep_end_pose {
                    grow(&mut bb, x, y);
                }
            }
        }
        (bb, dropped)
    }

    #[test]
    fn the_parallel_set_up_gives_the_sequential_bounds_pool_and_first_error() {
        let mut rng = derive(5, 6, 7);
        let scans = random_scans(&mut rng);
        let shape = ModelConfig::default().shape();
        let (want_bb, want_dropped) = reference_extent(&scans);
        let mut want_rays = Vec::new();
        let mut want_pe = Vec::new();
        for s in scans.iter().step_by(3) {
            let (r, p) = RayPool::scan_rays(s, &shape);
            want_rays.extend(
                r.iter()
                    .map(|r| [r.ox, r.oy, r.dx, r.dy, r.range].map(f32::to_bits)),
            );
            want_pe.extend(p.iter().map(|v| v.to_bits()));
        }
        let mut bad = scans.clone();
        bad[9].angle_increment = f32::INFINITY;
        bad[31].laser_pose[2] = f64::NAN;
        for threads in [1, 2, 3] {
            let tp = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            tp.install(|| {
                let (bb, dropped) = scan_extent(&scans).unwrap();
                assert_eq!(bb.map(f64::to_bits), want_bb.map(f64::to_bits));
                assert_eq!(dropped, want_dropped);
                let pool = RayPool::new(&scans, 3, &shape);
                assert_eq!(pool.scans_used, 14);
                let rays: Vec<_> = pool
                    .rays
                    .iter()
                    .map(|r| [r.ox, r.oy, r.dx, r.dy, r.range].map(f32::to_bits))
                    .collect();
                assert_eq!(rays, want_rays);
                assert_eq!(
                    pool.pe.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    want_pe
                );
                let err = scan_extent(&bad).unwrap_err();
                assert!(matches!(err, EnmError::BadScan { index: 9, .. }), "{err}");
            });
        }
        // The scan pool itself against the formulas it applies.
        let s = &scans[0];
        let (rays, pe) = RayPool::scan_rays(s, &shape);
        let valid: Vec<usize> = (0..s.ranges.len())
            .filter(|&i| s.is_valid_return(s.ranges[i]))
            .collect();
        assert_eq!(rays.len(), valid.len());
        assert_eq!(pe.len(), valid.len() * shape.pe_len());
        let ([x, y], a) = s.beam(valid[4]);
        assert_eq!(rays[4].ox, x as f32);
        assert_eq!(rays[4].oy, y as f32);
        assert_eq!(rays[4].dx, libm::cos(a) as f32);
        assert_eq!(rays[4].range, s.ranges[valid[4]]);
        assert_eq!(pe[4 * shape.pe_len()], libm::cos(a) as f32);
    }
}
