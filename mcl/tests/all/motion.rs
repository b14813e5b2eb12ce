//! Motion models: exact composition without noise, sample covariance with noise.

use mcl::rng::rng_from_seed;
use mcl::{
    MotionModel, OdometryMotionModel, PaperMotionModel, ParticleSet, Pose2, apply_motion,
    wrap_angle,
};

fn set_of(poses: &[Pose2]) -> ParticleSet {
    let mut p = ParticleSet::default();
    for q in poses {
        p.push(*q, 0.0);
    }
    p.set_uniform();
    p
}

fn start_poses() -> Vec<Pose2> {
    (0..5000)
        .map(|i| {
            Pose2::new(
                i as f64 * 0.01 - 3.0,
                (i % 17) as f64 * 0.3,
                wrap_angle(i as f64 * 0.7),
            )
        })
        .collect()
}

#[test]
fn zero_noise_moves_exactly_by_the_composed_odometry() {
    let paper = PaperMotionModel { c: [[0.0; 3]; 3] };
    let odo = OdometryMotionModel {
        alpha1: 0.0,
        alpha2: 0.0,
        alpha3: 0.0,
        alpha4: 0.0,
        min_trans: 0.01,
    };
    let motions = [
        Pose2::new(0.3, 0.05, 0.2),
        Pose2::new(-0.2, 0.0, -0.1),
        Pose2::new(0.1, -0.3, 3.0),
    ];
    for m in [&paper as &dyn MotionModel, &odo] {
        for u in &motions {
            let start = start_poses();
            let mut p = set_of(&start);
            let mut rng = rng_from_seed(1);
            apply_motion(m, u, &mut p, &mut rng);
            for (i, s) in start.iter().enumerate() {
                // Reference: explicit rotation matrix composition.
                let ex = s.x + s.yaw.cos() * u.x - s.yaw.sin() * u.y;
                let ey = s.y + s.yaw.sin() * u.x + s.yaw.cos() * u.y;
                let eyaw = wrap_angle(s.yaw + u.yaw);
                assert!(
                    (p.x[i] - ex).abs() < 1e-9 && (p.y[i] - ey).abs() < 1e-9,
                    "position {i}"
                );
                assert!(wrap_angle(p.yaw[i] - eyaw).abs() < 1e-9, "yaw {i}");
            }
        }
    }
    // In-place rotation under the odometry model (trans < min_trans).
    let mut p = set_of(&start_poses());
    apply_motion(
        &odo,
        &Pose2::new(0.0, 0.0, 0.5),
        &mut p,
        &mut rng_from_seed(2),
    );
    for (i, s) in start_poses().iter().enumerate() {
        assert!((p.x[i] - s.x).abs() < 1e-12 && (p.y[i] - s.y).abs() < 1e-12);
        assert!(wrap_angle(p.yaw[i] - s.yaw - 0.5).abs() < 1e-9);
    }
}

/// Sample mean and covariance of rows of 3-vectors.
fn moments(v: &[[f64; 3]]) -> ([f64; 3], [[f64; 3]; 3]) {
    let n = v.len() as f64;
    let mut m = [0.0; 3];
    for r in v {
        for k in 0..3 {
            m[k] += r[k] / n;
        }
    }
    let mut c = [[0.0; 3]; 3];
    for r in v {
        for a in 0..3 {
            for b in 0..3 {
                c[a][b] += (r[a] - m[a]) * (r[b] - m[b]) / (n - 1.0);
            }
        }
    }
    (m, c)
}

#[test]
fn paper_model_sample_covariance_matches() {
    let model = PaperMotionModel::default();
    let u = Pose2::new(0.2, 0.03, 0.1);
    let n = 200_000;
    // From the identity pose the new pose is u + noise exactly.
    let mut p = set_of(&vec![Pose2::identity(); n]);
    apply_motion(&model, &u, &mut p, &mut rng_from_seed(3));
    let rows: Vec<[f64; 3]> = (0..n).map(|i| [p.x[i], p.y[i], p.yaw[i]]).collect();
    let (m, c) = moments(&rows);
    let c_model = PaperMotionModel::PAPER_C;
    let a = [u.x.abs(), u.y.abs(), u.yaw.abs()];
    for j in 0..3 {
        let var: f64 = (0..3).map(|k| c_model[j][k] * a[k]).sum();
        // Variance estimate has relative std sqrt(2 / n) ~ 0.3 %.
        assert!(
            (c[j][j] / var - 1.0).abs() < 0.02,
            "var {j}: {} vs {var}",
            c[j][j]
        );
        let mean = [u.x, u.y, u.yaw][j];
        assert!(
            (m[j] - mean).abs() < 5.0 * (var / n as f64).sqrt(),
            "mean {j}"
        );
        for k in 0..3 {
            if k != j {
                let corr = c[j][k] / (c[j][j] * c[k][k]).sqrt();
                assert!(corr.abs() < 0.015, "components {j},{k} correlated: {corr}");
            }
        }
    }
}

