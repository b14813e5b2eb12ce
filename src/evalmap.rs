//! Map quality of an ENM against a world's exact geometry (`enmbench eval-map`).
//!
//! Everything here is in the `map` frame, in metres and radians; reported
//! errors are converted to centimetres only in [`EvalReport`].
//!
//! Definitions (one place, used by the CLI, the JSON summary and the tests):
//! - **Band points**: points drawn uniformly (seeded) over the world's bounds
//!   and kept when the exact signed distance `s` satisfies `|s| <= band`
//!   (default 0.25 m). The *free side* is `0 < s <= band`, the side the ENM is
//!   trained on in front of surfaces; the *two-sided* set also holds points
//!   inside solids (the ENM only sees 0.1 m behind a surface).
//! - **Known**: a point is scored only when the ENM considers it known (its
//!   grid cell was touched by training, see the `enm` crate); the fraction of
//!   band points that are unknown is reported as the coverage gap.
//! - **SDF MAE**: mean of `|enm_sdf - exact_sdf|` over known band points.
//! - **Sign accuracy**: among known band points with
//!   `sign_min <= |s| <= band` (default 0.02..0.25 m), the fraction where the
//!   ENM's SDF has the sign of the exact one (a prediction of exactly 0 counts
//!   as free). Points closer than `sign_min` are excluded because a few
//!   millimetres of error flip them without the map being wrong.
//! - **PSDF points**: from random free poses (seeded, clearance
//!   `pose_clearance`), rays in uniform random directions are cast with the
//!   exact ray caster; on a ray that hits at distance `h`, points at
//!   `t ~ U[0, min(band, h)]` before the hit get the exact PSDF `t` (the
//!   distance along the ray to the surface), compared with
//!   `Enm::psdf(x, y, ray angle)`.

use enm::Enm;
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;
use serde::Serialize;
use sim::{DVec2, PosePosition, SolidKind, StaticGeometry};
use std::path::Path;

/// Settings of one evaluation. Defaults are the figures issue 3 asks for.
#[derive(Clone, Debug, Serialize)]
pub struct EvalConfig {
    /// Seed of every random draw (points, poses, ray directions).
    pub seed: u64,
    /// Half-width of the surface band, metres (0.25).
    pub band: f64,
    /// Smallest |exact SDF| counted by the sign accuracy, metres (0.02).
    pub sign_min: f64,
    /// Number of band points to draw for the SDF metrics.
    pub band_points: usize,
    /// Number of random free poses for the PSDF metric.
    pub poses: usize,
    /// Rays cast from each pose.
    pub rays_per_pose: usize,
    /// Points sampled on each ray that hits a surface.
    pub samples_per_ray: usize,
    /// Maximum ray length, metres (UTM-30LX: 30).
    pub max_range: f64,
    /// Clearance of the random poses from every solid, metres.
    pub pose_clearance: f64,
    /// Image pixel size, metres.
    pub pixel: f64,
    /// SDF colour scale clip, metres.
    pub sdf_clip: f64,
    /// Error colour scale clip, metres.
    pub error_clip: f64,
    /// Repetitions of the throughput measurement (the median is reported).
    pub throughput_reps: usize,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            seed: 0,
            band: 0.25,
            sign_min: 0.02,
            band_points: 200_000,
            poses: 400,
            rays_per_pose: 128,
            samples_per_ray: 4,
            max_range: 30.0,
            pose_clearance: 0.2,
            pixel: 0.02,
            sdf_clip: 1.0,
            error_clip: 0.10,
            throughput_reps: 5,
        }
    }
}

/// Errors of the evaluation itself (loading is the caller's business).
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The world has no solids, so there is no surface to evaluate against.
    #[error("the world has no solids: there are no surfaces to evaluate the map against")]
    EmptyWorld,
    /// A setting is out of range.
    #[error("invalid eval-map setting: {0}")]
    InvalidConfig(String),
    /// Writing an image failed.
    #[error("cannot write image {path}: {message}")]
    Image { path: String, message: String },
}

impl EvalConfig {
    /// Checks the settings; tells the user which one is wrong.
    pub fn validate(&self) -> Result<(), EvalError> {
        let bad = |m: String| Err(EvalError::InvalidConfig(m));
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !pos(self.band) {
            return bad(format!("band must be > 0 m, got {}", self.band));
        }
        if !(self.sign_min.is_finite() && self.sign_min >= 0.0 && self.sign_min < self.band) {
            return bad(format!(
                "sign_min must be in [0, band) m, got {}",
                self.sign_min
            ));
        }
        if self.band_points == 0 {
            return bad("band_points must be at least 1".into());
        }
        if self.poses == 0 || self.rays_per_pose == 0 || self.samples_per_ray == 0 {
            return bad("poses, rays_per_pose and samples_per_ray must be at least 1".into());
        }
        let clearance_ok = self.pose_clearance.is_finite() && self.pose_clearance >= 0.0;
        if !(pos(self.max_range) && clearance_ok) {
            return bad("max_range must be > 0 m and pose_clearance >= 0 m".into());
        }
        if !pos(self.pixel) || !pos(self.sdf_clip) || !pos(self.error_clip) {
            return bad("pixel, sdf_clip and error_clip must be > 0 m".into());
        }
        if self.throughput_reps == 0 {
            return bad("throughput_reps must be at least 1".into());
        }
        Ok(())
    }
}

