//! The global search's own update gate (`GlobalSearch::update_gate`): the
//! whole set is weighed only after the robot travelled past the gate, and
//! each such update weighs the tempering per tracking gate of travel.

use crate::common;

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use common::World;
use mcl::{Filter, FilterConfig, GlobalSearch, ObservationModel, ParticleSet, Pose2, Scan};

/// Log-likelihood `-SLOPE * i` for the particle at index `i` (whatever its
/// pose), counting the calls.
#[derive(Default)]
struct ByIndex {
    calls: AtomicUsize,
}

const SLOPE: f64 = 1.0e-4;

impl ObservationModel for ByIndex {
    fn log_likelihoods(&self, _: &ParticleSet, _: &Scan, _: &Pose2, out: &mut [f64]) -> usize {
        self.calls.fetch_add(1, Ordering::SeqCst);
        for (i, o) in out.iter_mut().enumerate() {
            *o = -SLOPE * i as f64;
        }
        10
    }

    fn name(&self) -> &str {
        "by-index"
    }
}

struct Shared(Arc<ByIndex>);

impl ObservationModel for Shared {
    fn log_likelihoods(&self, p: &ParticleSet, s: &Scan, m: &Pose2, o: &mut [f64]) -> usize {
        self.0.log_likelihoods(p, s, m, o)
    }

    fn name(&self) -> &str {
        self.0.name()
    }
}

const GATE: mcl::UpdateGate = mcl::UpdateGate {
    distance: 0.04,
    angle: 0.03,
};

/// A global search over the twin rooms with `gate`, tempering 0.25 and
/// selective resampling (the weights of the by-index model stay even
/// enough that no resampling happens), so the log-weights keep the sum of
/// the tempered log-likelihoods.
fn filter(gate: Option<mcl::UpdateGate>) -> (Filter, Arc<ByIndex>) {
    let world = Arc::new(World::twin_rooms());
    let model = Arc::new(ByIndex::default());
    let cfg = FilterConfig {
        selective_resampling: true,
        global_search: GlobalSearch {
            particles: 400,
            tempering: 0.25,
            update_gate: gate,
            ..Default::default()
        },
        recovery: mcl::Recovery {
            inject_random: false,
            reexpand: false,
            ..Default::default()
        },
        ..FilterConfig::default().with_particles(400, 100)
    };
    let obs = Box::new(Shared(model.clone()));
    let mut f = Filter::new(cfg, obs, Box::new(world.free_space(0.3)), 3).unwrap();
    f.init_global().unwrap();
    (f, model)
}

/// The log-weight of particle `i` minus that of particle 0, per `-SLOPE * i`:
/// the sum of the tempering exponents of the updates so far.
fn exponent_sum(f: &Filter) -> f64 {
    let p = f.particles();
    let i = p.len() - 1;
    (p.logw[0] - p.logw[i]) / (SLOPE * i as f64)
}

fn scan() -> Scan {
    common::scan_270(31, |_| 2.0)
}

#[test]
fn a_search_gate_holds_updates_until_the_robot_travelled_past_it() {
    let (mut f, model) = filter(Some(GATE));
    let step = |f: &mut Filter, x: f64| {
        f.update(Pose2::new(1.5 + x, 1.5, 0.0), &scan(), common::MOUNT)
            .unwrap()
            .updated
    };
    // The first update after initialization always runs.
    assert!(step(&mut f, 0.0));
    // 1.5 cm steps: past the 1 cm tracking gate, not the 4 cm search gate.
    let updated: Vec<bool> = (1..=6).map(|k| step(&mut f, 0.015 * k as f64)).collect();
    assert_eq!(updated, [false, false, true, false, false, true]);
    assert_eq!(model.calls.load(Ordering::SeqCst), 3);
    // Turning counts too: 0.02 rad is below the 0.03 rad gate, 0.04 is past it.
    let turn = |f: &mut Filter, yaw: f64| {
        f.update(Pose2::new(1.59, 1.5, yaw), &scan(), common::MOUNT)
            .unwrap()
            .updated
    };
    assert!(!turn(&mut f, 0.02));
    assert!(turn(&mut f, 0.04));

    // Without the search gate, every 1.5 cm step updates.
    let (mut f, model) = filter(None);
    assert!(step(&mut f, 0.0));
    assert!((1..=6).all(|k| step(&mut f, 0.015 * k as f64)));
    assert_eq!(model.calls.load(Ordering::SeqCst), 7);
}

#[test]
fn tracking_keeps_the_tracking_gate() {
    let (mut f, model) = filter(Some(GATE));
    let pose = Pose2::new(1.5, 1.5, 0.0);
    f.init_gaussian(pose, nalgebra::Matrix3::identity() * 0.01)
        .unwrap();
    assert_eq!(f.phase(), mcl::Phase::Tracking);
    let mut updates = 0;
    for k in 0..=6 {
        let odom = Pose2::new(1.5 + 0.015 * k as f64, 1.5, 0.0);
        updates += f.update(odom, &scan(), common::MOUNT).unwrap().updated as usize;
    }
    assert_eq!(updates, 7);
    assert_eq!(model.calls.load(Ordering::SeqCst), 7);
}

#[test]
fn a_gated_update_weighs_the_tempering_per_tracking_gate_travelled() {
    let (mut f, _) = filter(Some(GATE));
    let at = |x: f64, yaw: f64| Pose2::new(1.5 + x, 1.5, yaw);
    // The first update (no travel yet) keeps the tempering.
    f.update(at(0.0, 0.0), &scan(), common::MOUNT).unwrap();
    let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
    assert!(close(exponent_sum(&f), 0.25), "{}", exponent_sum(&f));
    // 5 tracking gates (5 cm) at 0.25 each: capped at the full likelihood.
    f.update(at(0.05, 0.0), &scan(), common::MOUNT).unwrap();
    assert!(close(exponent_sum(&f), 1.25), "{}", exponent_sum(&f));
    // A turn of 0.04 rad with no travel: 0.04 / 1 deg gates of 0.25 each.
    f.update(at(0.05, 0.04), &scan(), common::MOUNT).unwrap();
    let turn = 0.25 * 0.04 / 1f64.to_radians();
    assert!(turn < 1.0);
    assert!(close(exponent_sum(&f), 1.25 + turn), "{}", exponent_sum(&f));

    // Without the search gate, every update is tempered by 0.25.
    let (mut f, _) = filter(None);
    for x in [0.0, 0.05, 0.1] {
        f.update(at(x, 0.0), &scan(), common::MOUNT).unwrap();
    }
    assert!(close(exponent_sum(&f), 0.75), "{}", exponent_sum(&f));
}

#[test]
fn bad_search_gates_are_rejected() {
    for (distance, angle) in [
        (-0.1, 0.1),
        (0.1, -0.1),
        (f64::NAN, 0.1),
        (0.1, f64::INFINITY),
    ] {
        let cfg = FilterConfig {
            global_search: GlobalSearch {
                update_gate: Some(mcl::UpdateGate { distance, angle }),
                ..Default::default()
            },
            ..Default::default()
        };
        assert!(
            cfg.validate().is_err(),
            "{distance} m, {angle} rad accepted"
        );
    }
}