#[test]
fn odometry_model_sample_covariance_matches() {
    let model = OdometryMotionModel {
        alpha1: 0.05,
        alpha2: 0.1,
        alpha3: 0.08,
        alpha4: 0.02,
        min_trans: 0.01,
    };
    let u = Pose2::new(0.3, 0.1, 0.4);
    let d = model.decompose(&u);
    let n = 200_000;
    let mut p = set_of(&vec![Pose2::identity(); n]);
    apply_motion(&model, &u, &mut p, &mut rng_from_seed(4));
    // Recover (rot1, trans, rot2) of each sample from its pose.
    let rows: Vec<[f64; 3]> = (0..n)
        .map(|i| {
            let mut rot1 = p.y[i].atan2(p.x[i]);
            let mut trans = p.x[i].hypot(p.y[i]);
            // A sampled translation can be negative (about 0.1 % here): then
            // the position lies at rot1 + pi.
            if wrap_angle(rot1 - d.rot1).abs() > std::f64::consts::FRAC_PI_2 {
                rot1 = wrap_angle(rot1 + std::f64::consts::PI);
                trans = -trans;
            }
            [rot1, trans, wrap_angle(p.yaw[i] - rot1)]
        })
        .collect();
    let (m, c) = moments(&rows);
    let expect_mean = [d.rot1, d.trans, d.rot2];
    let expect_std = [d.std_rot1, d.std_trans, d.std_rot2];
    // Reference variances straight from the nav2 formulas.
    let r1 = d.rot1.abs().min(std::f64::consts::PI - d.rot1.abs());
    let r2 = d.rot2.abs().min(std::f64::consts::PI - d.rot2.abs());
    let t = d.trans;
    let ref_var = [
        0.05 * r1 * r1 + 0.1 * t * t,
        0.08 * t * t + 0.02 * (r1 * r1 + r2 * r2),
        0.05 * r2 * r2 + 0.1 * t * t,
    ];
    for j in 0..3 {
        assert!((expect_std[j].powi(2) / ref_var[j] - 1.0).abs() < 1e-12);
        assert!(
            (c[j][j] / ref_var[j] - 1.0).abs() < 0.02,
            "var {j}: {} vs {}",
            c[j][j],
            ref_var[j]
        );
        assert!(
            (m[j] - expect_mean[j]).abs() < 5.0 * (ref_var[j] / n as f64).sqrt(),
            "mean {j}"
        );
    }
}

/// A model whose chunks take the trait's default: one `sample` per particle.
struct OneByOne(PaperMotionModel);

impl MotionModel for OneByOne {
    fn sample(&self, u: &Pose2, pose: &Pose2, rng: &mut mcl::rng::McRng) -> Pose2 {
        self.0.sample(u, pose, rng)
    }
}

#[test]
fn the_paper_models_chunks_are_its_samples_bit_for_bit() {
    // Yaws over several turns and at the wrap, so that some groups of four
    // take the scalar sines.
    let mut poses = start_poses();
    poses.extend([0.0, 1e-30, 3.0, -3.2, 7.5, -20.0].map(|yaw| Pose2::new(1.0, 2.0, yaw)));
    let u = Pose2::new(0.21, -0.03, 0.07);
    let moved = |model: &dyn MotionModel| {
        let mut p = set_of(&poses);
        apply_motion(model, &u, &mut p, &mut rng_from_seed(4));
        (p.x, p.y, p.yaw)
    };
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let (a, b) = (
        moved(&PaperMotionModel::default()),
        moved(&OneByOne(PaperMotionModel::default())),
    );
    assert_eq!(bits(&a.0), bits(&b.0));
    assert_eq!(bits(&a.1), bits(&b.1));
    assert_eq!(bits(&a.2), bits(&b.2));
}
