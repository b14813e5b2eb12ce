//! Motion models: how relative odometry moves (and spreads) the particles.
//!
//! The relative odometry `u` is the motion of the robot between two scans,
//! expressed in the `base_link` frame of the earlier pose:
//! `u = odom_prev.between(&odom_now)` with x forward (metres), y left
//! (metres) and yaw (radians).

use rayon::prelude::*;

use crate::particles::ParticleSet;
use crate::rng::{CHUNK, McRng, chunk_rng, gaussian, gaussians};
use crate::trig::sin_cos_each;
use crate::{Pose2, wrap_angle};
use rand::Rng;

/// Samples a new pose for one particle given the relative odometry.
pub trait MotionModel: Send + Sync {
    /// Returns a sample of the particle's new map-frame pose after the robot
    /// moved by `u` (relative odometry, `base_link` frame of the old pose).
    fn sample(&self, u: &Pose2, pose: &Pose2, rng: &mut McRng) -> Pose2;

    /// [`MotionModel::sample`] of every particle of a chunk in order (map
    /// frame: x and y metres, yaw radians), in place, with the same draws
    /// and the same result. A model may override it to share work across
    /// the chunk.
    fn sample_chunk(
        &self,
        u: &Pose2,
        xs: &mut [f64],
        ys: &mut [f64],
        yaws: &mut [f64],
        rng: &mut McRng,
    ) {
        for i in 0..xs.len() {
            let p = self.sample(u, &Pose2::new(xs[i], ys[i], yaws[i]), rng);
            xs[i] = p.x;
            ys[i] = p.y;
            yaws[i] = p.yaw;
        }
    }
}

/// Applies `model` to every particle. The work runs in parallel over fixed
/// chunks of [`CHUNK`] particles, each with its own random stream derived from
/// one draw of `rng` and the chunk index, so the result does not depend on the
/// number of threads.
pub fn apply_motion(
    model: &dyn MotionModel,
    u: &Pose2,
    particles: &mut ParticleSet,
    rng: &mut McRng,
) {
    let base = rng.next_u64();
    let ParticleSet { x, y, yaw, .. } = particles;
    x.par_chunks_mut(CHUNK)
        .zip(y.par_chunks_mut(CHUNK))
        .zip(yaw.par_chunks_mut(CHUNK))
        .enumerate()
        .for_each(|(ci, ((xs, ys), yaws))| {
            let mut r = chunk_rng(base, ci);
            model.sample_chunk(u, xs, ys, yaws, &mut r);
        });
}

/// The ENM-MCL paper's model: each component of `u` gets independent
/// Gaussian noise with standard deviation `std_j = sqrt(sum_k C[j][k] |u_k|)`
/// (j, k over dx in metres, dy in metres, dyaw in radians), then the noisy
/// relative motion is composed onto the particle: `pose ∘ (u + noise)`.
///
/// The variance grows linearly with the motion, so splitting one motion into
/// several smaller ones gives the same total spread.
#[derive(Clone, Debug, PartialEq)]
pub struct PaperMotionModel {
    /// Noise coefficients, rows = noisy component (dx, dy, dyaw), columns =
    /// magnitude of (dx, dy, dyaw). Units: m^2/m, m^2/rad, rad^2/m, ...
    pub c: [[f64; 3]; 3],
}

impl PaperMotionModel {
    /// The paper's coefficients (DESIGN §4).
    pub const PAPER_C: [[f64; 3]; 3] = [
        [0.01, 0.0005, 0.0002],
        [0.0005, 0.0001, 0.0001],
        [0.001, 0.00001, 0.05],
    ];

    /// Noise standard deviations (dx m, dy m, dyaw rad) for motion `u`.
    pub fn std_dev(&self, u: &Pose2) -> [f64; 3] {
        let a = [u.x.abs(), u.y.abs(), u.yaw.abs()];
        let mut s = [0.0; 3];
        for (j, sj) in s.iter_mut().enumerate() {
            let var: f64 = (0..3).map(|k| self.c[j][k] * a[k]).sum();
            *sj = libm::sqrt(var.max(0.0));
        }
        s
    }
}

impl Default for PaperMotionModel {
    fn default() -> Self {
        Self { c: Self::PAPER_C }
    }
}

impl MotionModel for PaperMotionModel {
    fn sample(&self, u: &Pose2, pose: &Pose2, rng: &mut McRng) -> Pose2 {
        let s = self.std_dev(u);
        let noisy = Pose2::new(
            u.x + s[0] * gaussian(rng),
            u.y + s[1] * gaussian(rng),
            u.yaw + s[2] * gaussian(rng),
        );
        pose.compose(&noisy)
    }

