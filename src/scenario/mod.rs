//! Scenarios: scripted simulation-in-the-loop localization runs with
//! expectations, and the records they produce.
//!
//! # Scenario files (`scenarios/*.toml`)
//!
//! A scenario is a TOML file; the shipped ones are embedded in the binary
//! and run by name (`enmbench run inhouse_seq1`), any other is run by path.
//! Units: metres, radians, seconds; poses are `[x, y, yaw]` in the `map`
//! frame. Unknown keys are errors. Every error names the file, the line and
//! the reason.
//!
//! ```toml
//! name = "my_scenario"          # default: the file name without .toml
//! description = "what it tests"
//! world = "inhouse"             # built-in world name or a world file path
//!                               # (relative: from this file's directory, if there)
//! duration_s = 35.0             # simulated seconds (> 0)
//! seeds = 5                     # runs with seeds first_seed .. first_seed + seeds (default 5)
//! first_seed = 0
//! random_kidnap_per_m = 0.0     # random kidnap probability per metre travelled
//!
//! [mapping]                     # where the ENM comes from: a mapping run ...
//! route = "mapping"             #   route of the same world (default: its coverage tour)
//! duration_s = 900.0            #   stops earlier when the route is done (default 600)
//! seed = 0                      #   simulator seed of the mapping run
//! [mapping.train]               #   training recipe overrides (enm TrainConfig: the paper's, eikonal_stride 2)
//! iterations = 5000
//! # ... or a trained model:     model = "maps/inhouse.enm.safetensors" (relative to the file)
//!
//! [robot]
//! start = [2.5, 3.5, 0.9]       # default: the world's start pose
//! route = "corridor"            # a route of the world, "mapping", or a route file ...
//! # waypoints = [[3.5, 5.0], [3.5, 8.5]]   # ... or inline waypoints
//! looped = false                # for waypoints: drive them in a loop
//!
//! [lidar]                       # sim LidarConfig overrides, e.g.
//! dropout_probability = 0.2
//! [odometry]                    # sim OdometryConfig overrides, e.g.
//! slip_variance_per_m = 1e-6
//!
//! [localizer]                   # LocalizerConfig
//! preset = "bench"              # bench | paper | nav2_amcl: the defaults of the keys
//!                               # below and the filter they set (the keys override it)
//! observation = "enm"           # enm | likelihood-field | exact (the --observation flag overrides)
//! particles = 80000             # global search
//! tracking_particles = 1000     # after convergence
//! recovery = true               # re-expansion to `particles` when lost
//! injection = false             # augmented-MCL random injection (with recovery)
//! lost_ratio = 0.3              # lost: w_fast < lost_ratio * w_slow for 10 updates
//! global_tempering = 0.25       # likelihood exponent during global search (1: the paper)
//! mode_floor = true             # keep every plausible mode populated during global search
//! kld_search = true             # after the first update, KLD-sized search (+ mode floors)
//! sparse_search = true          # global search: full-likelihood updates every 1/global_tempering gates
//! baked_map = true              # ENM: query the network tabulated once (false: the network)
//! # beams, initial_pose = [x, y, yaw], initial_std, deskew, lambda, screening, open_space
//!
//! [[kidnap]]                    # teleport at at_s (odometry does not see it)
//! at_s = 18.0
//! to = [24.0, 1.1, 3.14]        # or "random": a free pose from the run's seeded RNG
//!                               # or "look-alike": the pose elsewhere whose view is most
//!                               # like the robot's (the hardest kidnap to notice)
//! route_after = [[6.0, 1.1]]    # default: the robot's route from the nearest reachable
//!                               # waypoint (then back along it)
//! [[blackout]]                  # no scans in [from_s, to_s)
//! from_s = 12.0
//! to_s = 17.0
//! [[slip]]                      # wheel-slip variance times factor in [from_s, to_s)
//! from_s = 12.0
//! to_s = 24.0
//! factor = 2000.0
//! [[person]]                    # an unmapped person, seen by the LiDAR only
//! path = [[20.0, 8.9], [2.0, 8.9]]
//! speed = 0.9                   # m/s (default 1)
//! at_s = 0.0                    # appears at path[0] then (default 0)
//! radius = 0.25                 # default 0.25
//! looped = false
//! [[door]]                      # a thin panel appearing at at_s (LiDAR only, not in the map)
//! at_s = 10.0
//! from = [11.45, 7.5]
//! to = [12.55, 7.5]
//!
//! [expect]                      # absent keys are not checked
//! converge_within_s = 5.0       # true convergence (DESIGN §5) no later than this
//! ate_cm_max = 3.0              # ATE location RMSE after true convergence
//! yaw_deg_max = 0.6             # ATE yaw RMSE after true convergence
//! recover_within_s = 15.0       # after every kidnap
//! no_false_convergence = true   # no declared convergence with > 1 m error
//!                               # (frames between a kidnap and its recovery excused)
//! success_rate_min = 1.0        # paper-protocol success over the seeds (scenario level)
//! ```
//!
//! Checked when loading: the world exists; durations are positive; every
//! event lies inside the run; the start pose and kidnap targets leave the
//! robot's footprint free; routes (robot, route_after, mapping) keep clear of
//! the walls; limits are non-negative; the model file exists.
//!
//! # Runs
//!
//! See [`runner`] for the loop, [`cache`] for the ENM cache, [`suite`] for
//! seeds, summaries, JUnit XML and sharding, and [`record`] for the files.
//!
//! # The likelihood-field baseline and recovery
//!
//! The likelihood-field model runs with nav2's AMCL defaults: recovery off
//! (`recovery_alpha_slow = recovery_alpha_fast = 0`), whatever
//! `localizer.recovery` says, unless the scenario sets the top-level key
//! `likelihood_field_recovery = true`. Measured reason: tracking from a known
//! pose along the inhouse corridor (1,000 particles, 2 seeds), the
//! likelihood field with augmented MCL on diverged to an ATE of 7.2 m; with
//! it off it tracked at 3.4 cm. Its likelihood is a product over beams with
//! a huge dynamic range, so the slow/fast averages of the augmented MCL
//! swing and trigger random injection and re-expansion while the filter is
//! right. The ENM and exact models use the paper's per-beam mean inside the
//! exponential and keep recovery on by default. The baseline also keeps
//! nav2's untempered likelihood and plain resampling during global search
//! (`localizer.global_tempering` is set to 1 and `localizer.mode_floor` to
//! false for it): it runs on the `nav2_amcl` preset's filter
//! (`LocalizerConfig::with_nav2_amcl_filter`), with the scenario's particle
//! counts, beams and start.
//!
//! # Presets
//!
//! `preset` names a set of localizer settings: `bench` (the default: the
//! values shown above), `paper` (the publication's localizer: ENM, no
//! recovery, tempering, mode floor, KLD bound, screening or open-space
//! level, and its filter's mean-of-the-best-80 % estimate) or `nav2_amcl`
//! (the likelihood-field baseline). Every key the table sets overrides the
//! preset's value; `preset = "paper"` with `mode_floor = true` is the paper
//! with the mode floor.
//!
//! ```toml
//! likelihood_field_recovery = false   # default
//! ```

pub mod cache;
pub mod record;
pub mod runner;
pub mod spec;
pub mod stress;
pub mod suite;
