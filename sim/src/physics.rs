//! Rigid-body physics of the robot against the static world (rapier2d).
//!
//! The robot is a **dynamic** rigid body with a cuboid collider, so the
//! contact solver keeps it out of walls (a kinematic body would pass
//! through). Each step its velocity is overwritten from the commanded
//! `(v, w)`: the lateral velocity that contacts may have introduced is
//! removed, which makes the body non-holonomic like a differential drive.
//!
//! Static solids ([`Shape::Polygon`] convex, [`Shape::Circle`]) become fixed
//! colliders. People are **not** part of the physics: they are seen by the
//! LiDAR only, and the robot drives through them (a person steps aside). This
//! keeps the dynamic obstacles from pushing the robot around and keeps the
//! physics independent of the people's schedule.
//!
//! rapier works in `f32`; the conversion to and from the `f64` poses of the
//! rest of the simulator happens only here.

use crate::geometry::{Pose2, Shape, StaticGeometry};
use crate::robot::RobotConfig;
use rapier2d::glamx::{Rot2, Vec2};
use rapier2d::prelude::{
    ColliderBuilder, ColliderHandle, PhysicsWorld, RigidBodyBuilder, RigidBodyHandle,
    SpringCoefficients,
};

/// Gap (metres) at or below which the robot counts as touching a wall.
pub const CONTACT_DISTANCE: f32 = 1e-3;

/// Natural frequency (Hz) of the contact constraints against walls.
const STATIC_CONTACT_HZ: f32 = 240.0;
/// Damping ratio of the contact constraints against walls.
const STATIC_CONTACT_DAMPING: f32 = 2.0;

/// Error building the physics world.
#[derive(Debug, thiserror::Error)]
pub enum PhysicsError {
    /// A polygon of the world is degenerate (fewer than 3 distinct vertices,
    /// or collinear).
    #[error(
        "static shape {index} is a degenerate polygon (needs at least 3 non-collinear vertices); fix the world file"
    )]
    DegeneratePolygon { index: usize },
    /// A shape has non-finite coordinates or a non-positive radius.
    #[error("static shape {index} has invalid coordinates or radius; fix the world file")]
    InvalidShape { index: usize },
}

/// State of the robot body after a physics step (`map` frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyState {
    /// Pose of `base_link` in the `map` frame (metres, radians).
    pub pose: Pose2,
    /// Forward velocity along the body's x axis (m/s).
    pub v: f64,
    /// Angular velocity (rad/s, counter-clockwise).
    pub w: f64,
}

/// The physics world: fixed colliders for the walls and one dynamic robot.
pub struct RobotPhysics {
    world: PhysicsWorld,
    body: RigidBodyHandle,
    collider: ColliderHandle,
    dt: f64,
    /// Unwrapped yaw (radians), continuous across +-pi.
    yaw_unwrapped: f64,
}

impl std::fmt::Debug for RobotPhysics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotPhysics")
            .field("dt", &self.dt)
            .field("pose", &self.pose())
            .finish_non_exhaustive()
    }
}

fn to_vec2(p: rapier2d::glamx::DVec2) -> Vec2 {
    Vec2::new(p.x as f32, p.y as f32)
}