/// Uniform `f64` in [0, 1) from 53 random bits (portable).
fn unit(rng: &mut Pcg64Mcg) -> f64 {
    use rand::Rng;
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

// ---------------------------------------------------------------------------
// Known / unknown space of the ENM.

/// The ENM's known-space mask: a point is known when it lies in a grid cell
/// touched by training (exactly the rule the query kernel uses to return
/// [`enm::UNKNOWN_DISTANCE`]).
pub struct KnownMask {
    geom: enm::net::GridGeom,
    cells: Vec<bool>,
}

impl KnownMask {
    /// Mask of `model`.
    pub fn new(model: &Enm) -> Self {
        KnownMask {
            geom: model.network().geom,
            cells: enm::query::known_cells(model.network()),
        }
    }

    /// Is the map-frame point (x, y) (metres) known?
    pub fn is_known(&self, x: f32, y: f32) -> bool {
        self.geom
            .locate(x, y)
            .is_some_and(|(c, _, _)| self.cells[c])
    }
}

// ---------------------------------------------------------------------------
// Error statistics.

/// Absolute-error statistics over a set of points, metres.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ErrorStats {
    /// Points in the set.
    pub points: usize,
    /// Of those, points the ENM considers unknown (not scored).
    pub unknown: usize,
    /// Fraction of the set that is unknown, 0..1.
    pub unknown_fraction: f64,
    /// Mean absolute error over the known points (None when there are none).
    pub mae: Option<f64>,
    /// Mean signed error `pred - exact` over the known points: > 0 when the
    /// ENM overestimates the distance.
    pub bias: Option<f64>,
    /// Median absolute error.
    pub median: Option<f64>,
    /// 90th percentile.
    pub p90: Option<f64>,
    /// 99th percentile.
    pub p99: Option<f64>,
    /// Largest absolute error.
    pub max: Option<f64>,
}

/// Absolute errors `|pred - exact|` over the points with `keep[i]`, scoring
/// only the known ones. The mean is a sequential f64 sum in index order, so it
/// does not depend on threads.
pub fn error_stats(pred: &[f32], exact: &[f64], known: &[bool], keep: &[bool]) -> ErrorStats {
    let mut errs = Vec::new();
    let mut signed = 0.0f64;
    let mut points = 0;
    let mut unknown = 0;
    for i in 0..pred.len() {
        if !keep[i] {
            continue;
        }
        points += 1;
        if !known[i] {
            unknown += 1;
            continue;
        }
        let d = pred[i] as f64 - exact[i];
        signed += d;
        errs.push(d.abs());
    }
    let mae = (!errs.is_empty()).then(|| errs.iter().sum::<f64>() / errs.len() as f64);
    let bias = (!errs.is_empty()).then(|| signed / errs.len() as f64);
    errs.sort_by(f64::total_cmp);
    let pct = |q: f64| -> Option<f64> {
        if errs.is_empty() {
            return None;
        }
        let i = ((errs.len() - 1) as f64 * q).round() as usize;
        Some(errs[i])
    };
    ErrorStats {
        points,
        unknown,
        unknown_fraction: if points == 0 {
            0.0
        } else {
            unknown as f64 / points as f64
        },
        mae,
        bias,
        median: pct(0.5),
        p90: pct(0.9),
        p99: pct(0.99),
        max: errs.last().copied(),
    }
}

/// Sign agreement over known points with `keep[i]`.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SignStats {
    /// Known points scored.
    pub points: usize,
    /// Points where the predicted sign equals the exact one.
    pub correct: usize,
    /// `correct / points` (None when no point was scored).
    pub accuracy: Option<f64>,
}

/// Sign agreement: `pred >= 0` (free) against `exact > 0`, over known points
/// with `keep[i]`.
pub fn sign_stats(pred: &[f32], exact: &[f64], known: &[bool], keep: &[bool]) -> SignStats {
    let mut points = 0;
    let mut correct = 0;
    for i in 0..pred.len() {
        if keep[i] && known[i] {
            points += 1;
            if (pred[i] >= 0.0) == (exact[i] > 0.0) {
                correct += 1;
            }
        }
    }
    SignStats {
        points,
        correct,
        accuracy: (points > 0).then(|| correct as f64 / points as f64),
    }
}

// ---------------------------------------------------------------------------
// Band points (SDF metrics).

/// Points near surfaces with their exact signed distance.
#[derive(Clone, Debug, Default)]
pub struct BandPoints {
    /// Map-frame x, metres (f32, as the ENM is queried).
    pub xs: Vec<f32>,
    /// Map-frame y, metres.
    pub ys: Vec<f32>,
    /// Exact signed distance at `(xs[i], ys[i])`, metres.
    pub exact: Vec<f64>,
    /// Kind of the nearest solid.
    pub kind: Vec<SolidKind>,
    /// Whether the point lies within `band` of a surface corner (see
    /// [`surface_corners`]).
    pub near_corner: Vec<bool>,
    /// See [`view_quality`]; empty when not computed.
    pub view: Vec<Option<f64>>,
    /// Uniform candidates drawn to find them.
    pub candidates: usize,
}

/// Candidates per batch (drawn sequentially, evaluated in parallel).
const BATCH: usize = 16_384;

/// Draws points uniformly over `bounds` (min, max; metres) until `n` of them
/// have `|exact SDF| <= band`, or gives up after `200 n` candidates (a world
/// whose surfaces cover almost nothing). Deterministic for a seed; the exact
/// distances are computed in parallel but collected in draw order.
pub fn sample_band_points(
    geometry: &StaticGeometry,
    bounds: (DVec2, DVec2),
    band: f64,
    n: usize,
    seed: u64,
    progress: &(dyn Fn(u64) + Sync),
) -> BandPoints {
    let mut rng = Pcg64Mcg::seed_from_u64(seed ^ 0x5344_465f_6261_6e64);
    let (lo, hi) = bounds;
    let size = hi - lo;
    let kinds = geometry.kinds();
    let mut out = BandPoints::default();
    let cap = n.saturating_mul(200);
    while out.xs.len() < n && out.candidates < cap {
        let cand: Vec<(f32, f32)> = (0..BATCH)
            .map(|_| {
                let x = (lo.x + unit(&mut rng) * size.x) as f32;
                let y = (lo.y + unit(&mut rng) * size.y) as f32;
                (x, y)
            })
            .collect();
        out.candidates += BATCH;
        let exact: Vec<(f64, Option<usize>)> = cand
            .par_iter()
            .map(|&(x, y)| geometry.nearest_shape(DVec2::new(x as f64, y as f64)))
            .collect();
        for (&(x, y), &(s, shape)) in cand.iter().zip(&exact) {
            if out.xs.len() == n {
                break;
            }
            if s.abs() <= band {
                out.xs.push(x);
                out.ys.push(y);
                out.exact.push(s);
                out.kind
                    .push(shape.map(|i| kinds[i]).unwrap_or(SolidKind::Wall));
                progress(1);
            }
        }
    }
    let corners = surface_corners(geometry);
    out.near_corner = (0..out.xs.len())
        .into_par_iter()
        .map(|i| {
            let p = DVec2::new(out.xs[i] as f64, out.ys[i] as f64);
            corners.iter().any(|c| c.distance(p) <= band)
        })
        .collect();
    out
}

