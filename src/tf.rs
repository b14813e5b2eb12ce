//! The transform tree of a recorded log (`/tf_static` and `/tf`), for looking
//! up the pose of one frame in another through any chain of frames.
//!
//! Every edge holds the pose of a child frame in its parent frame (metres,
//! radians, planar: x, y, yaw). Static edges come from `/tf_static`; dynamic
//! edges from `/tf` are time-stamped tracks interpolated linearly (yaw along
//! the shorter arc), as tf2 does between two samples. A chain may mix both,
//! e.g. `map -> odom -> base_footprint -> base_link -> laser`.

use crate::track::PoseTrack;
use anyhow::{Context, Result, bail};
use logio::BagReader;
use logio::msg::TFMessage;
use mcl::Pose2;
use std::collections::HashMap;

/// Most frames a tree may hold; a log with more is refused (a real robot has
/// tens). Bounds the memory taken from the input.
pub const MAX_FRAMES: usize = 10_000;

/// Longest chain walked from a frame to the root (a deeper one is a loop or
/// not a robot).
const MAX_DEPTH: usize = 64;

/// One edge: the parent frame and the child's pose in it.
#[derive(Clone, Debug)]
enum Edge {
    Static { parent: String, pose: Pose2 },
    Dynamic { parent: String, track: PoseTrack },
}

impl Edge {
    fn parent(&self) -> &str {
        match self {
            Edge::Static { parent, .. } | Edge::Dynamic { parent, .. } => parent,
        }
    }
}

/// The transform tree of one log.
#[derive(Clone, Debug, Default)]
pub struct TfTree {
    /// Child frame -> its edge. A frame has one parent: later messages that
    /// name another parent for it are left out (counted in `conflicts`).
    edges: HashMap<String, Edge>,
    conflicts: usize,
}

/// A frame name without a leading `/` (ROS 1 style names are accepted).
pub fn frame_name(s: &str) -> &str {
    s.trim_start_matches('/')
}

/// A pose from a ROS transform (planar part: x, y and yaw).
fn planar(t: &logio::msg::Transform) -> Pose2 {
    Pose2::new(t.translation.x, t.translation.y, t.rotation.yaw())
}

impl TfTree {
    /// Reads `/tf_static` and `/tf` from `bag` (either may be missing).
    pub fn read(bag: &BagReader) -> Result<Self> {
        let read = |topic: &str| -> Result<Vec<(u64, TFMessage)>> {
            if bag.topic(topic).is_none() {
                return Ok(Vec::new());
            }
            let mut out = Vec::new();
            for raw in bag.messages_on(&[topic])? {
                let raw = raw?;
                let msg: TFMessage = raw
                    .decode()
                    .with_context(|| format!("decoding a message on {topic}"))?;
                out.push((raw.log_time_ns, msg));
            }
            Ok(out)
        };
        let statics = read("/tf_static")?;
        let dynamic = read("/tf")?;
        let tree = Self::from_messages(
            statics.iter().map(|(_, m)| m),
            dynamic.iter().map(|(_, m)| m),
        )?;
        if tree.conflicts > 0 {
            eprintln!(
                "warning: {}: {} transforms name a second parent for a frame that already has \
                 one; they were left out (a frame has one parent in a transform tree)",
                bag.path().display(),
                tree.conflicts
            );
        }
        Ok(tree)
    }