impl RobotPhysics {
    /// Build the world from static geometry, with the robot at `start`
    /// (`map` frame) and a fixed time step `dt` (seconds).
    pub fn new(
        geometry: &StaticGeometry,
        start: Pose2,
        robot: &RobotConfig,
        dt: f64,
    ) -> Result<Self, PhysicsError> {
        let mut world = PhysicsWorld::new();
        world.gravity = Vec2::ZERO;
        world.integration_parameters.dt = dt as f32;
        // Stiff contacts against the fixed walls: the drive pushes the body
        // with its full commanded speed every step, and the default (soft)
        // contacts would let it sink a few centimetres into a wall.
        // Recycled contact manifolds miss new corner contacts while the body
        // slides along a wall; recompute them every step.
        world.integration_parameters.contact_recycling = false;
        world.integration_parameters.static_contact_softness = SpringCoefficients {
            natural_frequency: STATIC_CONTACT_HZ,
            damping_ratio: STATIC_CONTACT_DAMPING,
        };
        for (index, shape) in geometry.shapes().iter().enumerate() {
            let builder = match shape {
                Shape::Polygon(points) => {
                    if points.iter().any(|p| !p.is_finite()) {
                        return Err(PhysicsError::InvalidShape { index });
                    }
                    let pts: Vec<Vec2> = points.iter().map(|p| to_vec2(*p)).collect();
                    ColliderBuilder::convex_hull(&pts)
                        .ok_or(PhysicsError::DegeneratePolygon { index })?
                }
                Shape::Circle { center, radius } => {
                    if !(center.is_finite() && radius.is_finite() && *radius > 0.0) {
                        return Err(PhysicsError::InvalidShape { index });
                    }
                    ColliderBuilder::ball(*radius as f32).translation(to_vec2(*center))
                }
            };
            world.insert_collider(builder.friction(robot.wall_friction as f32), None);
        }
        let body = RigidBodyBuilder::dynamic()
            .translation(Vec2::new(start.x as f32, start.y as f32))
            .rotation(start.yaw as f32)
            .ccd_enabled(true)
            .can_sleep(false)
            .linear_damping(0.0)
            .angular_damping(0.0);
        let area = robot.length * robot.width;
        let collider =
            ColliderBuilder::cuboid((0.5 * robot.length) as f32, (0.5 * robot.width) as f32)
                .density((robot.mass / area) as f32)
                .friction(robot.wall_friction as f32)
                .restitution(0.0);
        let (body, collider) = world.insert(body, collider);
        let mut physics = Self {
            world,
            body,
            collider,
            dt,
            yaw_unwrapped: 0.0,
        };
        physics.yaw_unwrapped = physics.pose().yaw;
        Ok(physics)
    }

    /// Fixed time step (seconds).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Pose of `base_link` in `map` (yaw wrapped to (-pi, pi]).
    pub fn pose(&self) -> Pose2 {
        let b = &self.world.bodies[self.body];
        let t = b.translation();
        let r = b.rotation();
        Pose2 {
            x: t.x as f64,
            y: t.y as f64,
            yaw: libm::atan2(r.sin() as f64, r.cos() as f64),
        }
    }

    /// Yaw (radians) unwrapped continuously since construction or the last
    /// teleport, for interpolation across +-pi.
    pub fn yaw_unwrapped(&self) -> f64 {
        self.yaw_unwrapped
    }

    /// Current body state (pose and body-frame velocities).
    pub fn state(&self) -> BodyState {
        let b = &self.world.bodies[self.body];
        let pose = self.pose();
        let lin = b.linvel();
        let (s, c) = (libm::sin(pose.yaw), libm::cos(pose.yaw));
        BodyState {
            pose,
            v: c * lin.x as f64 + s * lin.y as f64,
            w: b.angvel() as f64,
        }
    }

    /// Advance one step with commanded forward speed `v` (m/s) and turn rate
    /// `w` (rad/s). Returns true if the robot touches a static collider
    /// after the step.
    pub fn step(&mut self, v: f64, w: f64) -> bool {
        let before = self.pose().yaw;
        {
            let b = &mut self.world.bodies[self.body];
            let r = *b.rotation();
            let heading = Vec2::new(r.cos(), r.sin());
            b.set_linvel(heading * v as f32, true);
            b.set_angvel(w as f32, true);
        }
        self.world.step();
        let after = self.pose().yaw;
        self.yaw_unwrapped += planar::wrap_angle_shifted(after - before);
        self.in_contact()
    }

    /// True if the robot collider touches any collider: a contact point at
    /// most [`CONTACT_DISTANCE`] apart (speculative contacts within rapier's
    /// prediction distance do not count). The contacts are those computed
    /// at the start of the last step.
    pub fn in_contact(&self) -> bool {
        self.world
            .narrow_phase
            .contact_pairs_with(self.collider)
            .flat_map(|pair| pair.manifolds())
            .flat_map(|m| m.points.iter())
            .any(|p| p.dist <= CONTACT_DISTANCE)
    }

    /// Move the robot instantly to `pose` (`map` frame) and stop it.
    pub fn teleport(&mut self, pose: Pose2) {
        let b = &mut self.world.bodies[self.body];
        b.set_translation(Vec2::new(pose.x as f32, pose.y as f32), true);
        b.set_rotation(Rot2::new(pose.yaw as f32), true);
        b.set_linvel(Vec2::ZERO, true);
        b.set_angvel(0.0, true);
        self.yaw_unwrapped = self.pose().yaw;
    }
}
