//! Global tempering: with the sharp lambda = 20 likelihood, the first
//! updates of a global search in two identical rooms hand almost all the
//! weight to one room, whichever had the luckiest particle; tempering the
//! likelihood during the global phase keeps both rooms alive.

use crate::common;

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use common::World;
use mcl::{ExactObservation, Filter, FilterConfig, ObservationModel, ParticleSet, Pose2, Scan};

/// Seeds (of `seeds`) in which both twin rooms still hold at least 10% of
/// the weight after 10 updates of a global search.
fn both_rooms_alive(global_tempering: f64, seeds: u64) -> usize {
    let world = Arc::new(World::twin_rooms());
    let mut alive = 0;
    for seed in 0..seeds {
        let cfg = FilterConfig {
            global_search: mcl::GlobalSearch {
                particles: 3_000,
                tempering: global_tempering,
                ..Default::default()
            },
            ..FilterConfig::default().with_particles(3_000, 500)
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

/// Over 32 seeds both rooms stay alive in 21 tempered and 8 untempered
/// (with either normal sampler the filter has used, Box-Muller or the
/// ziggurat); 8 seeds were too few to tell the effect from the luck of the
/// seeds.
#[test]
fn tempering_keeps_look_alikes_alive_during_global_search() {
    let sharp = both_rooms_alive(1.0, 32);
    let tempered = both_rooms_alive(0.25, 32);
    assert!(
        tempered >= 18 && tempered >= sharp + 8,
        "both rooms alive in {tempered}/32 seeds tempered, {sharp}/32 untempered"
    );
}

#[test]
fn bad_tempering_is_rejected() {
    for beta in [0.0, -0.5, 1.5, f64::NAN] {
        let cfg = FilterConfig {
            global_search: mcl::GlobalSearch {
                tempering: beta,
                ..Default::default()
            },
            ..Default::default()
        };
        assert!(cfg.validate().is_err(), "{beta} accepted");
    }
}

/// A scripted likelihood over the twin rooms: a sharp peak at the true
/// pose (room A) and one at its twin 5 m to the right (room B). For the
/// first `even` updates the peaks are equal; for the next `behind` updates
/// A's is `lead` lower, so the truth falls `behind * lead` nats behind its
/// look-alike (as when a person hides what tells the rooms apart); after
/// that B's is `flip` lower and the scans favour the truth.
struct Scripted {
    truth: Mutex<Pose2>,
    updates: AtomicUsize,
    even: usize,
    behind: usize,
    lead: f64,
    flip: f64,
    /// Fall-off of each peak, per metre (and per radian).
    slope: f64,
}

impl ObservationModel for Scripted {
    fn log_likelihoods(&self, p: &ParticleSet, _: &Scan, _: &Pose2, out: &mut [f64]) -> usize {
        let t = *self.truth.lock().unwrap();
        let k = self.updates.fetch_add(1, Ordering::SeqCst);
        let (ha, hb) = if k < self.even {
            (0.0, 0.0)
        } else if k < self.even + self.behind {
            (-self.lead, 0.0)
        } else {
            (0.0, -self.flip)
        };
        for (i, o) in out.iter_mut().enumerate() {
            let dyaw = mcl::wrap_angle(p.yaw[i] - t.yaw).abs();
            let peak = |x: f64| -self.slope * ((p.x[i] - x).hypot(p.y[i] - t.y) + dyaw);
            *o = (ha + peak(t.x)).max(hb + peak(t.x + 5.0)).max(-60.0);
        }
        64
    }

    fn name(&self) -> &str {
        "scripted"
    }
}

const LEAD: f64 = 5.0;
const TEMPERING: f64 = 0.25;
const SLOPE: f64 = 20.0;

impl Scripted {
    fn new(truth: Pose2, even: usize, behind: usize, lead: f64, flip: f64, slope: f64) -> Self {
        Self {
            truth: Mutex::new(truth),
            updates: AtomicUsize::new(0),
            even,
            behind,
            lead,
            flip,
            slope,
        }
    }
}

/// Runs a global search over `steps` poses of a circle in room A, with
/// `model`'s script (3,000 particles, no random injection), and tells
/// whether the truth ends up in room A (more than 90% of the weight within
/// 0.5 m).
fn ends_in_room_a(cfg: FilterConfig, model: Scripted, steps: usize, seed: u64) -> bool {
    let world = Arc::new(World::twin_rooms());
    let cfg = FilterConfig {
        recovery: mcl::Recovery {
            inject_random: false,
            ..cfg.recovery
        },
        ..cfg.with_particles(3_000, 500)
    };
    let path = common::circle_path(1.5, 1.7, 0.5, 0.05, steps);
    *model.truth.lock().unwrap() = path[0];
    let model = Arc::new(model);
    let obs = Shared(model.clone());
    let mut f = Filter::new(cfg, Box::new(obs), Box::new(world.free_space(0.3)), seed).unwrap();
    f.init_global().unwrap();
    for t in &path {
        *model.truth.lock().unwrap() = *t;
        f.update(*t, &common::scan(&world, t, 31), common::MOUNT)
            .unwrap();
    }
    let t = path.last().unwrap();
    common::weight_near(f.particles(), t, 0.5) > 0.9
}

/// Whether the filter ends up with the truth in room A after the truth
/// fell 6.25 nats (tempered) behind its twin during updates 10 to 14.
fn recovers_from_an_unlucky_start(mode_floor: Option<mcl::ModeFloor>, seed: u64) -> bool {
    let cfg = FilterConfig {
        global_search: mcl::GlobalSearch {
            mode_floor,
            tempering: TEMPERING,
            ..Default::default()
        },
        ..Default::default()
    };
    let model = Scripted::new(Pose2::identity(), 10, 5, LEAD, LEAD, SLOPE);
    ends_in_room_a(cfg, model, 60, seed)
}

/// A model behind an `Arc`, so the test can reach it while the filter
/// owns the box.
struct Shared<M>(Arc<M>);

impl<M: ObservationModel> ObservationModel for Shared<M> {
    fn log_likelihoods(&self, p: &ParticleSet, s: &Scan, m: &Pose2, o: &mut [f64]) -> usize {
        self.0.log_likelihoods(p, s, m, o)
    }

    fn log_likelihoods_global(&self, p: &ParticleSet, s: &Scan, m: &Pose2, o: &mut [f64]) -> usize {
        self.0.log_likelihoods_global(p, s, m, o)
    }

    fn name(&self) -> &str {
        self.0.name()
    }
}

/// Over 32 seeds the truth comes back in 30 with the floor and in 22 to 24
/// without (Box-Muller or ziggurat noise); 8 seeds were too few to tell the
/// effect from the luck of the seeds.
#[test]
fn mode_floor_lets_a_mode_that_fell_behind_come_back() {
    let seeds = 0..32u64;
    let plain = seeds
        .clone()
        .filter(|&s| recovers_from_an_unlucky_start(None, s))
        .count();
    let floored = seeds
        .filter(|&s| recovers_from_an_unlucky_start(Some(mcl::ModeFloor::default()), s))
        .count();
    assert!(
        floored >= 28 && floored >= plain + 4,
        "recovered in {floored}/32 seeds with the floor, {plain}/32 without"
    );
}

/// The floor by weights only (no fit test, no jitter).
fn weights_only() -> mcl::ModeFloor {
    mcl::ModeFloor {
        fit_margin: None,
        roughen: [0.0, 0.0],
        ..Default::default()
    }
}

/// Whether the filter ends in room A after 120 updates in which A's peak is
/// 0.1 nats lower than B's (untempered: 12 nats in all, past the floor's
/// weight test) and 20 in which B's is 5 lower. Recovery by re-expansion
/// is off, so only the particles kept in A can bring it back.
fn survives_a_long_ambiguity(floor: mcl::ModeFloor, seed: u64) -> bool {
    let cfg = FilterConfig {
        global_search: mcl::GlobalSearch {
            mode_floor: Some(floor),
            tempering: 1.0,
            ..Default::default()
        },
        recovery: mcl::Recovery {
            reexpand: false,
            ..Default::default()
        },
        ..Default::default()
    };
    let model = Scripted::new(Pose2::identity(), 5, 120, 0.1, 5.0, 5.0);
    ends_in_room_a(cfg, model, 145, seed)
}

/// Liveness by fit: a room whose best particle fits the scans as well as
/// the best one (within `fit_margin`) keeps its particles however far its
/// weight falls behind, and the search waits for the scan that decides.
#[test]
fn mode_floor_fit_test_outlasts_a_long_ambiguity() {
    let seeds = 0..8u64;
    let by_fit = seeds
        .clone()
        .filter(|&s| survives_a_long_ambiguity(mcl::ModeFloor::default(), s))
        .count();
    let by_weight = seeds
        .filter(|&s| survives_a_long_ambiguity(weights_only(), s))
        .count();
    assert!(
        by_fit >= 7 && by_weight <= 2,
        "room A kept in {by_fit}/8 seeds with the fit test, {by_weight}/8 by weight only"
    );
}

/// Counts which likelihood the filter asks for.
#[derive(Default)]
struct PhaseProbe {
    global: AtomicUsize,
    tracking: AtomicUsize,
}

impl PhaseProbe {
    /// Counts one call on `counter`; zero log-likelihoods from 10 beams.
    fn count(counter: &AtomicUsize, out: &mut [f64]) -> usize {
        counter.fetch_add(1, Ordering::SeqCst);
        out.fill(0.0);
        10
    }
}

impl ObservationModel for PhaseProbe {
    fn log_likelihoods(&self, _: &ParticleSet, _: &Scan, _: &Pose2, o: &mut [f64]) -> usize {
        Self::count(&self.tracking, o)
    }

    fn log_likelihoods_global(&self, _: &ParticleSet, _: &Scan, _: &Pose2, o: &mut [f64]) -> usize {
        Self::count(&self.global, o)
    }

    fn name(&self) -> &str {
        "probe"
    }
}

#[test]
fn global_search_asks_for_the_global_likelihood() {
    let world = Arc::new(World::twin_rooms());
    let probe = Arc::new(PhaseProbe::default());
    let cfg = FilterConfig::default().with_particles(500, 100);
    let mut f = Filter::new(
        cfg,
        Box::new(Shared(probe.clone())),
        Box::new(world.free_space(0.3)),
        1,
    )
    .unwrap();
    let pose = Pose2::new(1.5, 1.5, 0.0);
    let scan = common::scan(&world, &pose, 31);
    f.init_global().unwrap();
    f.update(pose, &scan, common::MOUNT).unwrap();
    assert_eq!(probe.global.load(Ordering::SeqCst), 1);
    assert_eq!(probe.tracking.load(Ordering::SeqCst), 0);
    f.init_gaussian(pose, nalgebra::Matrix3::identity() * 0.01)
        .unwrap();
    f.update(Pose2::new(1.6, 1.5, 0.0), &scan, common::MOUNT)
        .unwrap();
    assert_eq!(probe.global.load(Ordering::SeqCst), 1);
    assert_eq!(probe.tracking.load(Ordering::SeqCst), 1);
}

/// Roughening: with the floor's jitter, the copies drawn during global
/// search spread around their sources (3 cm) instead of stacking on them.
#[test]
fn roughening_spreads_the_copies_of_a_global_search() {
    let world = Arc::new(World::twin_rooms());
    let pose = common::circle_path(1.5, 1.7, 0.5, 0.05, 1)[0];
    let after_one_update = |floor: mcl::ModeFloor| {
        let cfg = FilterConfig {
            global_search: mcl::GlobalSearch {
                particles: 2_000,
                mode_floor: Some(floor),
                ..Default::default()
            },
            recovery: mcl::Recovery {
                inject_random: false,
                ..Default::default()
            },
            ..FilterConfig::default().with_particles(2_000, 500)
        };
        let model = Scripted::new(pose, usize::MAX, 0, 0.0, 0.0, SLOPE);
        let mut f = Filter::new(cfg, Box::new(model), Box::new(world.free_space(0.3)), 4).unwrap();
        f.init_global().unwrap();
        f.update(pose, &common::scan(&world, &pose, 31), common::MOUNT)
            .unwrap();
        let p = f.particles();
        let mut poses: Vec<(u64, u64, u64)> = (0..p.len())
            .map(|i| (p.x[i].to_bits(), p.y[i].to_bits(), p.yaw[i].to_bits()))
            .collect();
        poses.sort_unstable();
        poses.dedup();
        poses.len()
    };
    let stacked = after_one_update(weights_only());
    let spread = after_one_update(mcl::ModeFloor::default());
    assert_eq!(spread, 2_000, "every jittered copy has its own pose");
    assert!(stacked < 1_000, "{stacked} distinct poses without jitter");
}
