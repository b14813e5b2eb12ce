//! Conversion of simulator output into ROS 2 messages, and the recorder that
//! writes a simulation to MCAP with the topics of the recording format:
//! `/scan`, `/odom`, `/ground_truth`, `/tf`, `/tf_static`, `/map`, `/world`,
//! and the scripted events on `/enmbench/events` ([`crate::events`]); and the
//! messages the localizer publishes (`/tf` `map -> odom`, `/mcl/pose`,
//! `/mcl/particles`).

use anyhow::Result;
use logio::msg::{
    ColorRGBA, Header, LaserScan, MapMetaData, Marker, MarkerArray, OccupancyGrid, Odometry, Point,
    Pose, PoseArray, PoseWithCovariance, PoseWithCovarianceStamped, TFMessage, Time, Transform,
    TransformStamped, Twist, TwistWithCovariance, Vector3,
};
use logio::{BagWriter, Qos};
use sim::{Pose2, PosePosition, Shape, SimEvent, World};

/// Frame names used in every recording.
pub const MAP_FRAME: &str = "map";
pub const ODOM_FRAME: &str = "odom";
pub const BASE_FRAME: &str = "base_link";
pub const LASER_FRAME: &str = "laser";
/// The robot's true base pose in recordings: `map -> base_link_ground_truth`
/// on `/tf`, beside the estimated tree `map -> odom -> base_link`, so that
/// both can be shown at once. Recordings never publish `map -> odom`
/// themselves: that edge belongs to the localizer under test.
pub const GROUND_TRUTH_FRAME: &str = "base_link_ground_truth";

/// Resolution of the recorded `/map`, metres per cell.
pub const MAP_RESOLUTION: f64 = sim::world::MAP_RESOLUTION;

fn transform(parent: &str, child: &str, stamp_ns: u64, p: mcl::Pose2) -> TransformStamped {
    TransformStamped {
        header: Header::new(stamp_ns, parent),
        child_frame_id: child.to_string(),
        transform: Transform::planar(p.x, p.y, p.yaw),
    }
}

/// A planar odometry message: pose of `child` in `frame`, twist (v, w) in `child`.
pub fn odometry_msg(
    frame: &str,
    child: &str,
    stamp_ns: u64,
    pose: mcl::Pose2,
    v: f64,
    w: f64,
    pose_var: [f64; 3],
) -> Odometry {
    let mut cov = [0.0; 36];
    cov[0] = pose_var[0];
    cov[7] = pose_var[1];
    cov[35] = pose_var[2];
    Odometry {
        header: Header::new(stamp_ns, frame),
        child_frame_id: child.to_string(),
        pose: PoseWithCovariance {
            pose: Pose::planar(pose.x, pose.y, pose.yaw),
            covariance: cov,
        },
        twist: TwistWithCovariance {
            twist: Twist {
                linear: Vector3 {
                    x: v,
                    y: 0.0,
                    z: 0.0,
                },
                angular: Vector3 {
                    x: 0.0,
                    y: 0.0,
                    z: w,
                },
            },
            covariance: [0.0; 36],
        },
    }
}

/// The simulator's scan as a ROS LaserScan in the `laser` frame.
pub fn scan_msg(s: &sim::LaserScan) -> LaserScan {
    LaserScan::from_planar(s, LASER_FRAME)
}

/// Where the robot can be: its start and the waypoints of its routes (map
/// frame, metres). The free space joined to them is what its sensor can see.
fn free_space_seeds(world: &World) -> Vec<sim::DVec2> {
    let mut seeds = vec![world.start.position()];
    seeds.extend(world.mapping_route.iter().copied());
    seeds.extend(world.routes.values().flatten().copied());
    seeds
}