/// Polygon vertices that lie on the surface of the union of solids (not
/// buried inside another solid), metres: the convex corners of furniture and
/// walls and the concave corners where walls meet. Circles have none.
pub fn surface_corners(geometry: &StaticGeometry) -> Vec<DVec2> {
    let mut out = Vec::new();
    for shape in geometry.shapes() {
        if let sim::Shape::Polygon(vs) = shape {
            for &v in vs {
                if geometry.signed_distance(v) > -1e-6 {
                    out.push(v);
                }
            }
        }
    }
    out
}

/// Points every `step` metres along a polyline (vertices included).
pub fn sample_polyline(route: &[DVec2], step: f64) -> Vec<DVec2> {
    let mut out = Vec::new();
    for w in route.windows(2) {
        let d = w[1] - w[0];
        let n = ((d.length() / step).ceil() as usize).max(1);
        for k in 0..n {
            out.push(w[0] + d * (k as f64 / n as f64));
        }
    }
    if let Some(last) = route.last() {
        out.push(*last);
    }
    out
}

/// How well the surface point nearest to each free-side band point was seen
/// from `viewpoints` (e.g. samples of the world's mapping route): the largest
/// cosine of the incidence angle (between the line of sight and the surface
/// normal) over the viewpoints within `max_range` metres that see it
/// unoccluded; `None` when none does, or for points inside solids. A proxy
/// for what the LiDAR observed during mapping, computed from the exact
/// geometry only.
pub fn view_quality(
    geometry: &StaticGeometry,
    viewpoints: &[DVec2],
    pts: &BandPoints,
    max_range: f64,
    progress: &(dyn Fn(u64) + Sync),
) -> Vec<Option<f64>> {
    const H: f64 = 1e-4;
    (0..pts.xs.len())
        .into_par_iter()
        .map(|i| {
            let s = pts.exact[i];
            if s <= 0.0 {
                return None;
            }
            if i % 1024 == 0 {
                progress(1024);
            }
            let p = DVec2::new(pts.xs[i] as f64, pts.ys[i] as f64);
            let sd = |q: DVec2| geometry.signed_distance(q);
            let g = DVec2::new(
                sd(p + DVec2::X * H) - sd(p - DVec2::X * H),
                sd(p + DVec2::Y * H) - sd(p - DVec2::Y * H),
            );
            let len = g.length();
            if len.is_nan() || len == 0.0 {
                return None;
            }
            let n = g / len;
            let q = p - n * s;
            let mut best: Option<f64> = None;
            for &r in viewpoints {
                let v = q - r;
                let d = v.length();
                if !(d > 1e-6 && d <= max_range) {
                    continue;
                }
                let dir = v / d;
                let c = -dir.dot(n);
                if c <= 0.0 || best.is_some_and(|b| b >= c) {
                    continue;
                }
                if geometry
                    .ray_cast(r, dir, d + 0.05)
                    .is_some_and(|h| (h - d).abs() <= 0.01)
                {
                    best = Some(c);
                }
            }
            best
        })
        .collect()
}

// ---------------------------------------------------------------------------
// Ray samples (PSDF metric).

/// A point on a simulated ray with its exact projective signed distance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RaySample {
    /// Map-frame x, metres.
    pub x: f64,
    /// Map-frame y, metres.
    pub y: f64,
    /// Map-frame ray direction, radians.
    pub angle: f64,
    /// Exact PSDF: distance along the ray from the point to the surface hit,
    /// metres.
    pub t: f64,
}

/// Casts the ray from `origin` along `angle` (radians) with the exact ray
/// caster and, if it hits within `max_range`, places one point for each
/// `u` in `us` (values in [0, 1]) at distance `t = u * min(band, hit)` before
/// the hit. The exact PSDF at such a point is `t`: the ray from there along
/// the same direction first meets the same surface. Returns the hit distance
/// (metres) and the samples, or `None` when the ray hits nothing.
pub fn ray_samples(
    geometry: &StaticGeometry,
    origin: DVec2,
    angle: f64,
    max_range: f64,
    band: f64,
    us: &[f64],
) -> Option<(f64, Vec<RaySample>)> {
    let dir = DVec2::new(libm::cos(angle), libm::sin(angle));
    let hit = geometry.ray_cast(origin, dir, max_range)?;
    let span = band.min(hit);
    let samples = us
        .iter()
        .map(|&u| {
            let t = u * span;
            let p = origin + dir * (hit - t);
            RaySample {
                x: p.x,
                y: p.y,
                angle,
                t,
            }
        })
        .collect();
    Some((hit, samples))
}

/// PSDF evaluation points.
#[derive(Clone, Debug, Default)]
pub struct PsdfPoints {
    /// Samples on rays that hit a surface.
    pub samples: Vec<RaySample>,
    /// Poses used (some draws may fail in cramped worlds).
    pub poses: usize,
    /// Rays cast.
    pub rays: usize,
    /// Rays that hit nothing within the range.
    pub misses: usize,
}