    /// The draws of every particle first (in particle order, as
    /// [`MotionModel::sample`] makes them), then [`Pose2::compose`] written
    /// out with the sines and cosines four at a time: the same bits.
    fn sample_chunk(
        &self,
        u: &Pose2,
        xs: &mut [f64],
        ys: &mut [f64],
        yaws: &mut [f64],
        rng: &mut McRng,
    ) {
        let n = xs.len();
        let s = self.std_dev(u);
        let mut z = vec![0.0; 3 * n];
        gaussians(rng, &mut z);
        let (mut sin, mut cos) = (vec![0.0; n], vec![0.0; n]);
        sin_cos_each(&yaws[..n], &mut sin, &mut cos);
        for (i, z) in z.chunks_exact(3).enumerate() {
            let d = [u.x + s[0] * z[0], u.y + s[1] * z[1], u.yaw + s[2] * z[2]];
            let (sn, c) = (sin[i], cos[i]);
            // `Pose2::compose`'s sums, left to right.
            xs[i] = xs[i] + c * d[0] - sn * d[1];
            ys[i] = ys[i] + sn * d[0] + c * d[1];
            yaws[i] = wrap_angle(yaws[i] + d[2]);
        }
    }
}

/// Thrun's odometry model (Probabilistic Robotics table 5.6) in the variant
/// nav2 AMCL calls `DifferentialMotionModel`: the motion is split into a
/// rotation `rot1` towards the direction of travel, a translation `trans`
/// and a rotation `rot2`; each gets zero-mean Gaussian noise with variance
/// - rot1: `alpha1 * rot1'^2 + alpha2 * trans^2`
/// - trans: `alpha3 * trans^2 + alpha4 * (rot1'^2 + rot2'^2)`
/// - rot2: `alpha1 * rot2'^2 + alpha2 * trans^2`
///
/// where `rot'` = min(|rot|, |pi - |rot||) so driving backwards is treated
/// like driving forwards. Below `min_trans` (0.01 m) of translation `rot1`
/// is 0 (in-place rotation, where the bearing of the motion is noise).
///
/// Its variance grows with the square of the motion: the filter applies the
/// motion at every call, so with very frequent small steps the spread is
/// smaller than with one large step (AMCL applies the model only at filter
/// updates).
#[derive(Clone, Debug, PartialEq)]
pub struct OdometryMotionModel {
    /// Rotation noise from rotation, rad^2/rad^2.
    pub alpha1: f64,
    /// Rotation noise from translation, rad^2/m^2.
    pub alpha2: f64,
    /// Translation noise from translation, m^2/m^2.
    pub alpha3: f64,
    /// Translation noise from rotation, m^2/rad^2.
    pub alpha4: f64,
    /// Below this translation (metres) rot1 is taken as 0.
    pub min_trans: f64,
}

impl Default for OdometryMotionModel {
    /// nav2 AMCL defaults: alpha1..alpha4 = 0.2.
    fn default() -> Self {
        Self {
            alpha1: 0.2,
            alpha2: 0.2,
            alpha3: 0.2,
            alpha4: 0.2,
            min_trans: 0.01,
        }
    }
}

/// The decomposition of a relative motion into (rot1, trans, rot2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OdometryDecomposition {
    /// First rotation, radians.
    pub rot1: f64,
    /// Translation, metres (>= 0).
    pub trans: f64,
    /// Second rotation, radians.
    pub rot2: f64,
    /// Standard deviation of the rot1 noise, radians.
    pub std_rot1: f64,
    /// Standard deviation of the translation noise, metres.
    pub std_trans: f64,
    /// Standard deviation of the rot2 noise, radians.
    pub std_rot2: f64,
}

impl OdometryMotionModel {
    /// Splits `u` into (rot1, trans, rot2) and the noise of each part.
    pub fn decompose(&self, u: &Pose2) -> OdometryDecomposition {
        let trans = libm::hypot(u.x, u.y);
        let rot1 = if trans < self.min_trans {
            0.0
        } else {
            libm::atan2(u.y, u.x)
        };
        let rot2 = wrap_angle(u.yaw - rot1);
        let fold = |a: f64| {
            let a = wrap_angle(a).abs();
            a.min(std::f64::consts::PI - a)
        };
        let (r1, r2) = (fold(rot1), fold(rot2));
        let std_rot1 = libm::sqrt(self.alpha1 * r1 * r1 + self.alpha2 * trans * trans);
        let std_trans = libm::sqrt(self.alpha3 * trans * trans + self.alpha4 * (r1 * r1 + r2 * r2));
        let std_rot2 = libm::sqrt(self.alpha1 * r2 * r2 + self.alpha2 * trans * trans);
        OdometryDecomposition {
            rot1,
            trans,
            rot2,
            std_rot1,
            std_trans,
            std_rot2,
        }
    }
}

impl MotionModel for OdometryMotionModel {
    fn sample(&self, u: &Pose2, pose: &Pose2, rng: &mut McRng) -> Pose2 {
        let d = self.decompose(u);
        let rot1 = d.rot1 - d.std_rot1 * gaussian(rng);
        let trans = d.trans - d.std_trans * gaussian(rng);
        let rot2 = d.rot2 - d.std_rot2 * gaussian(rng);
        let heading = pose.yaw + rot1;
        Pose2::new(
            pose.x + trans * libm::cos(heading),
            pose.y + trans * libm::sin(heading),
            wrap_angle(pose.yaw + rot1 + rot2),
        )
    }
}