    /// Builds the tree from static and dynamic messages. A frame given by
    /// `/tf_static` stays static even if `/tf` also names it.
    pub fn from_messages<'a>(
        statics: impl IntoIterator<Item = &'a TFMessage>,
        dynamic: impl IntoIterator<Item = &'a TFMessage>,
    ) -> Result<Self> {
        let mut tree = Self::default();
        for m in statics {
            for t in &m.transforms {
                let child = frame_name(&t.child_frame_id).to_string();
                let parent = frame_name(&t.header.frame_id).to_string();
                match tree.edges.get(&child) {
                    Some(e) if e.parent() != parent => tree.conflicts += 1,
                    // the latest static transform of an edge wins, as in tf2
                    _ => tree.insert(
                        child,
                        Edge::Static {
                            parent,
                            pose: planar(&t.transform),
                        },
                    )?,
                }
            }
        }
        let mut samples: HashMap<String, (String, Vec<(u64, Pose2)>)> = HashMap::new();
        for m in dynamic {
            for t in &m.transforms {
                let child = frame_name(&t.child_frame_id);
                let parent = frame_name(&t.header.frame_id);
                if tree.edges.contains_key(child) {
                    if tree.edges[child].parent() != parent {
                        tree.conflicts += 1;
                    }
                    continue;
                }
                if !samples.contains_key(child) && samples.len() + tree.edges.len() >= MAX_FRAMES {
                    bail!("the transform tree has more than {MAX_FRAMES} frames");
                }
                let entry = samples
                    .entry(child.to_string())
                    .or_insert_with(|| (parent.to_string(), Vec::new()));
                if entry.0 != parent {
                    tree.conflicts += 1;
                    continue;
                }
                entry
                    .1
                    .push((t.header.stamp.to_nanos(), planar(&t.transform)));
            }
        }
        for (child, (parent, s)) in samples {
            let track = PoseTrack::from_samples(s);
            if !track.is_empty() {
                tree.insert(child, Edge::Dynamic { parent, track })?;
            }
        }
        Ok(tree)
    }

    fn insert(&mut self, child: String, edge: Edge) -> Result<()> {
        if !self.edges.contains_key(&child) && self.edges.len() >= MAX_FRAMES {
            bail!("the transform tree has more than {MAX_FRAMES} frames");
        }
        self.edges.insert(child, edge);
        Ok(())
    }

    /// True if the tree knows `frame` (as a child or as a parent).
    pub fn has_frame(&self, frame: &str) -> bool {
        let f = frame_name(frame);
        self.edges.contains_key(f) || self.edges.values().any(|e| e.parent() == f)
    }

    /// `frame` and its ancestors up to the root, nearest first.
    fn ancestry(&self, frame: &str) -> Vec<String> {
        let mut out = vec![frame_name(frame).to_string()];
        while out.len() <= MAX_DEPTH {
            let Some(e) = self.edges.get(out.last().expect("never empty")) else {
                break;
            };
            if out.iter().any(|f| f == e.parent()) {
                break; // a loop
            }
            out.push(e.parent().to_string());
        }
        out
    }

    /// Pose of `frame` in its ancestor `ancestor`, composing the edges on the way; `at`
    /// evaluates one edge (or gives `None` to fail the lookup).
    fn up_to(
        &self,
        ancestry: &[String],
        ancestor: &str,
        at: &dyn Fn(&Edge) -> Option<Pose2>,
    ) -> Option<Pose2> {
        let mut pose = Pose2::identity();
        for f in ancestry.iter().take_while(|f| f.as_str() != ancestor) {
            pose = at(&self.edges[f])?.compose(&pose);
        }
        Some(pose)
    }

    fn lookup_with(
        &self,
        target: &str,
        source: &str,
        at: &dyn Fn(&Edge) -> Option<Pose2>,
    ) -> Option<Pose2> {
        let (a, b) = (self.ancestry(target), self.ancestry(source));
        let common = a.iter().find(|f| b.contains(f))?;
        let target_in_common = self.up_to(&a, common, at)?;
        let source_in_common = self.up_to(&b, common, at)?;
        Some(target_in_common.inverse().compose(&source_in_common))
    }

    /// Pose of frame `source` in frame `target` at `t_ns` (nanoseconds, the
    /// stamps of the log). Each dynamic edge is interpolated, and held at its
    /// ends for up to `tolerance_ns`. `None` if the frames are not connected
    /// or a dynamic edge has no sample near `t_ns`.
    pub fn lookup(
        &self,
        target: &str,
        source: &str,
        t_ns: u64,
        tolerance_ns: u64,
    ) -> Option<Pose2> {
        self.lookup_with(target, source, &|e| match e {
            Edge::Static { pose, .. } => Some(*pose),
            Edge::Dynamic { track, .. } => track.at(t_ns, tolerance_ns),
        })
    }

    /// Pose of frame `source` in frame `target` for a fixed mount: static
    /// edges as they are, dynamic edges at their first sample (a mount that
    /// some drivers publish on `/tf`). `None` if the frames are not connected.
    pub fn lookup_fixed(&self, target: &str, source: &str) -> Option<Pose2> {
        self.lookup_with(target, source, &|e| match e {
            Edge::Static { pose, .. } => Some(*pose),
            Edge::Dynamic { track, .. } => track.poses.first().copied(),
        })
    }

    /// The frames of the tree as `parent -> child` lines, for error messages.
    pub fn describe(&self) -> String {
        let mut lines: Vec<String> = self
            .edges
            .iter()
            .map(|(c, e)| {
                let kind = match e {
                    Edge::Static { .. } => "static",
                    Edge::Dynamic { .. } => "/tf",
                };
                format!("  {} -> {c} ({kind})", e.parent())
            })
            .collect();
        lines.sort();
        if lines.is_empty() {
            "  (no transforms)".to_string()
        } else {
            lines.join("\n")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use logio::msg::{Header, Transform, TransformStamped};

    fn tf(parent: &str, child: &str, t_ns: u64, p: Pose2) -> TransformStamped {
        TransformStamped {
            header: Header::new(t_ns, parent),
            child_frame_id: child.to_string(),
            transform: Transform::planar(p.x, p.y, p.yaw),
        }
    }

    fn msg(t: Vec<TransformStamped>) -> TFMessage {
        TFMessage { transforms: t }
    }

    /// The robot of a foreign bag: map -> odom (slow), odom -> base_footprint
    /// (fast), base_footprint -> base_link -> base_laser_link (static).
    fn foreign_tree() -> TfTree {
        let statics = vec![msg(vec![
            tf("base_footprint", "base_link", 0, Pose2::new(0.0, 0.0, 0.0)),
            tf(
                "/base_link",
                "base_laser_link",
                0,
                Pose2::new(0.2, 0.05, 0.1),
            ),
        ])];
        let mut dynamic = Vec::new();
        for k in 0..=10u64 {
            let t = k * 100_000_000;
            let s = k as f64 * 0.1;
            dynamic.push(msg(vec![tf(
                "odom",
                "base_footprint",
                t,
                Pose2::new(s, 0.0, 0.5 * s),
            )]));
            if k % 5 == 0 {
                dynamic.push(msg(vec![tf(
                    "map",
                    "odom",
                    t,
                    Pose2::new(1.0, 2.0 + s, 0.3),
                )]));
            }
        }
        TfTree::from_messages(&statics, &dynamic).unwrap()
    }

    fn close(a: Pose2, b: Pose2) -> bool {
        (a.x - b.x).abs() < 1e-9 && (a.y - b.y).abs() < 1e-9 && (a.yaw - b.yaw).abs() < 1e-9
    }

    #[test]
    fn a_chain_of_static_and_dynamic_edges_is_composed_and_interpolated() {
        let tree = foreign_tree();
        let t = 250_000_000; // between samples of both dynamic edges
        let got = tree.lookup("map", "base_laser_link", t, 0).unwrap();
        // Brute force: each edge by hand, interpolated linearly.
        let map_odom = Pose2::new(1.0, 2.0 + 0.25, 0.3);
        let odom_base = Pose2::new(0.25, 0.0, 0.125);
        let mount = Pose2::new(0.2, 0.05, 0.1);
        let want = map_odom.compose(&odom_base).compose(&mount);
        assert!(close(got, want), "{got:?} vs {want:?}");
    }

    #[test]
    fn lookups_between_siblings_and_downwards_use_the_common_ancestor() {
        let tree = foreign_tree();
        let mount = tree
            .lookup_fixed("base_footprint", "base_laser_link")
            .unwrap();
        assert!(close(mount, Pose2::new(0.2, 0.05, 0.1)));
        let back = tree
            .lookup_fixed("base_laser_link", "base_footprint")
            .unwrap();
        assert!(close(back, mount.inverse()));
        let t = 300_000_000;
        let odom_in_laser = tree.lookup("base_laser_link", "odom", t, 0).unwrap();
        let laser_in_odom = tree.lookup("odom", "base_laser_link", t, 0).unwrap();
        assert!(close(odom_in_laser, laser_in_odom.inverse()));
    }

    #[test]
    fn unknown_frames_and_times_outside_a_dynamic_edge_give_none() {
        let tree = foreign_tree();
        assert!(tree.lookup("map", "gripper", 0, 0).is_none());
        assert!(tree.lookup("map", "base_link", 2_000_000_000, 0).is_none());
        assert!(
            tree.lookup("map", "base_link", 1_050_000_000, 100_000_000)
                .is_some()
        );
        assert!(tree.has_frame("map") && tree.has_frame("base_laser_link"));
    }

    #[test]
    fn a_second_parent_and_a_loop_do_not_hang_or_panic() {
        let statics = vec![msg(vec![
            tf("a", "b", 0, Pose2::new(1.0, 0.0, 0.0)),
            tf("b", "a", 0, Pose2::new(1.0, 0.0, 0.0)),
            tf("c", "b", 0, Pose2::new(1.0, 0.0, 0.0)),
        ])];
        let tree = TfTree::from_messages(&statics, &[]).unwrap();
        assert_eq!(tree.conflicts, 1);
        assert!(tree.lookup_fixed("x", "a").is_none());
        let p = tree.lookup_fixed("a", "b").unwrap();
        assert!(close(p, Pose2::new(1.0, 0.0, 0.0)));
    }
}