/// Draws `cfg.poses` free poses and `cfg.rays_per_pose` random ray
/// directions from each; see [`ray_samples`]. All random numbers are drawn
/// sequentially from one seeded stream before the (parallel) ray casts, so
/// the result does not depend on threads.
pub fn sample_psdf_points(
    geometry: &StaticGeometry,
    bounds: (DVec2, DVec2),
    cfg: &EvalConfig,
    progress: &(dyn Fn(u64) + Sync),
) -> PsdfPoints {
    let mut rng = Pcg64Mcg::seed_from_u64(cfg.seed ^ 0x5053_4446_7261_7973);
    struct Job {
        origin: DVec2,
        angles: Vec<f64>,
        us: Vec<f64>,
    }
    let mut jobs = Vec::new();
    for _ in 0..cfg.poses {
        let Some(pose) = geometry.sample_free_pose(&mut rng, bounds, cfg.pose_clearance, 1000)
        else {
            continue;
        };
        let angles = (0..cfg.rays_per_pose)
            .map(|_| (unit(&mut rng) * 2.0 - 1.0) * std::f64::consts::PI)
            .collect();
        let us = (0..cfg.rays_per_pose * cfg.samples_per_ray)
            .map(|_| unit(&mut rng))
            .collect();
        jobs.push(Job {
            origin: pose.position(),
            angles,
            us,
        });
    }
    let k = cfg.samples_per_ray;
    let per_pose: Vec<(Vec<RaySample>, usize)> = jobs
        .par_iter()
        .map(|job| {
            let mut samples = Vec::new();
            let mut misses = 0;
            for (r, &a) in job.angles.iter().enumerate() {
                match ray_samples(
                    geometry,
                    job.origin,
                    a,
                    cfg.max_range,
                    cfg.band,
                    &job.us[r * k..(r + 1) * k],
                ) {
                    Some((_, s)) => samples.extend(s),
                    None => misses += 1,
                }
            }
            progress(1);
            (samples, misses)
        })
        .collect();
    let mut out = PsdfPoints {
        poses: jobs.len(),
        rays: jobs.len() * cfg.rays_per_pose,
        ..PsdfPoints::default()
    };
    for (s, m) in per_pose {
        out.samples.extend(s);
        out.misses += m;
    }
    out
}

// ---------------------------------------------------------------------------
// Throughput.

/// Median queries per second of `Enm::query_batch` (SDF + PSDF) over the
/// given points, from `reps` repetitions. A figure, not a test assertion.
pub fn query_throughput(model: &Enm, xs: &[f32], ys: &[f32], angles: &[f32], reps: usize) -> f64 {
    let n = xs.len();
    if n == 0 {
        return 0.0;
    }
    let mut sdf = vec![0.0f32; n];
    let mut psdf = vec![0.0f32; n];
    // Warm-up (page faults, thread pool start).
    model.query_batch(xs, ys, angles, &mut sdf, &mut psdf);
    let mut rates: Vec<f64> = (0..reps)
        .map(|_| {
            let t0 = std::time::Instant::now();
            model.query_batch(xs, ys, angles, &mut sdf, &mut psdf);
            n as f64 / t0.elapsed().as_secs_f64().max(1e-9)
        })
        .collect();
    rates.sort_by(f64::total_cmp);
    rates[rates.len() / 2]
}

// ---------------------------------------------------------------------------
// Images.

/// Raster of the predicted and exact SDF over the world bounds.
pub struct SdfRaster {
    /// Columns.
    pub width: usize,
    /// Rows (row 0 is the top, i.e. the largest y).
    pub height: usize,
    /// Pixel size, metres.
    pub pixel: f64,
    /// Predicted SDF per pixel centre, metres; NaN where unknown.
    pub pred: Vec<f32>,
    /// Exact SDF per pixel centre, metres.
    pub exact: Vec<f64>,
}

/// Largest raster (pixels); the pixel size grows to stay under it.
pub const MAX_PIXELS: usize = 16_000_000;

/// Evaluates the ENM and the exact SDF at every pixel centre over `bounds`
/// (rows in parallel, results independent of threads). `pixel` is enlarged
/// if the raster would exceed [`MAX_PIXELS`].
pub fn rasterize(
    model: &Enm,
    geometry: &StaticGeometry,
    bounds: (DVec2, DVec2),
    pixel: f64,
    progress: &(dyn Fn(u64) + Sync),
) -> SdfRaster {
    let (lo, hi) = bounds;
    let size = hi - lo;
    let mut pixel = pixel;
    let dims = |p: f64| {
        (
            ((size.x / p).ceil() as usize).max(1),
            ((size.y / p).ceil() as usize).max(1),
        )
    };
    while {
        let (w, h) = dims(pixel);
        w.saturating_mul(h) > MAX_PIXELS
    } {
        pixel *= 1.25;
    }
    let (width, height) = dims(pixel);
    let mask = KnownMask::new(model);
    let rows: Vec<(Vec<f32>, Vec<f64>)> = (0..height)
        .into_par_iter()
        .map(|r| {
            let y = hi.y - (r as f64 + 0.5) * pixel;
            let xs: Vec<f32> = (0..width)
                .map(|c| (lo.x + (c as f64 + 0.5) * pixel) as f32)
                .collect();
            let ys = vec![y as f32; width];
            let mut pred = vec![0.0f32; width];
            model.sdf_batch(&xs, &ys, &mut pred);
            for c in 0..width {
                if !mask.is_known(xs[c], ys[c]) {
                    pred[c] = f32::NAN;
                }
            }
            let exact = xs
                .iter()
                .map(|&x| geometry.signed_distance(DVec2::new(x as f64, y as f32 as f64)))
                .collect();
            progress(1);
            (pred, exact)
        })
        .collect();
    let mut pred = Vec::with_capacity(width * height);
    let mut exact = Vec::with_capacity(width * height);
    for (p, e) in rows {
        pred.extend(p);
        exact.extend(e);
    }
    SdfRaster {
        width,
        height,
        pixel,
        pred,
        exact,
    }
}

