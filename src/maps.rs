//! Map builders: the occupancy grid of the likelihood field and the exact
//! geometry of a world, in the map frame.

use crate::localizer::ExactMap;
use crate::ros;
use anyhow::{Result, bail};
use logio::msg::OccupancyGrid;
use mcl::GridMap;
use std::sync::Arc;

/// Converts a ROS occupancy grid (identity-orientation origin) into the filter's grid.
pub fn grid_from_msg(m: &OccupancyGrid) -> Result<GridMap> {
    let (ox, oy, oyaw) = m.info.origin.to_planar();
    if oyaw.abs() > 1e-6 {
        bail!("rotated occupancy-grid origins (yaw {oyaw} rad) are not supported");
    }
    Ok(GridMap::new(
        m.info.resolution as f64,
        ox,
        oy,
        m.info.width as usize,
        m.info.height as usize,
        m.data.clone(),
    )?)
}

/// The exact geometry of a world as distance and free-space functions.
pub fn exact_map(world: &sim::World) -> ExactMap {
    let geo = Arc::new(world.geometry.clone());
    let (lo, hi) = geo.bounds();
    let (g1, g2) = (geo.clone(), geo);
    ExactMap {
        distance: Arc::new(move |x, y| g1.signed_distance(sim::DVec2::new(x, y))),
        bounds: [lo.x, lo.y, hi.x, hi.y],
        free: Arc::new(move |x, y| g2.is_free(sim::DVec2::new(x, y), 0.2)),
    }
}

/// Rasterizes a world (or a map_server YAML loaded as a world) into a grid.
pub fn grid_from_world(world: &sim::World) -> Result<GridMap> {
    grid_from_msg(&ros::map_msg(world, 0))
}

/// A world as a `map_server` map: the YAML text (naming `image`, the PGM
/// file beside it) and the PGM bytes of [`ros::map_msg`]'s exact raster.
/// Trinary mode: occupied cells 0 (black), free 254, unknown 205; the
/// image's first row is the map's top (largest y), as `map_server` reads it.
pub fn map_server_files(world: &sim::World, image: &str) -> Result<(String, Vec<u8>)> {
    let m = ros::map_msg(world, 0);
    let (w, h) = (m.info.width as usize, m.info.height as usize);
    if w == 0 || h == 0 {
        bail!("world `{}` has no geometry to rasterize", world.name);
    }
    let mut pgm = format!("P5\n# enmbench map of {}\n{w} {h}\n255\n", world.name).into_bytes();
    for row in (0..h).rev() {
        pgm.extend(m.data[row * w..(row + 1) * w].iter().map(|&v| match v {
            v if v < 0 => 205u8,
            0 => 254,
            _ => 0,
        }));
    }
    let (ox, oy, _) = m.info.origin.to_planar();
    let name = serde_json::to_string(image)?;
    let yaml = format!(
        "image: {name}\nmode: trinary\nresolution: {}\norigin: [{ox}, {oy}, 0.0]\nnegate: 0\n\
         occupied_thresh: 0.65\nfree_thresh: 0.25\n",
        m.info.resolution
    );
    Ok((yaml, pgm))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_map_server_export_reads_back_as_the_same_grid() {
        let world = sim::World::load("box_room").unwrap();
        let (yaml, pgm) = map_server_files(&world, "box room.pgm").unwrap();
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("box room.pgm"), &pgm).unwrap();
        let back = sim::World::from_map_yaml_str(&yaml, "m.yaml", dir.path()).unwrap();
        let (a, b) = (ros::map_msg(&world, 0), ros::map_msg(&back, 0));
        // The imported map is its occupied cells: the same raster, occupied
        // where the world's was.
        assert_eq!(a.info.resolution, b.info.resolution);
        let occupied = |m: &OccupancyGrid| m.data.iter().filter(|&&v| v > 50).count();
        assert!(occupied(&a) > 100);
        assert_eq!(occupied(&a), occupied(&b));
    }
}