/// Exact rasterization of the world's static geometry (people left out), as
/// a map_server map: 0 free, 100 occupied, -1 unknown where no sensor in the
/// robot's free space could see (outside the building, inside thick walls).
pub fn map_msg(world: &World, stamp_ns: u64) -> OccupancyGrid {
    let (lo, hi) = world.geometry.bounds();
    let margin = sim::DVec2::splat(sim::world::MAP_MARGIN);
    let mut grid = world
        .geometry
        .rasterize(MAP_RESOLUTION, (lo - margin, hi + margin));
    grid.mark_unseen_unknown(&free_space_seeds(world));
    OccupancyGrid {
        header: Header::new(stamp_ns, MAP_FRAME),
        info: MapMetaData {
            map_load_time: Time::from_nanos(stamp_ns),
            resolution: grid.resolution as f32,
            width: grid.width as u32,
            height: grid.height as u32,
            origin: Pose::planar(grid.origin.x, grid.origin.y, 0.0),
        },
        data: grid.data,
    }
}

/// Walls and furniture as one LINE_LIST marker (outlines; circles as
/// 24-gons), in the `map` frame.
pub fn world_markers(world: &World, stamp_ns: u64) -> MarkerArray {
    const LINE_LIST: i32 = 5;
    let mut points = Vec::new();
    let mut push_loop = |pts: &[sim::DVec2]| {
        for k in 0..pts.len() {
            let (a, b) = (pts[k], pts[(k + 1) % pts.len()]);
            points.push(Point {
                x: a.x,
                y: a.y,
                z: 0.0,
            });
            points.push(Point {
                x: b.x,
                y: b.y,
                z: 0.0,
            });
        }
    };
    for shape in world.geometry.shapes() {
        match shape {
            Shape::Polygon(v) => push_loop(v),
            Shape::Circle { center, radius } => {
                let ring: Vec<sim::DVec2> = (0..24)
                    .map(|k| {
                        let a = k as f64 * std::f64::consts::TAU / 24.0;
                        *center + *radius * sim::DVec2::new(libm::cos(a), libm::sin(a))
                    })
                    .collect();
                push_loop(&ring);
            }
        }
    }
    let marker = Marker {
        header: Header::new(stamp_ns, MAP_FRAME),
        ns: "world".into(),
        id: 0,
        r#type: LINE_LIST,
        action: 0,
        pose: Pose::planar(0.0, 0.0, 0.0),
        scale: Vector3 {
            x: 0.03,
            y: 0.0,
            z: 0.0,
        },
        color: ColorRGBA {
            r: 0.1,
            g: 0.1,
            b: 0.1,
            a: 1.0,
        },
        frame_locked: true,
        points,
        text: world.name.clone(),
        ..Default::default()
    };
    MarkerArray {
        markers: vec![marker],
    }
}

/// Variance of the odometry pose reported in `/odom` (x, y m^2; yaw rad^2).
/// The simulator's true drift is in its summary; this is a nominal value for
/// consumers that read covariances.
const ODOM_POSE_VAR: [f64; 3] = [0.01, 0.01, 0.003];

/// Writes a running simulation into a ROS 2 MCAP file.
pub struct Recorder {
    bag: BagWriter,
    last_gt: Option<(u64, mcl::Pose2)>,
    collisions: Vec<(u64, Pose2)>,
}

impl Recorder {
    /// Opens the output and writes the latched topics (`/tf_static`, `/map`,
    /// `/world`) at `t0_ns`.
    pub fn create(out: &std::path::Path, world: &World, laser_mount: Pose2) -> Result<Self> {
        let mut bag = BagWriter::create(out)?;
        bag.register::<TFMessage>("/tf_static", Qos::Latched)?;
        bag.register::<OccupancyGrid>("/map", Qos::Latched)?;
        bag.register::<MarkerArray>("/world", Qos::Latched)?;
        let t0 = 0;
        let tf_static = TFMessage {
            transforms: vec![transform(BASE_FRAME, LASER_FRAME, t0, laser_mount)],
        };
        bag.write("/tf_static", t0, &tf_static)?;
        bag.write("/map", t0, &map_msg(world, t0))?;
        bag.write("/world", t0, &world_markers(world, t0))?;
        Ok(Self {
            bag,
            last_gt: None,
            collisions: Vec::new(),
        })
    }