/// Phantom surfaces: among known pixels farther than `band` from every
/// solid (exact SDF > band), the fraction where the ENM predicts an SDF below
/// zero, i.e. an obstacle that is not in the world (e.g. people walking
/// through the mapping run). `None` when no pixel qualifies.
pub fn phantom_fraction(raster: &SdfRaster, band: f64) -> Option<f64> {
    let mut n = 0usize;
    let mut bad = 0usize;
    for (p, e) in raster.pred.iter().zip(&raster.exact) {
        if !p.is_nan() && *e > band {
            n += 1;
            if *p < 0.0 {
                bad += 1;
            }
        }
    }
    (n > 0).then(|| bad as f64 / n as f64)
}

const GREY: [u8; 3] = [128, 128, 128];

fn lerp_rgb(a: [f64; 3], b: [f64; 3], u: f64) -> [u8; 3] {
    let u = u.clamp(0.0, 1.0);
    [0, 1, 2].map(|i| (a[i] + (b[i] - a[i]) * u).round().clamp(0.0, 255.0) as u8)
}

/// Diverging colour of a signed distance `s` (metres) clipped to `±clip`:
/// white at 0, red towards free space, blue towards the inside of solids.
pub fn diverging(s: f64, clip: f64) -> [u8; 3] {
    let u = (s / clip).clamp(-1.0, 1.0);
    if u >= 0.0 {
        lerp_rgb([255.0, 255.0, 255.0], [178.0, 24.0, 43.0], u)
    } else {
        lerp_rgb([255.0, 255.0, 255.0], [33.0, 102.0, 172.0], -u)
    }
}

/// Sequential colour of an error `e` (metres) clipped to `clip`: dark blue at
/// 0, through magenta and orange, to yellow at and above `clip`.
pub fn sequential(e: f64, clip: f64) -> [u8; 3] {
    const STOPS: [[f64; 3]; 4] = [
        [13.0, 8.0, 135.0],
        [204.0, 71.0, 120.0],
        [248.0, 149.0, 64.0],
        [240.0, 249.0, 33.0],
    ];
    let u = (e / clip).clamp(0.0, 1.0) * (STOPS.len() - 1) as f64;
    let i = (u.floor() as usize).min(STOPS.len() - 2);
    lerp_rgb(STOPS[i], STOPS[i + 1], u - i as f64)
}

/// Marks pixels where `value` changes sign towards the right or lower
/// neighbour (the zero level), ignoring NaN.
fn zero_level(values: &[f64], width: usize, height: usize) -> Vec<bool> {
    let mut z = vec![false; values.len()];
    for r in 0..height {
        for c in 0..width {
            let i = r * width + c;
            let v = values[i];
            if v.is_nan() {
                continue;
            }
            let mut check = |j: usize| {
                let w = values[j];
                if !w.is_nan() && (v > 0.0) != (w > 0.0) {
                    z[i] = true;
                }
            };
            if c + 1 < width {
                check(i + 1);
            }
            if r + 1 < height {
                check(i + width);
            }
        }
    }
    z
}

fn save_rgb(path: &Path, width: usize, height: usize, pixels: &[[u8; 3]]) -> Result<(), EvalError> {
    let mut img = image::RgbImage::new(width as u32, height as u32);
    for (i, p) in pixels.iter().enumerate() {
        img.put_pixel((i % width) as u32, (i / width) as u32, image::Rgb(*p));
    }
    let image_err = |message: String| EvalError::Image {
        path: path.display().to_string(),
        message,
    };
    let mut png = std::io::Cursor::new(Vec::new());
    img.write_to(&mut png, image::ImageFormat::Png)
        .map_err(|e| image_err(e.to_string()))?;
    logio::fsutil::write_file(path, png.get_ref()).map_err(|e| image_err(e.to_string()))
}

/// File names of the images, relative to the output directory.
pub const IMAGE_PRED: &str = "sdf_pred.png";
/// Exact SDF image.
pub const IMAGE_EXACT: &str = "sdf_exact.png";
/// Absolute error image.
pub const IMAGE_ERROR: &str = "sdf_error.png";

/// Writes the three images into `dir`:
/// - `sdf_pred.png`, `sdf_exact.png`: [`diverging`] colours clipped to
///   `sdf_clip`, the zero level in black, unknown pixels grey;
/// - `sdf_error.png`: `|pred - exact|` as [`sequential`] colours clipped to
///   `error_clip` inside the surface band (`|exact| <= band`), white outside
///   it (the ENM is not a distance field far from surfaces), unknown grey.
pub fn write_images(
    raster: &SdfRaster,
    dir: &Path,
    sdf_clip: f64,
    error_clip: f64,
    band: f64,
) -> Result<(), EvalError> {
    let (w, h) = (raster.width, raster.height);
    let pred: Vec<f64> = raster.pred.iter().map(|&v| v as f64).collect();
    let zp = zero_level(&pred, w, h);
    let ze = zero_level(&raster.exact, w, h);
    let img_pred: Vec<[u8; 3]> = (0..w * h)
        .map(|i| {
            if pred[i].is_nan() {
                GREY
            } else if zp[i] {
                [0, 0, 0]
            } else {
                diverging(pred[i], sdf_clip)
            }
        })
        .collect();
    let img_exact: Vec<[u8; 3]> = (0..w * h)
        .map(|i| {
            if ze[i] {
                [0, 0, 0]
            } else {
                diverging(raster.exact[i], sdf_clip)
            }
        })
        .collect();
    let img_err: Vec<[u8; 3]> = (0..w * h)
        .map(|i| {
            if pred[i].is_nan() {
                GREY
            } else if raster.exact[i].abs() > band {
                [255, 255, 255]
            } else {
                sequential((pred[i] - raster.exact[i]).abs(), error_clip)
            }
        })
        .collect();
    save_rgb(&dir.join(IMAGE_PRED), w, h, &img_pred)?;
    save_rgb(&dir.join(IMAGE_EXACT), w, h, &img_exact)?;
    save_rgb(&dir.join(IMAGE_ERROR), w, h, &img_err)?;
    Ok(())
}

