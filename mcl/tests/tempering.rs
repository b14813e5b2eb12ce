//! Global tempering: with the sharp lambda = 20 likelihood, the first
//! updates of a global search in two identical rooms hand almost all the
//! weight to one room, whichever had the luckiest particle; tempering the
//! likelihood during the global phase keeps both rooms alive.

mod common;

use std::sync::Arc;

use common::World;
use mcl::{ExactObservation, Filter, FilterConfig, Pose2};

/// Seeds (of `seeds`) in which both twin rooms still hold at least 10% of
/// the weight after 10 updates of a global search.
fn both_rooms_alive(global_tempering: f64, seeds: u64) -> usize {
    let world = Arc::new(World::twin_rooms());
    let mut alive = 0;
    for seed in 0..seeds {
        let cfg = FilterConfig {
            n_global: 3_000,
            n_tracking: 500,
            global_tempering,
            ..Default::default()
        };
        let obs = ExactObservation::new(world.distance_fn()).with_max_beams(64);
        let mut f = Filter::new(cfg, Box::new(obs), Box::new(world.free_space(0.3)), seed).unwrap();
        f.init_global().unwrap();
        let path = common::circle_path(1.5, 1.7, 0.5, 0.05, 10);
        for t in &path {
            f.update(*t, &common::scan(&world, t, 271), common::MOUNT)
                .unwrap();
        }
        let t = path.last().unwrap();
        let twin = Pose2::new(t.x + 5.0, t.y, t.yaw);
        let mass = |m: &Pose2| common::weight_near(f.particles(), m, 0.5);
        alive += (mass(t).min(mass(&twin)) > 0.1) as usize;
    }
    alive
}

#[test]
fn tempering_keeps_look_alikes_alive_during_global_search() {
    let sharp = both_rooms_alive(1.0, 8);
    let tempered = both_rooms_alive(0.25, 8);
    assert!(
        tempered >= 6 && tempered >= sharp + 3,
        "both rooms alive in {tempered}/8 seeds tempered, {sharp}/8 untempered"
    );
}

#[test]
fn bad_tempering_is_rejected() {
    for beta in [0.0, -0.5, 1.5, f64::NAN] {
        let cfg = FilterConfig {
            global_tempering: beta,
            ..Default::default()
        };
        assert!(cfg.validate().is_err(), "{beta} accepted");
    }
}