    /// Records one simulator event.
    pub fn record(&mut self, ev: &SimEvent) -> Result<()> {
        match ev {
            SimEvent::Scan(s) => self.bag.write("/scan", s.stamp_ns, &scan_msg(s))?,
            SimEvent::GroundTruth(g) => {
                let pose = g.pose;
                let msg = odometry_msg(MAP_FRAME, BASE_FRAME, g.stamp_ns, pose, g.v, g.w, [0.0; 3]);
                self.bag.write("/ground_truth", g.stamp_ns, &msg)?;
                self.last_gt = Some((g.stamp_ns, pose));
            }
            SimEvent::Odometry(o) => {
                let pose = o.pose;
                let msg = odometry_msg(
                    ODOM_FRAME,
                    BASE_FRAME,
                    o.stamp_ns,
                    pose,
                    o.v,
                    o.w,
                    ODOM_POSE_VAR,
                );
                self.bag.write("/odom", o.stamp_ns, &msg)?;
                let mut transforms = vec![transform(ODOM_FRAME, BASE_FRAME, o.stamp_ns, pose)];
                if let Some((t, gt)) = self.last_gt
                    && t == o.stamp_ns
                {
                    transforms.push(transform(MAP_FRAME, GROUND_TRUTH_FRAME, t, gt));
                }
                self.bag
                    .write("/tf", o.stamp_ns, &TFMessage { transforms })?;
            }
            SimEvent::Collision(c) => self.collisions.push((c.stamp_ns, c.pose)),
        }
        Ok(())
    }

    /// Writes one scripted event on [`crate::events::EVENTS_TOPIC`], logged at
    /// its time.
    pub fn event(&mut self, ev: &crate::events::Event) -> Result<()> {
        let msg = ev.to_msg()?;
        self.bag
            .write(crate::events::EVENTS_TOPIC, ev.log_time_ns(), &msg)?;
        Ok(())
    }

    /// Collisions seen so far: (stamp ns, ground-truth pose).
    pub fn collisions(&self) -> &[(u64, Pose2)] {
        &self.collisions
    }

    /// Closes the file (renames it into place).
    pub fn finish(self) -> Result<()> {
        self.bag.finish()?;
        Ok(())
    }

    /// Closes the file but leaves it under its temporary name, to be put in
    /// place together with the other outputs of the run.
    pub fn finish_pending(self) -> Result<logio::fsutil::PendingFile> {
        Ok(self.bag.finish_pending()?)
    }
}

/// The `/tf` message `map -> odom` that places the odometry frame so that the
/// robot's base sits at the estimate: `map_T_odom = map_T_base * (odom_T_base)^-1`,
/// with `odom` the odometry pose (base in `odom_frame`) at the same stamp.
pub fn map_to_odom_msg(
    stamp_ns: u64,
    estimate: &mcl::Pose2,
    odom: &mcl::Pose2,
    odom_frame: &str,
) -> TFMessage {
    let p = estimate.compose(&odom.inverse());
    TFMessage {
        transforms: vec![TransformStamped {
            header: Header::new(stamp_ns, MAP_FRAME),
            child_frame_id: odom_frame.to_string(),
            transform: Transform::planar(p.x, p.y, p.yaw),
        }],
    }
}

/// The `/mcl/pose` message of an estimate.
pub fn pose_msg(stamp_ns: u64, e: &mcl::Estimate) -> PoseWithCovarianceStamped {
    let mut cov = [0.0; 36];
    // ROS order: x, y, z, roll, pitch, yaw.
    let idx = [0usize, 1, 5];
    for (a, &ia) in idx.iter().enumerate() {
        for (b, &ib) in idx.iter().enumerate() {
            cov[ia * 6 + ib] = e.covariance[(a, b)];
        }
    }
    PoseWithCovarianceStamped {
        header: Header::new(stamp_ns, MAP_FRAME),
        pose: PoseWithCovariance {
            pose: Pose::planar(e.pose.x, e.pose.y, e.pose.yaw),
            covariance: cov,
        },
    }
}

/// The `/mcl/particles` message: at most `max` particles, evenly decimated.
pub fn particles_msg(stamp_ns: u64, p: &mcl::ParticleSet, max: usize) -> PoseArray {
    let n = p.x.len();
    let step = n.div_ceil(max.max(1)).max(1);
    let poses = (0..n)
        .step_by(step)
        .map(|i| Pose::planar(p.x[i], p.y[i], p.yaw[i]))
        .collect();
    PoseArray {
        header: Header::new(stamp_ns, MAP_FRAME),
        poses,
    }
}