// ---------------------------------------------------------------------------
// The whole evaluation.

/// SDF metrics over the band points.
#[derive(Clone, Debug, Serialize)]
pub struct SdfMetrics {
    /// Headline: free side, `0 < exact <= band`.
    pub free_side: ErrorStats,
    /// Both sides, `|exact| <= band`.
    pub two_sided: ErrorStats,
    /// Inside solids, `-band <= exact <= 0`.
    pub occupied_side: ErrorStats,
    /// Free side split by exact distance: `[lo, hi)` bins of `band / 5`.
    pub free_side_by_distance: Vec<(f64, f64, ErrorStats)>,
    /// Free side split by the kind of the nearest solid.
    pub free_side_by_kind: Vec<(String, ErrorStats)>,
    /// Free side split by [`view_quality`] from the mapping route: `unseen`,
    /// `grazing` (incidence > 75 deg), `oblique` (45..75 deg), `direct`
    /// (< 45 deg). Empty when the world has no mapping route.
    pub free_side_by_view: Vec<(String, ErrorStats)>,
    /// Free side, only points whose nearest surface was seen from the
    /// mapping route at any incidence (None without a route).
    pub free_side_seen: Option<ErrorStats>,
    /// Free side within `band` of a surface corner.
    pub free_side_near_corner: ErrorStats,
    /// Free side farther than `band` from every surface corner (flat faces
    /// and circles).
    pub free_side_away_from_corners: ErrorStats,
    /// Sign accuracy over `sign_min <= |exact| <= band`.
    pub sign: SignStats,
    /// Sign accuracy on the free side only (`sign_min <= exact <= band`).
    pub sign_free_side: SignStats,
    /// Sign accuracy inside solids only (`-band <= exact <= -sign_min`).
    pub sign_occupied_side: SignStats,
    /// Uniform candidates drawn to find the band points.
    pub candidates: usize,
}

/// PSDF metrics over the ray samples.
#[derive(Clone, Debug, Serialize)]
pub struct PsdfMetrics {
    /// `|enm psdf - t|` over the known samples.
    pub errors: ErrorStats,
    /// Poses used.
    pub poses: usize,
    /// Rays cast.
    pub rays: usize,
    /// Rays that hit nothing.
    pub misses: usize,
}

/// Computes the SDF metrics of `model` on `pts`.
pub fn sdf_metrics(model: &Enm, pts: &BandPoints, band: f64, sign_min: f64) -> SdfMetrics {
    let n = pts.xs.len();
    let mut pred = vec![0.0f32; n];
    model.sdf_batch(&pts.xs, &pts.ys, &mut pred);
    let mask = KnownMask::new(model);
    let known: Vec<bool> = (0..n)
        .map(|i| mask.is_known(pts.xs[i], pts.ys[i]))
        .collect();
    let e = &pts.exact;
    let sel = |f: &dyn Fn(usize) -> bool| -> Vec<bool> { (0..n).map(f).collect() };
    let free = sel(&|i| e[i] > 0.0 && e[i] <= band);
    let both = sel(&|i| e[i].abs() <= band);
    let occ = sel(&|i| e[i] <= 0.0 && e[i] >= -band);
    let bin = band / 5.0;
    let free_side_by_distance = (0..5)
        .map(|b| {
            let (lo, hi) = (b as f64 * bin, (b + 1) as f64 * bin);
            let keep = sel(&|i| free[i] && e[i] >= lo && (e[i] < hi || (b == 4 && e[i] <= hi)));
            (lo, hi, error_stats(&pred, e, &known, &keep))
        })
        .collect();
    let free_side_by_kind = [
        (SolidKind::Wall, "wall"),
        (SolidKind::Furniture, "furniture"),
        (SolidKind::MapCell, "map_cell"),
    ]
    .iter()
    .filter_map(|(k, name)| {
        let keep = sel(&|i| free[i] && pts.kind[i] == *k);
        keep.iter()
            .any(|v| *v)
            .then(|| (name.to_string(), error_stats(&pred, e, &known, &keep)))
    })
    .collect();
    let cos75 = libm::cos(75f64.to_radians());
    let cos45 = libm::cos(45f64.to_radians());
    let view_class = |i: usize| -> usize {
        match pts.view[i] {
            None => 0,
            Some(c) if c < cos75 => 1,
            Some(c) if c < cos45 => 2,
            Some(_) => 3,
        }
    };
    let free_side_by_view = if pts.view.len() == n {
        ["unseen", "grazing", "oblique", "direct"]
            .iter()
            .enumerate()
            .map(|(k, name)| {
                let keep = sel(&|i| free[i] && view_class(i) == k);
                (name.to_string(), error_stats(&pred, e, &known, &keep))
            })
            .collect()
    } else {
        Vec::new()
    };
    let free_side_seen = (pts.view.len() == n).then(|| {
        let keep = sel(&|i| free[i] && pts.view[i].is_some());
        error_stats(&pred, e, &known, &keep)
    });
    let corner = sel(&|i| free[i] && pts.near_corner[i]);
    let flat = sel(&|i| free[i] && !pts.near_corner[i]);
    SdfMetrics {
        free_side_near_corner: error_stats(&pred, e, &known, &corner),
        free_side_away_from_corners: error_stats(&pred, e, &known, &flat),
        free_side: error_stats(&pred, e, &known, &free),
        two_sided: error_stats(&pred, e, &known, &both),
        occupied_side: error_stats(&pred, e, &known, &occ),
        free_side_by_distance,
        free_side_by_kind,
        free_side_by_view,
        free_side_seen,
        sign: sign_stats(
            &pred,
            e,
            &known,
            &sel(&|i| e[i].abs() >= sign_min && e[i].abs() <= band),
        ),
        sign_free_side: sign_stats(
            &pred,
            e,
            &known,
            &sel(&|i| e[i] >= sign_min && e[i] <= band),
        ),
        sign_occupied_side: sign_stats(
            &pred,
            e,
            &known,
            &sel(&|i| e[i] <= -sign_min && e[i] >= -band),
        ),
        candidates: pts.candidates,
    }
}

/// The query arrays (f32 points and angles) of the ray samples.
pub fn psdf_queries(pts: &PsdfPoints) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    (
        pts.samples.iter().map(|s| s.x as f32).collect(),
        pts.samples.iter().map(|s| s.y as f32).collect(),
        pts.samples.iter().map(|s| s.angle as f32).collect(),
    )
}

/// Computes the PSDF metric of `model` on `pts`.
pub fn psdf_metrics(model: &Enm, pts: &PsdfPoints) -> PsdfMetrics {
    let (xs, ys, angles) = psdf_queries(pts);
    let n = xs.len();
    let mut sdf = vec![0.0f32; n];
    let mut psdf = vec![0.0f32; n];
    model.query_batch(&xs, &ys, &angles, &mut sdf, &mut psdf);
    let mask = KnownMask::new(model);
    let known: Vec<bool> = (0..n).map(|i| mask.is_known(xs[i], ys[i])).collect();
    let exact: Vec<f64> = pts.samples.iter().map(|s| s.t).collect();
    PsdfMetrics {
        errors: error_stats(&psdf, &exact, &known, &vec![true; n]),
        poses: pts.poses,
        rays: pts.rays,
        misses: pts.misses,
    }
}

/// The baked map (`enm::BakedEnm` with its default lattice, what the
/// localizer queries by default) on the same samples as the network.
#[derive(Clone, Debug, Serialize)]
pub struct BakedReport {
    /// Node spacing, metres, and tabulated directions.
    pub node_spacing_m: f32,
    pub directions: usize,
    /// Table size, bytes.
    pub bytes: usize,
    /// Seconds to bake.
    pub bake_s: f64,
    /// Free-side SDF MAE against the exact geometry (the network's
    /// band points), centimetres.
    pub sdf_mae_cm: Option<f64>,
    /// PSDF MAE against the exact geometry (the network's ray samples),
    /// centimetres.
    pub psdf_mae_cm: Option<f64>,
    /// Its difference from the network near surfaces.
    pub against_network: enm::BakeErrors,
}

/// Bakes `model` and measures the baked map on the samples of the
/// network's metrics (free side: `0 < exact <= band_m` metres); `None` when
/// the map is too large to bake.
pub fn baked_report(
    model: &Enm,
    band: &BandPoints,
    band_m: f64,
    rays: &PsdfPoints,
) -> Option<BakedReport> {
    let t = std::time::Instant::now();
    let baked = enm::BakedEnm::bake(model, enm::BakeConfig::default()).ok()?;
    let bake_s = t.elapsed().as_secs_f64();
    let mask = KnownMask::new(model);
    let n = band.xs.len();
    let (mut sdf, mut psdf) = (vec![0.0f32; n], vec![0.0f32; n]);
    baked.query_batch(&band.xs, &band.ys, &vec![0.0; n], &mut sdf, &mut psdf);
    let known: Vec<bool> = (0..n)
        .map(|i| mask.is_known(band.xs[i], band.ys[i]))
        .collect();
    let free: Vec<bool> = band.exact.iter().map(|&e| e > 0.0 && e <= band_m).collect();
    let sdf_stats = error_stats(&sdf, &band.exact, &known, &free);
    let (xs, ys, angles) = psdf_queries(rays);
    let m = xs.len();
    let (mut s2, mut p2) = (vec![0.0f32; m], vec![0.0f32; m]);
    baked.query_batch(&xs, &ys, &angles, &mut s2, &mut p2);
    let known: Vec<bool> = (0..m).map(|i| mask.is_known(xs[i], ys[i])).collect();
    let exact: Vec<f64> = rays.samples.iter().map(|s| s.t).collect();
    let psdf_stats = error_stats(&p2, &exact, &known, &vec![true; m]);
    let cfg = baked.config();
    Some(BakedReport {
        node_spacing_m: baked.spacing(),
        directions: cfg.directions,
        bytes: baked.bytes(),
        bake_s,
        sdf_mae_cm: sdf_stats.mae.map(|e| 100.0 * e),
        psdf_mae_cm: psdf_stats.mae.map(|e| 100.0 * e),
        against_network: baked.error_against(model),
    })
}

/// Full report, as written to `eval-map.json` (distances in metres unless
/// the field name says `_cm`).
#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    /// Headline SDF MAE, free side, centimetres.
    pub sdf_mae_cm: Option<f64>,
    /// Two-sided SDF MAE (|exact| <= band), centimetres.
    pub sdf_mae_two_sided_cm: Option<f64>,
    /// Sign accuracy (sign_min <= |exact| <= band), 0..1.
    pub sign_accuracy: Option<f64>,
    /// PSDF MAE, centimetres.
    pub psdf_mae_cm: Option<f64>,
    /// Free-side SDF MAE over points whose surface was seen from the mapping
    /// route (see [`view_quality`]), centimetres.
    pub sdf_mae_seen_cm: Option<f64>,
    /// See [`phantom_fraction`].
    pub phantom_fraction: Option<f64>,
    /// Fraction of free-side band points the ENM considers unknown.
    pub sdf_unknown_fraction: f64,
    /// Fraction of PSDF samples the ENM considers unknown.
    pub psdf_unknown_fraction: f64,
    /// Model file size, KiB.
    pub model_file_kb: f64,
    /// Parameters (grid features + MLP weights).
    pub param_count: usize,
    /// Parameter memory at f32, KiB.
    pub param_kb: f64,
    /// Grid corners (nx, ny) and resolution, metres.
    pub grid: (usize, usize, f32),
    /// Fraction of grid cells that are known.
    pub known_cell_fraction: f64,
    /// Median `query_batch` queries/s (SDF + PSDF) over the PSDF samples.
    pub queries_per_second: f64,
    /// Fraction of those queries in known space.
    pub throughput_known_fraction: f64,
    /// Details.
    pub sdf: SdfMetrics,
    /// Details.
    pub psdf: PsdfMetrics,
    /// The baked map on the same samples (`None`: too large to bake).
    pub baked: Option<BakedReport>,
    /// Image pixel size actually used, metres, and raster size (w, h).
    pub image_pixel: f64,
    /// Raster size (columns, rows).
    pub image_size: (usize, usize),
}

/// The progress indicator of one stage of [`evaluate`] (e.g. a progress bar).
pub trait StageProgress: Sync {
    /// `n` more units of the stage's work are done (called from worker threads).
    fn inc(&self, n: u64);
    /// The stage is done.
    fn finish(&self);
}

/// The outcome of [`evaluate`].
#[derive(Clone, Debug)]
pub struct Evaluation {
    /// The report written to `eval-map.json`.
    pub report: EvalReport,
    /// Band points found: fewer than [`EvalConfig::band_points`] when the
    /// surfaces cover little of the world.
    pub band_points_found: usize,
    /// Uniform candidates drawn to find them.
    pub band_candidates: usize,
}

/// Evaluates `model` against the exact geometry of `world` within `bounds`
/// (min, max corners; `map` frame, metres): SDF metrics on surface-band
/// points (split by what the mapping route saw, when the world has one),
/// PSDF metrics on ray samples, the batched query throughput, and the three
/// images written to `out`. `model_file_bytes` is the size of the model
/// file; `stage(total, what)` starts the progress indicator of each stage.
pub fn evaluate<S: StageProgress>(
    model: &Enm,
    world: &sim::World,
    bounds: (DVec2, DVec2),
    cfg: &EvalConfig,
    model_file_bytes: u64,
    out: &Path,
    stage: impl Fn(u64, &str) -> S,
) -> Result<Evaluation, EvalError> {
    let geometry = &world.geometry;

    // SDF band points.
    let bar = stage(cfg.band_points as u64, "exact sdf");
    let mut band_pts = sample_band_points(
        geometry,
        bounds,
        cfg.band,
        cfg.band_points,
        cfg.seed,
        &|n| bar.inc(n),
    );
    bar.finish();
    if world.mapping_route.len() >= 2 {
        let viewpoints = sample_polyline(&world.mapping_route, 0.5);
        let bar = stage(band_pts.xs.len() as u64, "visibility");
        band_pts.view = view_quality(geometry, &viewpoints, &band_pts, cfg.max_range, &|n| {
            bar.inc(n)
        });
        bar.finish();
    }
    let sdf = sdf_metrics(model, &band_pts, cfg.band, cfg.sign_min);

    // PSDF ray samples.
    let bar = stage(cfg.poses as u64, "rays");
    let psdf_pts = sample_psdf_points(geometry, bounds, cfg, &|n| bar.inc(n));
    bar.finish();
    let psdf = psdf_metrics(model, &psdf_pts);

    // Throughput of the batched kernel on the ray samples.
    let (xs, ys, angles) = psdf_queries(&psdf_pts);
    let qps = query_throughput(model, &xs, &ys, &angles, cfg.throughput_reps);
    let baked = baked_report(model, &band_pts, cfg.band, &psdf_pts);

    // Images.
    let raster_rows = ((bounds.1.y - bounds.0.y) / cfg.pixel).ceil().max(1.0) as u64;
    let bar = stage(raster_rows, "images");
    let raster = rasterize(model, geometry, bounds, cfg.pixel, &|n| bar.inc(n));
    bar.finish();
    write_images(&raster, out, cfg.sdf_clip, cfg.error_clip, cfg.band)?;

    let g = model.network().geom;
    let report = EvalReport {
        sdf_mae_cm: sdf.free_side.mae.map(|m| 100.0 * m),
        sdf_mae_two_sided_cm: sdf.two_sided.mae.map(|m| 100.0 * m),
        sign_accuracy: sdf.sign.accuracy,
        sdf_mae_seen_cm: sdf
            .free_side_seen
            .as_ref()
            .and_then(|st| st.mae)
            .map(|m| 100.0 * m),
        phantom_fraction: phantom_fraction(&raster, cfg.band),
        psdf_mae_cm: psdf.errors.mae.map(|m| 100.0 * m),
        sdf_unknown_fraction: sdf.free_side.unknown_fraction,
        psdf_unknown_fraction: psdf.errors.unknown_fraction,
        model_file_kb: model_file_bytes as f64 / 1024.0,
        param_count: model.param_count(),
        param_kb: model.param_count() as f64 * 4.0 / 1024.0,
        grid: (g.nx, g.ny, g.res),
        known_cell_fraction: model.known_fraction(),
        queries_per_second: qps,
        throughput_known_fraction: 1.0 - psdf.errors.unknown_fraction,
        sdf,
        psdf,
        baked,
        image_pixel: raster.pixel,
        image_size: (raster.width, raster.height),
    };
    Ok(Evaluation {
        report,
        band_points_found: band_pts.xs.len(),
        band_candidates: band_pts.candidates,
    })
}
